"""``vla0-data preview``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import writing
from vla0_data.cli._show import out


def preview(
    shards: Annotated[
        str, typer.Argument(help="A folder or URI (s3://...) written by vla0-data convert, or by mix.")
    ],
    out_path: Annotated[Path, typer.Option("--out", "--output", "-o", help="The PNG to write.")],
    n: Annotated[int, typer.Option("--n", help="How many rows, spread over the split.")] = 16,
    masked: Annotated[
        bool, typer.Option("--masked", help="Also show the input text after masked action augmentation.")
    ] = False,
    split: Annotated[str, typer.Option("--split", help="train or val.")] = "train",
    storage_endpoint: opt.StorageEndpointOpt = None,
) -> None:
    """Draw shard rows as the model sees them: image, task, action text (and its masked input)."""
    from vla0_data.mixture.manifest import is_mixture_folder
    from vla0_data.shards.preview import preview_grid

    shards = opt.locations([shards], storage_endpoint)[0][0]
    rows = None
    if is_mixture_folder(shards):  # the first rows as training streams them, from several members
        from vla0_data.errors import Vla0Error
        from vla0_data.mixture.stream import first_rows

        if n < 1:
            raise Vla0Error(f"--n must be at least 1, got {n}")
        rows = first_rows(shards, n)
    writing(out_path)
    out.print(f"wrote {preview_grid(shards, out_path, n, masked, split, rows)}")
