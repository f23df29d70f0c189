"""What the command modules share: the console, the recording options, progress bars, parsing."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from vla0_data.errors import Vla0Error

out = Console()

Repeat = list[str] | None
# How to read recordings, from a spec or from topic flags (stats, convert, validate).
PipelineOpt = Annotated[
    Path | None, typer.Option("--pipeline", "-p", help="Pipeline spec (TOML) for recordings.")
]
CameraOpt = Annotated[Repeat, typer.Option("--camera", help="Camera topic (repeatable), without a spec.")]
StateOpt = Annotated[str | None, typer.Option("--state", help="State topic, without a spec.")]
ActionOpt = Annotated[str | None, typer.Option("--action", help="Action topic (absent: the next state).")]
FpsOpt = Annotated[float | None, typer.Option("--fps", help="Control rate (Hz).")]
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

# The folder or file a command is writing, for OS errors that name no path (a failed write()).
WRITING: list[Path] = []


def writing(path: Path | None) -> None:
    if path is not None:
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


@contextlib.contextmanager
def bar(what: str, total: int, unit: str = "rows") -> Iterator[Callable[[int], None]]:
    """A progress bar on stderr with its rate and the time left; yields ``advance(count)``."""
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
