"""The checks every job makes before any work: settings that make sense, sources that exist."""

from __future__ import annotations

import os
from collections.abc import Sequence

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.io.paths import check_recording_path
from vla0_data.sources import registry
from vla0_data.storage.uri import is_uri

# A local pool of more workers than this many per usable CPU only waits for them.
WORKERS_PER_CPU = 8


def check_run(spec: PipelineSpec, workers: int, engine: str = "local") -> None:
    """Refuse absurd settings before any work: the schema's bounds, finite numbers, workers."""
    from vla0_data.io.schemas import validate

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise Vla0Error(f"--workers must be a whole number of at least 1, got {workers!r}")
    if engine == "local":
        check_workers_here(workers, "a local pool", "--engine ray runs on a cluster's CPUs")
    validate(spec.to_dict(), "pipeline", "the pipeline spec (with the command-line options)")
    registry.check_name(spec.format)


def check_workers_here(workers: int, what: str, elsewhere: str) -> None:
    """Refuse more workers than ``what`` on this machine (a local pool, a Ray started here)
    could run: each is started at once, and 100000 asked of a 2-CPU machine would be started."""
    from vla0_data.runner.engine import usable_cpus

    cpus = usable_cpus()
    if workers > WORKERS_PER_CPU * cpus:
        raise Vla0Error(
            f"--workers {workers}: this machine has {cpus} usable CPU(s), and {what} of more than "
            f"{WORKERS_PER_CPU * cpus} workers only waits for them ({elsewhere})"
        )


def check_output_folder(sources: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str]) -> None:
    """Refuse an output folder that is a file, is a source, holds one or lies inside one: writing
    it (and with ``--overwrite`` emptying it) would change or delete the recording being read."""
    from pathlib import Path

    if is_uri(str(out)):
        return
    if Path(out).exists() and not Path(out).is_dir():
        raise Vla0Error(f"{out} is a file; give a folder to write into (a new one, or an empty one)")
    target = Path(out).resolve()
    for s in sources:
        if is_uri(str(s)):
            continue
        src = Path(s).resolve()
        if src == target or target in src.parents:
            raise Vla0Error(f"{out}: the output folder is or holds the source {s}; choose another --out")
        if src in target.parents:
            raise Vla0Error(f"{out}: the output folder lies inside the source {s}; choose another --out")


def check_sources_exist(sources: Sequence[str | os.PathLike[str]]) -> None:
    """Refuse a missing source at once: before a pool starts, whose workers a refused run would
    otherwise wait for before it exits. A URI is looked up in its storage (a missing bucket,
    wrong credentials or an unreachable endpoint are refused here, in one line)."""
    seen: dict[str, str] = {}
    for s in sources:
        key = str(s) if is_uri(str(s)) else os.path.realpath(s)
        if key in seen:
            raise Vla0Error(
                f"{s}: given twice (as {seen[key]} before); each recording is one source, read once"
            )
        seen[key] = str(s)
    for s in sources:
        check_recording_path(s)
