"""``TrainingArguments`` that streamed shards need, for a plain ``transformers.Trainer``."""

from __future__ import annotations

import os
from typing import Any

# What the Trainer must not do to shard rows: drop the columns its model's forward() does not
# name (the collator needs prompt, images, action_text, episode, frame), or gather whole batches on
# the main process and split them (images vary in size, so batches do not concatenate).
SHARD_SETTINGS: dict[str, Any] = {
    "remove_unused_columns": False,
    "accelerator_config": {"dispatch_batches": False},
}


def shard_training_arguments(output_dir: str | os.PathLike[str], **kwargs: Any) -> Any:
    """``transformers.TrainingArguments(output_dir, **kwargs)`` with :data:`SHARD_SETTINGS`.

    A setting of ``kwargs`` that contradicts them is refused rather than silently dropped."""
    from transformers import TrainingArguments

    from vla0_data.errors import Vla0Error

    if kwargs.get("remove_unused_columns", False):
        raise Vla0Error("remove_unused_columns=True drops the columns the VLA-0 collator reads")
    acc = dict(kwargs.pop("accelerator_config", None) or {})
    if acc.get("dispatch_batches"):
        raise Vla0Error("accelerator_config dispatch_batches=True cannot batch images of varying size")
    acc["dispatch_batches"] = False
    kwargs.setdefault("report_to", [])
    return TrainingArguments(
        output_dir=str(output_dir), remove_unused_columns=False, accelerator_config=acc, **kwargs
    )
