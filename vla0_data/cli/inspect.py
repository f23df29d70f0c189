"""``vla0-data inspect``: a recording's streams, or a shards folder's manifest in brief."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import RECORDINGS, print_json
from vla0_data.cli._show import Table, out, say
from vla0_data.errors import Vla0Error


def inspect(
    source: Annotated[
        str,
        typer.Argument(
            help=f"A recording ({RECORDINGS}), a shards folder or a mixture folder; a path or a URI (s3://...)."
        ),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of tables.")] = False,
    suggest_pipeline: Annotated[
        Path | None,
        typer.Option("--suggest-pipeline", help="Write a pipeline spec (TOML) to edit and pass to convert."),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a --suggest-pipeline file that holds another spec.")
    ] = False,
    verify: Annotated[
        bool,
        typer.Option(
            "--verify",
            help="A shards folder: also hash every shard and check every row against the manifest "
            "(reads every shard; without it only the manifest and the shards' footers are checked).",
        ),
    ] = False,
    storage_endpoint: opt.StorageEndpointOpt = None,
) -> None:
    """List streams (type, count, rate, span), episodes, cameras and joint topics of a recording;
    or summarise a folder written by convert (splits, H/D/B, stats, sources)."""
    from vla0_data.mixture.manifest import inspect_mixture, is_mixture_folder
    from vla0_data.shards.inspect import inspect_shards
    from vla0_data.shards.manifest import is_shards_folder
    from vla0_data.sources.inspect import inspect_recording
    from vla0_data.sources.suggest import suggest_spec

    found, _ = opt.locations([source], storage_endpoint)
    if len(found) != 1:
        raise Vla0Error(f"{source}: matches {len(found)} objects; inspect takes one")
    source = found[0]
    if is_shards_folder(source) or is_mixture_folder(source):
        if suggest_pipeline is not None:
            raise Vla0Error(
                f"{source}: a shards folder has no streams to suggest a pipeline from; the pipeline "
                "it was converted with is the manifest's 'config'"
            )
        summary = inspect_mixture(source) if is_mixture_folder(source) else inspect_shards(source, verify)
        if as_json:
            print_json(summary)
        elif summary["format"] == "mixture":
            from vla0_data.cli.mix import print_members

            print_members(
                summary,
                f"{summary['path']}: mixture of {len(summary['members'])} members, "
                f"{summary['epoch_rows']} rows an epoch",
            )
        else:
            _print_shards(summary)
        return
    if verify:
        raise Vla0Error(f"{source}: --verify checks a shards folder written by convert; this is a recording")
    info = inspect_recording(source)
    if suggest_pipeline is not None:
        suggestion = suggest_spec(source)
        if suggest_pipeline.is_file() and suggest_pipeline.read_text() != suggestion.text() and not overwrite:
            raise Vla0Error(
                f"{suggest_pipeline} exists and holds another spec (one edited since it was suggested?); "
                "give another name, or pass --overwrite to replace it"
            )
        suggestion.save(suggest_pipeline)
        for note in suggestion.notes:
            say(f"{suggest_pipeline}: {note}")
    if as_json:
        print_json(info)
        return
    _print_recording(info)
    if suggest_pipeline is not None:
        out.print(f"wrote {suggest_pipeline}")


def _print_recording(info: dict[str, Any]) -> None:
    t = Table(title=f"{info['path']} ({info['format']}, {info['episodes']} episode(s))")
    for col in ("stream", "type", "count", "rate Hz", "span s", "role"):
        t.add_column(col, justify="right" if col in ("count", "rate Hz", "span s") else "left")
    for s in info["streams"]:
        span = (s["end_ns"] - s["start_ns"]) / 1e9
        t.add_row(s["name"], s["type"], str(s["count"]), f"{s['rate_hz']:.1f}", f"{span:.1f}", s["role"])
    out.print(t)
    from vla0_data.sources.inspect import problem_classes

    problems = info.get("problems", [])
    for example, n in problem_classes(problems):
        like = f" (and {n - 1} more like it)" if n > 1 else ""
        out.print(f"{example}{like}", label="problem", style="yellow", highlight=False)
    if any(n > 1 for _, n in problem_classes(problems)):
        out.print(f"{len(problems)} problem(s) in all: --json lists every one")


def _print_shards(s: dict[str, Any]) -> None:
    im = s["image"]
    out.print(
        f"{s['path']}: shards of {s['horizon']}x{s['dims']} actions, B={s['bins']}, {s['fps']:g} Hz; "
        f"images {im['width']}x{im['height']} {im['format']} ({', '.join(im['cameras'])})",
        highlight=False,
    )
    from vla0_data.core.claims import describe

    out.print(describe(s["claims"]), highlight=False)
    t = Table(title="splits")
    for col in ("split", "episodes", "frames", "shards", "MB"):
        t.add_column(col, justify="left" if col == "split" else "right")
    for name, sp in s["splits"].items():
        t.add_row(name, str(sp["episodes"]), str(sp["frames"]), str(sp["shards"]), f"{sp['bytes'] / 1e6:.1f}")
    out.print(t)
    t = Table(title=f"stats ({s['stats']['source']}, {s['stats']['count']} vectors)")
    for col in ("dimension", "min", "max", "range/(2B)"):
        t.add_column(col, justify="left" if col == "dimension" else "right")
    for d in s["stats"]["dimensions"]:
        t.add_row(d["name"], f"{d['min']:.6g}", f"{d['max']:.6g}", f"{d['bound']:.3g}")
    out.print(t)
    t = Table(title="sources")
    for col in ("name", "format", "episodes"):
        t.add_column(col, justify="right" if col == "episodes" else "left")
    for src in s["sources"]:
        t.add_row(src["name"], src["format"], str(src["episodes"]))
    out.print(t)
    dropped = sum(n for reasons in s["dropped"].values() for n in reasons.values())
    if dropped:
        out.print(f"dropped: {dropped} tick(s) (vla0-data inspect --json lists them by stream and reason)")
    out.print(f"checked: {s['checked']}", highlight=False)
