"""What the command modules share: the recording options, progress bars, parsing, output checks."""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._show import Table, out
from vla0_data.errors import Vla0Error
from vla0_data.sources import registry


class _Lines:
    """Progress for a log, not a terminal: a line on stderr every few seconds
    (``VLA0_PROGRESS_SECONDS``, 5 by default), and one when a phase that printed completes; a job
    quicker than that prints nothing."""

    def __init__(self) -> None:
        self.every = float(os.environ.get("VLA0_PROGRESS_SECONDS", "5"))
        self.start: dict[str, float] = {}
        self.last: dict[str, float] = {}
        self.said_done: dict[str, tuple[int, int]] = {}  # a phase's last line is printed once

    def __call__(self, what: str, done: int, total: int, unit: str = "", note: str = "") -> None:
        now = time.monotonic()
        first = self.start.setdefault(what, now)
        finished = total > 0 and done >= total
        if finished and self.said_done.get(what) == (done, total):
            return
        if now - self.last.get(what, first) < self.every and not (finished and what in self.last):
            return
        self.last[what] = now
        if finished:
            self.said_done[what] = (done, total)
        elapsed = now - first
        rate = done / elapsed if elapsed > 0 else 0.0
        parts = [f"{what}: {done}/{total}{' ' + unit if unit else ''}"]
        if total:
            parts.append(f"{100 * done // total}%")
        if finished:
            parts.append(f"done in {elapsed:.1f} s")
        elif rate > 0:
            parts.append(f"{rate:.1f}/s, {(total - done) / rate:.0f} s left")
        if note:
            parts.append(note)
        print(", ".join(parts), file=sys.stderr, flush=True)


# The recordings the commands read, from the format registry (light: it imports no reader).
RECORDINGS = registry.labels()

Repeat = list[str] | None
# How to read recordings, from a spec or from topic flags (stats, convert, validate).
PipelineOpt = Annotated[
    Path | None, typer.Option("--pipeline", "-p", help="Pipeline spec (TOML) for recordings.")
]
CameraOpt = Annotated[Repeat, typer.Option("--camera", help="Camera topic (repeatable), without a spec.")]
StateOpt = Annotated[str | None, typer.Option("--state", help="State topic, without a spec.")]
ActionOpt = Annotated[str | None, typer.Option("--action", help="Action topic (absent: the next state).")]
FpsOpt = Annotated[float | None, typer.Option("--fps", help="Control rate (Hz).")]
JsonOpt = Annotated[
    bool, typer.Option("--json", help="Print the report as one JSON object on stdout instead of tables.")
]
SkipBadOpt = Annotated[
    bool,
    typer.Option(
        "--skip-bad-episodes",
        help="Skip (and count) episodes a LeRobot dataset flags as bad instead of refusing the run "
        "(the spec's strict = false).",
    ),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        "-w",
        help=(
            "Parallel worker processes (default: every CPU this process may use); the output is "
            "the same for any count."
        ),
        show_default=False,
    ),
]

# The [filter] and task-map flags of convert and export (over the spec's; see docs/curation.md).
TaskOpt = Annotated[
    str | None,
    typer.Option("--task", help='The instruction for every episode (--task "": none, on purpose).'),
]
TaskMapOpt = Annotated[
    Path | None, typer.Option("--task-map", help="CSV or JSON: episode id or source -> instruction.")
]
IdleThresholdOpt = Annotated[
    str | None,
    typer.Option(
        "--idle-threshold",
        help="Drop idle frames: the most every action dimension may move over the window, in its "
        "units (one number, or one per dimension, comma-separated).",
    ),
]
IdleWindowOpt = Annotated[int | None, typer.Option("--idle-window", help="Frames an idle stretch lasts.")]
IdleEdgesOpt = Annotated[
    int | None, typer.Option("--idle-keep-edges", help="Frames kept at each end of an idle span.")
]
FrozenOpt = Annotated[
    str | None, typer.Option("--frozen-camera", help="drop: drop frames whose camera froze; keep.")
]
MinFramesOpt = Annotated[
    int | None, typer.Option("--min-episode-frames", help="Drop episodes left with fewer frames.")
]
MaxSecondsOpt = Annotated[
    float | None, typer.Option("--max-episode-seconds", help="Drop frames past this time in an episode.")
]

StorageEndpointOpt = Annotated[
    str | None,
    typer.Option(
        "--storage-endpoint",
        help=(
            "S3-compatible endpoint for s3:// URIs, e.g. http://127.0.0.1:9000 (default: the pipeline "
            "spec's [storage], else VLA0_S3_ENDPOINT, else AWS_ENDPOINT_URL)."
        ),
        show_default=False,
    ),
]
EngineOpt = Annotated[
    str,
    typer.Option(
        "--engine", help="local (process pool) or ray (a local Ray, or the cluster of --ray-address)."
    ),
]
RayAddressOpt = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help=(
            "With --engine ray: join this running Ray cluster (host:port, auto, ray://host:port; "
            "default: RAY_ADDRESS, else start a local Ray)."
        ),
        show_default=False,
    ),
]


def storage_of(endpoint: str | None, pipeline: str | Path | None) -> tuple[str | None, str | None]:
    """(endpoint, region) for URIs: the option, else the pipeline spec's ``[storage]`` section."""
    region = None
    if pipeline is not None:
        from vla0_data.config.pipeline import PipelineSpec

        st = PipelineSpec.load(pipeline).storage
        endpoint, region = endpoint or st.endpoint or None, st.region or None
    return endpoint, region


def locations(
    sources: list[str], endpoint: str | None = None, pipeline: str | Path | None = None
) -> tuple[list[str], Callable[[str], str]]:
    """The sources with their URI globs expanded, and how to qualify any other URI the command
    is given (its ``--out``), both with the endpoint and region applied. The pipeline spec is
    read for its ``[storage]`` only where a location is a URI: the command reads it again anyway."""
    from vla0_data.storage.uri import expand_sources, is_uri, with_endpoint

    storage = functools.cache(lambda: storage_of(endpoint, pipeline))

    def qualify(loc: str) -> str:
        return with_endpoint(str(loc), *storage()) if is_uri(str(loc)) else str(loc)

    if not any(is_uri(str(s)) for s in sources):
        return [str(s) for s in sources], qualify
    return expand_sources(sources, *storage()), qualify


# The folder or file a command is writing, for OS errors that name no path (a failed write()).
WRITING: list[Path] = []


def writing(path: Path | None, folder: bool = False) -> None:
    """``path`` is what this command writes (an OS error is named by it); a file's name that is
    a folder is refused now, before the work (a model loaded, a replay run) that ends in it."""
    if path is not None:
        if not folder and path.is_dir():
            raise Vla0Error(f"{path} is a folder; give the name of a file to write")
        WRITING.append(path)


def ints(text: str | None, what: str) -> list[int] | None:
    """``"1, 2,3"`` as [1, 2, 3]; ``None`` as None."""
    if text is None:
        return None
    try:
        return [int(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise Vla0Error(f"{what}: expected comma-separated integers, got {text!r}") from None


def names(text: str | None) -> tuple[str, ...]:
    """``"a, b"`` as ("a", "b"); ``None`` as ()."""
    return tuple(n.strip() for n in text.split(",")) if text else ()


def engine_said(engine: str, workers: int, ray_address: str | None) -> str:
    """Where the run's tasks ran, for its summary line: worker processes here, a local Ray of
    ``workers`` CPUs, or a joined cluster (which uses every CPU it has, whatever ``--workers``)."""
    if engine != "ray":
        return f"{workers} worker process(es)"
    from vla0_data.runner.engine import ray_address as joined

    where = joined(ray_address)
    return "engine ray (" + (f"the cluster at {where}" if where else f"a local Ray of {workers} CPU(s)") + ")"


def warn_if_workers_unused(workers: int | None, engine: str, ray_address: str | None) -> None:
    """``--workers`` given for a cluster the command joins: said, since Ray runs a task on every
    free CPU of the cluster and the count sizes only a Ray the command starts itself."""
    if workers is None or engine != "ray":
        return
    from vla0_data.runner.engine import ray_address as joined

    if where := joined(ray_address):
        import warnings

        from vla0_data.errors import Vla0Warning

        warnings.warn(
            f"--workers {workers} has no effect on the cluster at {where}: its tasks run on every "
            "free CPU of it (--workers sizes a Ray the command starts, without an address)",
            Vla0Warning,
            stacklevel=2,
        )


def log_lines() -> Callable[..., None] | None:
    """Where stderr is a log, not a terminal, the progress reporter that writes it lines (and
    the libraries' own bars off); None at a terminal."""
    if sys.stderr.isatty():
        return None
    with contextlib.suppress(ImportError):
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
    with contextlib.suppress(ImportError):
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()
    return _Lines()


@contextlib.contextmanager
def bar(what: str, total: int, unit: str = "rows") -> Iterator[Callable[[int], None]]:
    """A progress bar on stderr with its rate and the time left (lines, when stderr is not a
    terminal); yields ``advance(count)``."""
    if not sys.stderr.isatty():
        lines, done = _Lines(), [0]

        def step(rows: int) -> None:
            done[0] += rows
            lines(what, done[0], total, unit)

        lines(what, 0, total, unit)
        yield step
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn(what),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TextColumn("[progress.data.speed]{task.fields[rate]}"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as progress:
        task = progress.add_task(what, total=total, rate="")

        def advance(rows: int) -> None:
            progress.advance(task, rows)
            speed = progress.tasks[0].speed
            progress.update(task, rate=f"{speed:.2f} {unit}/s" if speed else "")

        yield advance


@contextlib.contextmanager
def phases() -> Iterator[Callable[[str, int, int], None]]:
    """One progress bar per phase of a job (scan, write, ...) on stderr, gone when it ends;
    yields the ``progress(phase, done, total)`` callback the Python API takes. When stderr is
    not a terminal, a line every few seconds instead."""
    if not sys.stderr.isatty():
        yield _Lines()
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        ids: dict[str, int] = {}

        def progress(phase: str, done: int, total: int) -> None:
            if phase not in ids:
                ids[phase] = bar.add_task(phase, total=total)
            bar.update(ids[phase], completed=done)

        yield progress


def print_json(doc: object) -> None:
    """A report for a script: one JSON object on stdout."""
    import json

    from vla0_data.cli.entry import stdout_back

    stdout_back()
    typer.echo(json.dumps(doc, indent=2, default=str))


def print_dropped(dropped: Mapping[str, Mapping[str, int]]) -> None:
    """What a job dropped, as a table of stream, reason and count (nothing when nothing was)."""
    if not dropped:
        return
    d = Table(title="dropped")
    for col in ("stream", "reason", "count"):
        d.add_column(col, justify="right" if col == "count" else "left")
    for stream, reasons in dropped.items():
        for reason, n in reasons.items():
            d.add_row(stream, reason, str(n))
    out.print(d)
