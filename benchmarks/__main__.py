"""Run every benchmark section and print (and optionally write) one markdown table."""

from __future__ import annotations

import argparse
import compileall
import datetime
import gc
import platform
import sys
from pathlib import Path

from benchmarks import (
    cluster,
    codec,
    convert,
    doctor,
    export,
    jumpstart,
    mixture,
    report,
    sources,
    storage,
    train,
)
from benchmarks.timing import markdown
from vla0_data.runner.engine import usable_cpus

SECTIONS = {
    "codec": codec.run,
    "sources": sources.run,
    "convert": convert.run,
    "export": export.run,
    "storage": storage.run,
    "cluster": cluster.run,
    "doctor": doctor.run,
    "train": train.run,
    "mixture": mixture.run,
    "jumpstart": jumpstart.run,
}


PACKAGE = Path(__file__).resolve().parents[1] / "vla0_data"


def byte_compile(package: Path = PACKAGE) -> None:
    """Write the package's bytecode, as pip does when it installs a wheel, so the whole-command
    rows time the command a user runs. From an editable install with ``PYTHONDONTWRITEBYTECODE``
    set (as on this project's machines) every start compiles each imported module from source,
    in the command and in its fork server: 0.05-0.1 s of a 30 s conversion's 1.1-1.3 s."""
    if not compileall.compile_dir(package, quiet=1):
        raise SystemExit(f"{package}: a module does not compile")


def settle_heap() -> None:
    """Collect what the sections before left, and freeze the rest out of the collector: each
    section's collections then scan its own objects only, as in a process of its own (the
    mixture row read 0.71x after the convert and doctor sections, 0.87-0.98x alone, 0.91x after
    them with this)."""
    gc.collect()
    gc.freeze()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("--out", type=Path, help="also write the table to this markdown file")
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="run only these sections")
    ap.add_argument(
        "--doc", type=Path, help="refresh the measured rows of this file's table (docs/benchmarks.md)"
    )
    args = ap.parse_args(argv)
    byte_compile()
    rows = []
    for name, fn in SECTIONS.items():
        if args.only and name not in args.only:
            continue
        print(f"running {name} ...", file=sys.stderr, flush=True)
        settle_heap()
        rows += fn()
    table = markdown(rows)
    cpus = usable_cpus()
    header = (
        f"# vla0-data benchmarks\n\nPython {platform.python_version()} on {platform.machine()}, "
        f"{cpus} usable CPUs\n\n"
    )
    print(table)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(header + table + "\n")
    if args.doc:
        only = "".join(f" --only {name}" for name in args.only or [])
        command = f"python -m benchmarks{only}" if only else "make bench"
        report.refresh(args.doc, rows, command, datetime.date.today().isoformat(), cpus)
    return 0


if __name__ == "__main__":
    sys.exit(main())
