"""Resuming a training run: from its newest whole checkpoint, with the checkpoint's own weights,
and only with the shards (or the mixture) it was trained on."""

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


def check_same_data(output: Path, binding: str | None, members: dict[str, str] | None, given: str) -> None:
    """A run is resumed only on what it was trained on: the same shards (``binding``: their H, D,
    stats, prompt and image layout), or a mixture of the same members (``members``: name to
    binding), each decoded alike. The run's copy of the shards' manifest, or of the mixture,
    is written when it starts; a run without one is new."""
    from vla0_data.io.jsonfile import read_json
    from vla0_data.mixture.manifest import RUN_MIXTURE
    from vla0_data.shards.manifest import RUN_MANIFEST

    shards, mixture = output / RUN_MANIFEST, output / RUN_MIXTURE
    again = f"give a new --output to train on {given}"
    if members is None and mixture.is_file():
        raise Vla0Error(f"{output} is a run trained on a mixture, and {given} is one shard set; {again}")
    if members is not None and shards.is_file():
        raise Vla0Error(f"{output} is a run trained on one shard set, and {given} is a mixture; {again}")
    if members is None and shards.is_file():
        theirs = read_json(shards).get("binding_sha256")
        if theirs != binding:
            raise Vla0Error(
                f"{output} is a run trained on other shards than {given} (another H, D, stats, prompt "
                f"or image layout: {shards.name} binds {str(theirs)[:12]}, the shards {str(binding)[:12]}); "
                + again
            )
    if members is not None and mixture.is_file():
        recorded = read_json(mixture).get("members") or []
        theirs = {str(m.get("name")): m.get("binding_sha256") for m in recorded if isinstance(m, dict)}
        if theirs != members:
            other = sorted(n for n in {*theirs, *members} if theirs.get(n) != members.get(n))
            raise Vla0Error(
                f"{output} is a run trained on another mixture than {given} (members "
                f"{', '.join(sorted(theirs))}; {', '.join(other)} not the same or not in both: another "
                f"member, or another H, D, stats, prompt or image layout); {again}"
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
