"""Resuming a training run: from its newest whole checkpoint, with the checkpoint's own weights,
and only with the shards it was trained on."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error, Vla0Warning, in_one_line

FULL_WEIGHTS = ("model.safetensors", "model.safetensors.index.json")  # a model's own, whole or sharded
WEIGHTS = (*FULL_WEIGHTS, "adapter_model.safetensors")  # or a LoRA run's adapter


def _step(path: Path) -> int:
    m = re.fullmatch(r"checkpoint-(\d+)", path.name)
    return int(m.group(1)) if m else -1


def whole(checkpoint: Path) -> bool:
    """Whether the Trainer finished writing ``checkpoint``: its state, written last, and weights."""
    state = checkpoint / "trainer_state.json"
    return state.is_file() and state.stat().st_size > 0 and any((checkpoint / w).is_file() for w in WEIGHTS)


def resume_point(output: Path) -> Path | None:
    """The newest whole checkpoint of the run in ``output`` (None: start from the model). A newer
    one that is not whole (a run killed while saving it) is named and passed over, and a later
    save of that step writes it anew."""
    found = sorted((p for p in output.glob("checkpoint-*") if _step(p) >= 0 and p.is_dir()), key=_step)
    point = next((p for p in reversed(found) if whole(p)), None)
    partial = [p.name for p in found if point is None or _step(p) > _step(point)]
    if partial:
        warnings.warn(
            f"{output}: {', '.join(partial)} not written whole (a run stopped while saving it?): "
            + (f"resuming from {point.name}" if point else "no whole checkpoint, so training from the start"),
            Vla0Warning,
            stacklevel=2,
        )
    return point


def steps_done(checkpoint: Path) -> int:
    """The optimizer steps ``checkpoint`` holds (its ``trainer_state.json``)."""
    import json

    return int(json.loads((checkpoint / "trainer_state.json").read_text()).get("global_step", 0))


def check_same_shards(output: Path, recorded: Path, binding: str, shards: str) -> None:
    """A run is resumed only on the shards it was trained on: ``recorded`` (the run's copy of
    their manifest, written when it started) must carry ``binding``."""
    from vla0_data.io.jsonfile import read_json

    if not recorded.is_file():
        return
    theirs = read_json(recorded).get("binding_sha256")
    if theirs != binding:
        raise Vla0Error(
            f"{output} is a run trained on other shards than {shards} (another H, D, stats, prompt or "
            f"image layout: {recorded.name} binds {str(theirs)[:12]}, the shards {binding[:12]}); "
            "give a new --output to train on these"
        )


def resuming_trainer(base: type) -> type:
    """``base`` (transformers' Trainer) resuming a full-weights checkpoint through the model's own
    loading: a model whose saved names differ from its modules' (Qwen2.5-VL saves ``visual.*`` for
    ``model.visual.*``) would otherwise get none of them, the Trainer loading them unchecked."""

    class ResumingTrainer(base):  # type: ignore[misc, valid-type]
        def _load_from_checkpoint(self, resume_from_checkpoint: str, model: Any = None) -> None:
            model = model if model is not None else self.model
            folder = Path(resume_from_checkpoint)
            if not any((folder / w).is_file() for w in FULL_WEIGHTS) or hasattr(model, "peft_config"):
                return super()._load_from_checkpoint(resume_from_checkpoint, model)
            from transformers import AutoModelForImageTextToText

            unfit = f"{folder}: its weights do not fit the model being trained (a run of another --model?)"
            try:
                saved = AutoModelForImageTextToText.from_pretrained(str(folder), dtype=model.dtype)
                result = model.load_state_dict(saved.state_dict(), strict=False)
            except (OSError, RuntimeError, ValueError) as e:
                raise Vla0Error(f"{unfit}: {in_one_line(e, 240)}; give a new --output") from None
            if result.missing_keys or result.unexpected_keys:
                raise Vla0Error(
                    f"{unfit}: {len(result.missing_keys)} missing, {len(result.unexpected_keys)} "
                    "unexpected; give a new --output"
                )
            return None

    return ResumingTrainer
