"""``vla0-data stats``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import names, writing
from vla0_data.cli._show import Table, out
from vla0_data.errors import Vla0Error


def stats(
    sources: Annotated[
        list[str] | None,
        typer.Argument(
            help=f"Recordings ({opt.RECORDINGS}; paths or URIs), or action arrays (.npy (N, D), .parquet)."
        ),
    ] = None,
    out_path: Annotated[
        str | None,
        typer.Option("--out", "--output", "-o", help="Write the stats JSON here (a path or a URI)."),
    ] = None,
    pipeline: opt.PipelineOpt = None,
    camera: opt.CameraOpt = None,
    state: opt.StateOpt = None,
    action: opt.ActionOpt = None,
    fps: opt.FpsOpt = None,
    val_fraction: Annotated[
        float | None,
        typer.Option("--val-fraction", help="Leave this share of episodes out, as convert does."),
    ] = None,
    workers: opt.WorkersOpt = None,
    engine: opt.EngineOpt = "local",
    ray_address: opt.RayAddressOpt = None,
    column: Annotated[
        str, typer.Option(help="Parquet column that holds the action vectors (array files).")
    ] = "action",
    dim_names: Annotated[
        str | None, typer.Option("--names", help="Comma-separated dimension names (array files).")
    ] = None,
    quantiles: Annotated[
        bool, typer.Option("--quantiles", help="Also estimate q01/q99 (array files; mergeable sketch).")
    ] = False,
    merge: Annotated[
        list[Path] | None, typer.Option("--merge", help="Merge these stats JSON files instead (repeatable).")
    ] = None,
    skip_bad_episodes: opt.SkipBadOpt = False,
    as_json: opt.JsonOpt = False,
    storage_endpoint: opt.StorageEndpointOpt = None,
) -> None:
    """Per-dimension count/min/max/mean/std of actions: exact, and mergeable across files."""
    opt.warn_if_workers_unused(workers, engine, ray_address)
    from vla0_data.config.pipeline import Overrides
    from vla0_data.sources.resolve import resolve_spec
    from vla0_data.stats.measure import merge_stats_files, stats_of_sources
    from vla0_data.storage.uri import display, is_uri

    sources, qualify = opt.locations(sources or [], storage_endpoint, pipeline)
    out_path = qualify(out_path) if out_path is not None else None
    writing(None if out_path is None or is_uri(out_path) else Path(out_path))
    if merge:
        if sources:
            raise Vla0Error("give either SOURCES or --merge files, not both")
        result = merge_stats_files(merge)
        origin = [str(p) for p in merge]
    else:
        if not sources:
            raise Vla0Error("no SOURCES given (see vla0-data stats --help)")
        origin = [display(p) for p in sources]
        with opt.phases() as progress:
            rec = stats_of_sources(
                sources,
                lambda: resolve_spec(
                    sources,
                    pipeline,
                    camera or (),
                    state,
                    action,
                    fps,
                    overrides=Overrides(
                        val_fraction=val_fraction, strict=False if skip_bad_episodes else None
                    ),
                ),
                column,
                names(dim_names) or None,
                quantiles,
                workers,
                progress=progress,
                engine=engine,  # type: ignore[arg-type]
                ray_address=ray_address,
            )
        result = rec.stats
        dropped = rec.dropped.to_dict()
        if rec.dropped.total and not as_json:
            out.print(
                f"{rec.episodes} episode(s); {rec.dropped.total} tick(s) dropped and not counted "
                f"({rec.dropped.summary()})"
            )
    if out_path is not None:
        from vla0_data.io.stats_file import save_stats
        from vla0_data.storage.commit import written_to

        with written_to(out_path) as local:
            save_stats(result, local, origin)
    if as_json:
        opt.print_json(
            {"stats": result.to_dict(), "dropped": dropped if not merge else {}, "sources": origin}
        )
        return
    out.print(stats_table(result, f"{result.count} action vectors, {result.dims} dimensions"))
    if out_path is not None:
        out.print(f"wrote {display(out_path)}")


def stats_table(stats, title: str) -> Table:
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
