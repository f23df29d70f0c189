"""``vla0-data predict``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._shared import bar, ints, writing
from vla0_data.cli._show import Table, out
from vla0_data.errors import Vla0Error


def predict(
    policy_dir: Annotated[Path, typer.Argument(help="A folder written by vla0-data train.")],
    shards: Annotated[Path, typer.Option("--shards", help="Shards to predict on (validation split if any).")],
    n: Annotated[int, typer.Option("--n", help="How many rows (without --episodes).")] = 32,
    episodes: Annotated[
        str | None, typer.Option("--episodes", help="Comma-separated episode ids: every frame of each.")
    ] = None,
    out_path: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "--output",
            "-o",
            help="Write one JSON line per row here (what validate --predictions reads).",
        ),
    ] = None,
    report: Annotated[Path | None, typer.Option("--report", help="Write the report as JSON.")] = None,
    batch_size: Annotated[int, typer.Option("--batch-size", help="Rows per generate call.")] = 8,
    robot: Annotated[
        str | None, typer.Option("--robot", help="A mixture's policy: decode for this robot's member.")
    ] = None,
    member: Annotated[
        str | None, typer.Option("--member", help="A mixture's policy: decode with this member's stats.")
    ] = None,
) -> None:
    """Predict on held-out rows: decode statuses and action error in physical units."""
    from vla0_data.io.jsonfile import write_json_atomic
    from vla0_data.train.policy import Vla0Policy
    from vla0_data.train.predict import (
        checked_before_loading,
        choose_rows,
        predict_records,
        resolve_member,
        summarise,
        write_predictions,
    )

    if n < 1 or batch_size < 1:
        raise Vla0Error(f"--n and --batch-size must be at least 1, got {n} and {batch_size}")
    writing(out_path)
    writing(report)
    wanted = ints(episodes, "--episodes")
    chosen = checked_before_loading(policy_dir, shards, None if episodes else n, wanted)
    policy = Vla0Policy.from_pretrained(policy_dir)
    name, source = resolve_member(policy, shards, robot, member)
    split, rows = chosen or choose_rows(source, None if episodes else n, wanted)
    with bar("predict", len(rows)) as advance:
        records = list(predict_records(policy, rows, batch_size, advance, member=name))
    if out_path is not None:
        write_predictions(out_path, records)
    rep = summarise(records, rows, policy.head(member=name).codec, split, out_path)
    who = f"member {name}: " if name else ""
    t = Table(title=f"{who}{rep['rows']} {rep['split']} rows; statuses: {rep['statuses']}")
    for col in ("dimension", "mean |error|", "max |error|", "quantisation bound"):
        t.add_column(col, justify="left" if col == "dimension" else "right")
    for name in rep["quantisation_bound"]:
        t.add_row(
            name,
            f"{rep['mean_abs_error'].get(name, float('nan')):.4g}",
            f"{rep['max_abs_error'].get(name, float('nan')):.4g}",
            f"{rep['quantisation_bound'][name]:.4g}",
        )
    out.print(t)
    if out_path is not None:
        out.print(f"wrote {out_path} ({len(records)} predictions)")
    if report:
        write_json_atomic(report, rep)
        out.print(f"wrote {report}")
