"""``vla0-data encode``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._show import Table, out


def encode(
    source: Annotated[
        Path, typer.Argument(help="Actions in time order (.npy, or .parquet split on episode_index).")
    ],
    stats_path: Annotated[Path, typer.Option("--stats", help="Stats JSON (from vla0-data stats).")],
    horizon: Annotated[int, typer.Option("--horizon", "-H", min=1, max=512, help="Chunk length H.")] = 8,
    bins: Annotated[
        int, typer.Option("--bins", "-B", min=2, max=999999, help="Quantisation levels B.")
    ] = 1000,
    column: Annotated[str, typer.Option(help="Parquet column that holds the action vectors.")] = "action",
    head: Annotated[int, typer.Option(help="How many action strings to print.")] = 3,
) -> None:
    """Show the action strings a model would learn, and the round-trip error against the bound."""
    from vla0_data.convert.encode_preview import encode_preview
    from vla0_data.core.prompt import system_prompt
    from vla0_data.io.stats_file import load_stats

    st = load_stats(stats_path)
    pv = encode_preview(source, st, horizon, bins, column)
    out.print(system_prompt(horizon, st.dims, bins), label="system prompt")
    for i, t in enumerate(pv.texts[:head]):
        out.print(t, label=f"chunk {i} ({len(t)} chars)")
    table = Table(title=f"{len(pv.texts)} chunks from {pv.episodes} episode(s), H={horizon}, B={bins}")
    for col in ("dimension", "max round-trip error", "bound range/(2B)", "clipped values"):
        table.add_column(col, justify="right" if col != "dimension" else "left")
    for i, name in enumerate(st.names):
        table.add_row(name, f"{pv.max_error[i]:.3g}", f"{pv.bound[i]:.3g}", str(int(pv.clipped[i])))
    out.print(table)
