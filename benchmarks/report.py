"""The generated table of ``docs/benchmarks.md``: each row's ratio and target, with the date, the
usable CPU count and the command of the run that measured it, between two markers.

A run of some sections (``--only``) replaces the rows it measured and keeps the others, each
with the date and machine of its own run, so the table never mixes up where a figure came from.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from benchmarks.timing import Row

BEGIN = "<!-- bench:begin (written by `make bench`: edit the text around it, not this table) -->"
END = "<!-- bench:end -->"
HEADER = [
    "| benchmark | ratio | target | met | measured | note |",
    "|---|---:|---:|:-:|---|---|",
]


def table_line(row: Row, measured: str) -> str:
    ratio = "not measured" if math.isnan(row.ratio) else f"{row.ratio:.2f}x"
    met = "yes" if row.meets else "no"
    note = row.note.replace("|", "/").replace("\n", " ")
    return f"| {row.name} | {ratio} | ≥ {row.target:.3g}x | {met} | {measured} | {note} |"


def _name(line: str) -> str:
    return line.split("|")[1].strip()


def refresh(doc: Path, rows: list[Row], command: str, date: str, cpus: int) -> None:
    """Replace the rows of ``rows`` (by benchmark name) in ``doc``'s generated table, in place."""
    text = doc.read_text()
    found = re.search(re.escape(BEGIN) + r"\n(.*?)" + re.escape(END), text, flags=re.S)
    if not found:
        raise SystemExit(f"{doc}: no generated table (the lines {BEGIN!r} ... {END!r})")
    old = [line for line in found.group(1).splitlines() if line.startswith("| ") and line not in HEADER]
    measured = f"{date}, {cpus} CPUs, `{command}`"
    new = {r.name: table_line(r, measured) for r in rows}
    lines = [new.pop(_name(line), line) for line in old] + list(new.values())
    body = "\n".join([*HEADER, *lines]) + "\n"
    doc.write_text(text[: found.start(1)] + body + text[found.end(1) :])
