"""``vla0-data train``: the VLA-0 recipe on converted shards with ``transformers.Trainer``.

Defaults are the paper's: full fine-tuning, AdamW at lr 5e-6 with a constant schedule, an
effective batch of 192 by gradient accumulation, bf16 where supported, masked action
augmentation and the official image augmentation. The known pitfalls of iterable datasets are
handled here: ``max_steps`` is computed from the epochs, ``remove_unused_columns=False``, and
``dispatch_batches=False`` (the images vary in size across batches).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from vla0_data.core.masking import MaskingConfig
from vla0_data.errors import Vla0Error, Vla0Warning, in_one_line
from vla0_data.io.jsonfile import read_toml
from vla0_data.io.schemas import validate
from vla0_data.shards.manifest import RUN_MANIFEST, read_manifest
from vla0_data.train.augment import AugmentConfig

DEFAULT_MODEL = "Qwen/Qwen2.5-VL-3B-Instruct"


@dataclass(frozen=True)
class TrainConfig:
    model: str = DEFAULT_MODEL  # a hub id, or a folder as save_pretrained writes it
    learning_rate: float = 5e-6
    effective_batch_size: int = 192
    per_device_batch_size: int = 8
    epochs: float = 64.0
    max_steps: int = 0  # 0: from the epochs
    bf16: bool | None = None  # None: where the hardware supports it
    gradient_checkpointing: bool = True
    lora: bool = False
    lora_rank: int = 16
    lora_alpha: int = 32
    masking: MaskingConfig = field(default_factory=MaskingConfig)
    augmentation: AugmentConfig = field(default_factory=AugmentConfig)
    end_in_loss: str = "im_end+newline"
    seed: int = 0
    logging_steps: int = 10
    save_steps: int = 500
    save_total_limit: int = 2
    dataloader_workers: int = 2

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TrainConfig:
        doc = read_toml(path, "train config")
        return cls.from_dict(doc, str(path))

    @classmethod
    def from_dict(cls, doc: dict[str, Any], where: str = "train config") -> TrainConfig:
        validate(doc, "train", where)
        kw = dict(doc)
        if "masking" in kw:
            kw["masking"] = MaskingConfig(**kw["masking"])
        if "augmentation" in kw:
            kw["augmentation"] = AugmentConfig(**kw["augmentation"])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    def with_overrides(self, where: str = "command line", **kw: Any) -> TrainConfig:
        """This config with the given fields replaced (``None`` keeps a field), checked against
        the schema like a file: a bad flag is refused as a bad TOML value would be."""
        names = {f.name for f in fields(self)}
        unknown = sorted(k for k in kw if k not in names)
        if unknown:
            raise Vla0Error(f"{where}: unknown train setting(s) {unknown}")
        changed = {k: v for k, v in kw.items() if v is not None}
        if changed:
            validate(self.to_dict() | changed, "train", where)
        return type(self)(
            **{**asdict(self), "masking": self.masking, "augmentation": self.augmentation, **changed}
        )


def _world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def plan_steps(cfg: TrainConfig, rows: int) -> tuple[int, int]:
    """(gradient accumulation, max_steps) for the effective batch over all processes."""
    per_step = cfg.per_device_batch_size * _world_size()
    accum = max(1, math.ceil(cfg.effective_batch_size / per_step))
    if cfg.max_steps:
        return accum, cfg.max_steps
    return accum, max(1, math.ceil(cfg.epochs * rows / (per_step * accum)))


def _check_run_folder(output: Path) -> None:
    """The output folder is new, empty, or a training run's (resumed from its last checkpoint):
    checkpoints and weights written into another folder (the shards', a home folder) would mix
    with what is there."""
    from vla0_data.mixture.manifest import RUN_MIXTURE
    from vla0_data.train.policy import TRAIN_CONFIG

    if output.exists() and not output.is_dir():
        raise Vla0Error(f"{output} is a file; give a folder for the run")
    if not output.is_dir() or not any(output.iterdir()):
        return
    ours = (RUN_MANIFEST, RUN_MIXTURE, TRAIN_CONFIG)
    if not any((output / n).exists() for n in ours) and not any(output.glob("checkpoint-*")):
        raise Vla0Error(f"{output} is not empty and holds no training run; choose an empty or new folder")


def _check_model_path(model: str) -> None:
    """A model named as a local folder (a path, not a Hub id ``org/name``) that does not exist:
    said as such, not as a Hub id of the wrong form."""
    looks_local = model.startswith(("/", ".", "~")) or model.count("/") > 1
    if looks_local and not Path(model).expanduser().exists():
        raise Vla0Error(
            f"--model {model}: no such folder (give a model folder, or a Hub id such as "
            "Qwen/Qwen2.5-VL-3B-Instruct)"
        )


def _progress_callback(progress: Callable[[int, int, str], None]) -> Any:
    """A Trainer callback that reports each step, and the loss of each log, to ``progress``."""
    from transformers import TrainerCallback

    class Report(TrainerCallback):  # type: ignore[misc]
        """The last step is said once, when the training ends: its loss is logged after it."""

        loss = ""

        def on_log(self, args: Any, state: Any, control: Any, logs: Any = None, **kw: Any) -> None:
            if logs and "loss" in logs:  # logged after its step ended: said again with it
                self.loss = f"loss {logs['loss']:.4g}"
                if state.global_step < state.max_steps:
                    progress(state.global_step, state.max_steps, self.loss)

        def on_step_end(self, args: Any, state: Any, control: Any, **kw: Any) -> None:
            if state.global_step < state.max_steps:
                progress(state.global_step, state.max_steps, self.loss)

        def on_train_end(self, args: Any, state: Any, control: Any, **kw: Any) -> None:
            progress(state.global_step, state.max_steps, self.loss)

    return Report()


def batch_as_run(cfg: TrainConfig, accum: int) -> TrainConfig:
    """``cfg`` with the effective batch the run takes: ``--batch-size`` rounded up to whole
    steps of every process's per-device batch, said in a warning where that differs."""
    runs = cfg.per_device_batch_size * _world_size() * accum
    if runs == cfg.effective_batch_size:
        return cfg
    import warnings

    warnings.warn(
        f"the effective batch is {runs}, not {cfg.effective_batch_size}: {cfg.per_device_batch_size} a "
        f"device x {_world_size()} process(es) x {accum} accumulation step(s); give a --batch-size "
        "that is a multiple of --per-device-batch-size times the processes to train with it exactly",
        Vla0Warning,
        stacklevel=3,
    )
    return replace(cfg, effective_batch_size=runs)


def warn_if_resized(processor: Any, family: Any, manifest: Any, where: str) -> None:
    """Warn where the model's processor resizes the shards' images: its sides are multiples of
    the patch times the merge, so a 112 px tile reaches Qwen3-VL (32) as 96 px, a fifth of the
    pixels the recording gave it lost before the model sees them."""
    import warnings

    import numpy as np

    from vla0_data.errors import Vla0Warning

    ip = processor.image_processor
    w, h = manifest.image.width, manifest.image.height
    grid = ip(images=[np.zeros((h, w, 3), np.uint8)], return_tensors="np")["image_grid_thw"][0]
    gh, gw = (int(v) * ip.patch_size for v in grid[1:])
    if (gw, gh) == (w, h):
        return
    step = ip.patch_size * ip.merge_size
    tw, th = manifest.tile
    fit = f"{-(-tw // step) * step}x{-(-th // step) * step}"
    warnings.warn(
        Vla0Warning(
            f"{where}: {family.name}'s processor resizes the shards' {w}x{h} images to {gw}x{gh} "
            f"(its sides are multiples of {step} px); convert with --image-size {fit} (a camera's "
            "tile) to give the model every pixel"
        ),
        stacklevel=2,
    )


def train(
    shards: str | os.PathLike[str],
    output: str | os.PathLike[str],
    cfg: TrainConfig,
    progress: Callable[[int, int, str], None] | None = None,
) -> Path:
    """Fine-tune ``cfg.model`` on the shards (or mixture) folder into ``output``. ``progress``:
    called with (step, steps, a note such as the last loss) instead of the Trainer's own bars,
    which a log (stderr not a terminal) gets as a line per redraw."""
    import torch
    from transformers import AutoModelForImageTextToText, Trainer, TrainingArguments

    from vla0_data.mixture.manifest import is_mixture_folder, read_mixture
    from vla0_data.models.families import family_of
    from vla0_data.models.qwen import load_tokenizer, save_processor
    from vla0_data.shards import load_shards
    from vla0_data.storage.rpath import path_of
    from vla0_data.train.arguments import shard_training_arguments
    from vla0_data.train.collator import Vla0Collator, epoch_callback
    from vla0_data.train.policy import TRAIN_CONFIG
    from vla0_data.train.resume import check_same_data, resume_point, resuming_trainer, steps_done

    location, shards, output = shards, path_of(shards), Path(output)
    _check_run_folder(output)
    mixture = read_mixture(shards) if is_mixture_folder(shards) else None
    # a mixture's members share one image layout (vla0-data mix checks it): the first stands for all
    manifest = mixture.members[0].manifest if mixture else read_manifest(shards)
    bound = {m.name: m.manifest.binding_sha256 for m in mixture.members} if mixture else None
    check_same_data(output, manifest.binding_sha256, bound, str(location))
    rows = mixture.plan.total if mixture else manifest.counts.frames.get("train", 0)
    if not rows:
        raise Vla0Error(f"{shards}: the train split has no rows")
    pixels = max(manifest.image.width * manifest.image.height, 28 * 28)
    _check_model_path(cfg.model)
    from safetensors import SafetensorError

    try:
        model = AutoModelForImageTextToText.from_pretrained(cfg.model)
        family = family_of(model)
        tokenizer = load_tokenizer(cfg.model, family)
    except (OSError, ValueError, SafetensorError) as e:
        raise Vla0Error(f"cannot load model {cfg.model!r}: {in_one_line(e)}") from None
    processor = family.build_processor(tokenizer, pixels, pixels)
    warn_if_resized(processor, family, manifest, str(shards))
    if cfg.lora:
        from peft import LoraConfig, get_peft_model

        model = get_peft_model(
            model, LoraConfig(r=cfg.lora_rank, lora_alpha=cfg.lora_alpha, target_modules="all-linear")
        )
    collator = Vla0Collator(
        processor,
        cameras=len(manifest.image.cameras),
        masking=cfg.masking,
        augmentation=cfg.augmentation,
        train=True,
        seed=cfg.seed,
        end_in_loss=cfg.end_in_loss,  # type: ignore[arg-type]
        logits_for_labels_only=True,
    )
    accum, max_steps = plan_steps(cfg, rows)
    cfg = batch_as_run(cfg, accum)  # recorded as it runs
    bf16 = (
        cfg.bf16 if cfg.bf16 is not None else (torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    )
    import inspect

    # transformers renamed gradient_checkpointing to activation_checkpointing; take either.
    params = inspect.signature(TrainingArguments).parameters
    ckpt = "activation_checkpointing" if "activation_checkpointing" in params else "gradient_checkpointing"
    args = shard_training_arguments(
        output,
        per_device_train_batch_size=cfg.per_device_batch_size,
        gradient_accumulation_steps=accum,
        learning_rate=cfg.learning_rate,
        lr_scheduler_type="constant",
        optim="adamw_torch",
        max_steps=max_steps,
        bf16=bool(bf16),
        **{ckpt: cfg.gradient_checkpointing},
        logging_steps=cfg.logging_steps,
        save_steps=cfg.save_steps,
        save_total_limit=cfg.save_total_limit,
        dataloader_num_workers=cfg.dataloader_workers,
        seed=cfg.seed,
        use_cpu=not torch.cuda.is_available(),
        disable_tqdm=progress is not None,
    )
    if mixture is None:
        dataset = load_shards(location, masking=None)  # the collator masks, epoch by epoch
    else:
        dataset = _mixture_dataset(shards, cfg, rows, accum, max_steps)
    callbacks = [epoch_callback(collator)]
    if progress is not None:
        callbacks.append(_progress_callback(progress))
    trainer = resuming_trainer(Trainer)(
        model=model,
        args=args,
        train_dataset=dataset,
        data_collator=collator,
        callbacks=callbacks,
    )
    if progress is not None:  # the Trainer's own stand-in for its bar prints each log's dict on stdout
        from transformers.trainer_callback import PrinterCallback

        trainer.remove_callback(PrinterCallback)
    point = resume_point(output)
    if trainer.is_world_process_zero():  # what the run trains on, for a resume to check
        output.mkdir(parents=True, exist_ok=True)
        if mixture is None:
            manifest.write(output / RUN_MANIFEST)
        else:
            save_mixture(mixture, output)
    caching = getattr(model.config, "use_cache", None)
    if cfg.gradient_checkpointing and caching:
        model.config.use_cache = False  # no cache while training with checkpoints: it would be dropped
    done = steps_done(point) if point is not None else 0
    if point is not None and done >= max_steps:
        warnings.warn(
            f"{output}: {point.name} has trained {done} of {max_steps} step(s): nothing "
            "is left to train, and the model is written from it",
            Vla0Warning,
            stacklevel=2,
        )
        trainer._load_from_checkpoint(str(point))
    else:
        trainer.train(resume_from_checkpoint=str(point) if point else None)
    if caching is not None:
        model.config.use_cache = caching  # as the model came: generation caches
    trainer.save_model(str(output))
    if trainer.is_world_process_zero():  # under torchrun / accelerate launch, one writer
        save_processor(processor, output)  # tokenizer, chat template, image-processor config
        # the manifest as verified at the start (hashes recomputed, shards' binding checked), not
        # whatever the file holds now
        if mixture is None:
            manifest.write(output / RUN_MANIFEST)
        else:
            save_mixture(mixture, output)
        (output / TRAIN_CONFIG).write_text(json.dumps(cfg.to_dict(), indent=2, default=str))
    return output


def _mixture_dataset(shards: Path, cfg: TrainConfig, rows: int, accum: int, max_steps: int) -> Any:
    """A mixture's stream over as many of its epochs as the run takes. Each row carries its mask
    drawn for its own mixture epoch (one pass of the Trainer covers them all). Its shards were
    hashed when the run read the mixture."""
    from vla0_data.mixture.stream import load_mixture

    samples = max_steps * accum * cfg.per_device_batch_size * _world_size()
    masking = cfg.masking if cfg.masking.enabled else None
    return load_mixture(shards, masking, cfg.seed, 0, max(1, math.ceil(samples / rows)), verify=False)


def save_mixture(mixture: Any, output: Path) -> None:
    """The mixture as verified at the start, and each member's manifest, for the policy to decode
    every member with its own stats."""
    from vla0_data.io.jsonfile import write_json_atomic
    from vla0_data.io.schemas import validate
    from vla0_data.mixture.manifest import RUN_MEMBERS, RUN_MIXTURE

    doc = mixture.to_dict()
    validate(doc, "mixture_manifest", str(output / RUN_MIXTURE))
    (output / RUN_MEMBERS).mkdir(parents=True, exist_ok=True)
    for m in mixture.members:
        m.manifest.write(output / RUN_MEMBERS / f"{m.name}.json")
    write_json_atomic(output / RUN_MIXTURE, doc)
