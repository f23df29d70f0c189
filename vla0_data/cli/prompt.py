"""``vla0-data prompt``."""

from __future__ import annotations

from typing import Annotated

import typer


def prompt(
    horizon: Annotated[
        int, typer.Option("--horizon", "-H", min=1, max=512, help="Chunk length H (as convert takes it).")
    ] = 8,
    dims: Annotated[int, typer.Option("--dims", "-D", min=1, max=4096, help="Action dimensions D.")] = 7,
    bins: Annotated[
        int,
        typer.Option("--bins", "-B", min=2, max=999999, help="Quantisation levels B (as convert takes it)."),
    ] = 1000,
) -> None:
    """Print the official VLA-0 system prompt for H, D and B."""
    from vla0_data.core.prompt import system_prompt

    typer.echo(system_prompt(horizon, dims, bins))
