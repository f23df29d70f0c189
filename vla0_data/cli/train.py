"""``vla0-data train``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._shared import log_lines, writing
from vla0_data.cli._show import out


def train(
    shards: Annotated[
        str | None,
        typer.Argument(help="A folder or URI (s3://...) written by vla0-data convert, or by vla0-data mix."),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option("--out", "--output", "-o", help="Where checkpoints and the final model go."),
    ] = None,
    shards_opt: Annotated[
        str | None, typer.Option("--shards", help="The same as the argument: shards or a mixture folder.")
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="Train config (TOML, schemas/train.schema.json).")
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", help="Hub id or local folder (default Qwen2.5-VL-3B).")
    ] = None,
    max_steps: Annotated[
        int | None, typer.Option("--max-steps", help="Stop after N optimiser steps.")
    ] = None,
    lora: Annotated[bool, typer.Option("--lora", help="Train LoRA adapters instead of all weights.")] = False,
    learning_rate: Annotated[
        float | None, typer.Option("--learning-rate", help="AdamW learning rate (5e-6).")
    ] = None,
    batch_size: Annotated[
        int | None,
        typer.Option("--batch-size", help="Effective batch: per-device x processes x accumulation (192)."),
    ] = None,
    per_device_batch_size: Annotated[
        int | None, typer.Option("--per-device-batch-size", help="Rows per device per step (8).")
    ] = None,
    epochs: Annotated[float | None, typer.Option("--epochs", help="Passes over the shards (64).")] = None,
    save_steps: Annotated[
        int | None, typer.Option("--save-steps", help="Checkpoint every N steps (500).")
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Data-loader worker processes per device (2).")
    ] = None,
) -> None:
    """Fine-tune a VLM on the shards with the VLA-0 recipe (transformers.Trainer).

    Flags override the config file (--config), which overrides the paper's defaults."""
    from vla0_data.errors import Vla0Error
    from vla0_data.shards.manifest import RUN_MANIFEST
    from vla0_data.train.recipe import TrainConfig
    from vla0_data.train.recipe import train as run_training

    if (shards is None) == (shards_opt is None):
        raise Vla0Error("give the shards (or mixture) folder once: as the argument or with --shards")
    if output is None:
        raise Vla0Error("--output is required: where checkpoints and the final model go")
    shards = shards or shards_opt

    cfg = TrainConfig.load(config) if config else TrainConfig()
    cfg = cfg.with_overrides(
        "train flags",
        model=model,
        max_steps=max_steps,
        lora=True if lora else None,
        learning_rate=learning_rate,
        effective_batch_size=batch_size,
        per_device_batch_size=per_device_batch_size,
        epochs=epochs,
        save_steps=save_steps,
        dataloader_workers=workers,
    )
    writing(output, folder=True)
    lines = log_lines()
    progress = None if lines is None else lambda step, steps, note: lines("train", step, steps, "steps", note)
    out_dir = run_training(shards, output, cfg, progress)
    world = int(os.environ.get("WORLD_SIZE", "1"))  # set by torchrun and accelerate launch
    if int(os.environ.get("RANK", "0")) == 0:
        kept = RUN_MANIFEST if (out_dir / RUN_MANIFEST).exists() else "every member's manifest"
        out.print(f"wrote {out_dir} (weights, tokenizer, {kept}); {world} process(es)")
