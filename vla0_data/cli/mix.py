"""``vla0-data mix``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._shared import print_json, writing
from vla0_data.cli._show import Table, out


def mix(
    mixture: Annotated[Path, typer.Argument(help="The mixture file (TOML, schemas/mixture.schema.json).")],
    out_dir: Annotated[
        Path, typer.Option("--out", "--output", "-o", help="The folder to write mixture.json in.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print the mixture manifest as JSON.")] = False,
) -> None:
    """Check a mixture's members (manifests, shards, image layouts) and write its manifest:
    the folder train, inspect, preview and load_shards take."""
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MixtureSpec

    mixed = build_mixture(MixtureSpec.load(mixture))
    writing(out_dir, folder=True)
    path = mixed.write(out_dir)
    doc = mixed.to_dict()
    if as_json:
        print_json(doc)
        return
    print_members(doc, f"{mixed.spec.name}: {doc['epoch_rows']} rows an epoch ({mixed.spec.sampling})")
    for note in doc["notes"]:
        out.print(f"note: {note}", highlight=False)
    out.print(f"wrote {path}")


def print_members(doc: dict, title: str) -> None:
    t = Table(title=title)
    for col in ("member", "robot", "D", "H", "B", "rows", "weight", "share", "repeats/epoch"):
        t.add_column(col, justify="left" if col in ("member", "robot") else "right")
    for m in doc["members"]:
        t.add_row(
            m["name"],
            m["robot"],
            str(m["dims"]),
            str(m["horizon"]),
            str(m["bins"]),
            str(m["rows"]),
            f"{m['weight']:g}",
            f"{m['share']:.1%}",
            f"{m['repeats']:.3g}",
        )
    out.print(t)
