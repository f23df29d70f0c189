"""``vla0-data`` commands. Each parses options, calls the Python API, and prints a summary.

Bad input ends in one line on stderr and exit code 2, never a traceback (set VLA0_DEBUG=1 to
see one).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from vla0_data import __version__
from vla0_data.core.prompt import system_prompt
from vla0_data.errors import Vla0Error
from vla0_data.io.stats_file import load_stats, save_stats
from vla0_data.jobs.inspect import inspect_recording, suggest_spec
from vla0_data.jobs.preview import encode_preview
from vla0_data.jobs.stats import merge_stats_files, stats_of_files

app = typer.Typer(
    name="vla0-data",
    help="Turn robot recordings into VLA-0 training data, train on it, and check it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
out = Console()


def _version(value: bool) -> None:
    if value:
        out.print(f"vla0-data {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    pass


def _stats_table(stats, title: str) -> Table:
    t = Table(title=title)
    for col in ("dimension", "min", "max", "mean", "std", *(("q01", "q99") if stats.sketch else ())):
        t.add_column(col, justify="right" if col != "dimension" else "left")
    q01 = stats.quantile(0.01) if stats.sketch else None
    q99 = stats.quantile(0.99) if stats.sketch else None
    for i, name in enumerate(stats.names):
        row = [name, *(f"{v[i]:.6g}" for v in (stats.min, stats.max, stats.mean, stats.std))]
        if q01 is not None and q99 is not None:
            row += [f"{q01[i]:.6g}", f"{q99[i]:.6g}"]
        t.add_row(*row)
    return t


@app.command()
def stats(
    sources: Annotated[
        list[Path] | None, typer.Argument(help="Action files (.npy of shape (N, D), or .parquet).")
    ] = None,
    out_path: Annotated[Path | None, typer.Option("--out", "-o", help="Write the stats JSON here.")] = None,
    column: Annotated[str, typer.Option(help="Parquet column that holds the action vectors.")] = "action",
    names: Annotated[str | None, typer.Option(help="Comma-separated dimension names.")] = None,
    quantiles: Annotated[
        bool, typer.Option("--quantiles", help="Also estimate q01/q99 (mergeable sketch).")
    ] = False,
    merge: Annotated[
        list[Path] | None, typer.Option("--merge", help="Merge these stats JSON files instead (repeatable).")
    ] = None,
) -> None:
    """Per-dimension count/min/max/mean/std of actions: exact, and mergeable across files."""
    if merge:
        if sources:
            raise Vla0Error("give either SOURCES or --merge files, not both")
        result = merge_stats_files(merge)
        origin = [str(p) for p in merge]
    else:
        if not sources:
            raise Vla0Error("no SOURCES given (see vla0-data stats --help)")
        dim_names = [n.strip() for n in names.split(",")] if names else None
        result = stats_of_files(sources, column, dim_names, quantiles)
        origin = [str(p) for p in sources]
    out.print(_stats_table(result, f"{result.count} action vectors, {result.dims} dimensions"))
    if out_path is not None:
        save_stats(result, out_path, origin)
        out.print(f"wrote {out_path}")


@app.command()
def encode(
    source: Annotated[
        Path, typer.Argument(help="Actions in time order (.npy, or .parquet split on episode_index).")
    ],
    stats_path: Annotated[Path, typer.Option("--stats", help="Stats JSON (from vla0-data stats).")],
    horizon: Annotated[int, typer.Option("--horizon", "-H", help="Chunk length H.")] = 8,
    bins: Annotated[int, typer.Option("--bins", "-B", help="Quantisation levels B.")] = 1000,
    column: Annotated[str, typer.Option(help="Parquet column that holds the action vectors.")] = "action",
    head: Annotated[int, typer.Option(help="How many action strings to print.")] = 3,
) -> None:
    """Show the action strings a model would learn, and the round-trip error against the bound."""
    st = load_stats(stats_path)
    pv = encode_preview(source, st, horizon, bins, column)
    out.print(f"[bold]system prompt[/bold]: {system_prompt(horizon, st.dims, bins)}")
    for i, t in enumerate(pv.texts[:head]):
        out.print(f"[bold]chunk {i}[/bold] ({len(t)} chars): {t}")
    table = Table(title=f"{len(pv.texts)} chunks from {pv.episodes} episode(s), H={horizon}, B={bins}")
    for col in ("dimension", "max round-trip error", "bound range/(2B)", "clipped values"):
        table.add_column(col, justify="right" if col != "dimension" else "left")
    for i, name in enumerate(st.names):
        table.add_row(name, f"{pv.max_error[i]:.3g}", f"{pv.bound[i]:.3g}", str(int(pv.clipped[i])))
    out.print(table)


@app.command()
def inspect(
    source: Annotated[
        Path, typer.Argument(help="A ROS bag (.bag, bag folder, .db3), an .mcap file, or a LeRobot dataset.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of tables.")] = False,
    suggest_pipeline: Annotated[
        Path | None,
        typer.Option("--suggest-pipeline", help="Write a pipeline spec (TOML) to edit and pass to convert."),
    ] = None,
) -> None:
    """List streams (type, count, rate, span), episodes, cameras and joint topics of a recording."""
    info = inspect_recording(source)
    if suggest_pipeline is not None:
        suggest_spec(source).save(suggest_pipeline)
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    t = Table(title=f"{info['path']} ({info['format']}, {info['episodes']} episode(s))")
    for col in ("stream", "type", "count", "rate Hz", "span s", "role"):
        t.add_column(col, justify="right" if col in ("count", "rate Hz", "span s") else "left")
    for s in info["streams"]:
        span = (s["end_ns"] - s["start_ns"]) / 1e9
        t.add_row(s["name"], s["type"], str(s["count"]), f"{s['rate_hz']:.1f}", f"{span:.1f}", s["role"])
    out.print(t)
    for p in info.get("problems", [])[:20]:
        out.print(f"[yellow]problem[/yellow]: {p}", highlight=False)
    if len(info.get("problems", [])) > 20:
        out.print(f"... and {len(info['problems']) - 20} more problem(s) (see --json)")
    if suggest_pipeline is not None:
        out.print(f"wrote {suggest_pipeline}")


@app.command()
def prompt(
    horizon: Annotated[int, typer.Option("--horizon", "-H")] = 8,
    dims: Annotated[int, typer.Option("--dims", "-D")] = 7,
    bins: Annotated[int, typer.Option("--bins", "-B")] = 1000,
) -> None:
    """Print the official VLA-0 system prompt for H, D and B."""
    typer.echo(system_prompt(horizon, dims, bins))


def main() -> None:
    try:
        app(standalone_mode=False)
    except Vla0Error as e:
        _fail(str(e))
    except (typer.Abort, KeyboardInterrupt):
        _fail("aborted", code=130)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except Exception as e:  # click usage errors (typer may vendor click) and anything unforeseen
        if callable(getattr(e, "show", None)) and isinstance(getattr(e, "exit_code", None), int):
            e.show()
            sys.exit(e.exit_code)
        if os.environ.get("VLA0_DEBUG"):
            raise
        _fail(f"internal error: {type(e).__name__}: {e} (set VLA0_DEBUG=1 for a traceback)", code=1)


def _fail(message: str, code: int = 2) -> None:
    Console(stderr=True).print(f"vla0-data: error: {message}", markup=False, highlight=False, soft_wrap=True)
    sys.exit(code)


if __name__ == "__main__":
    main()
