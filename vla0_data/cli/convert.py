"""``vla0-data convert``."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import writing
from vla0_data.cli._show import Table, out
from vla0_data.errors import Vla0Warning
from vla0_data.storage.uri import display, is_uri


def convert(
    sources: Annotated[
        list[str],
        typer.Argument(help=f"Recordings: {opt.RECORDINGS}; paths or URIs (s3://bucket/runs/*.mcap)."),
    ],
    out_dir: Annotated[
        str,
        typer.Option(
            "--out", "--output", "-o", help="Output folder or URI (s3://...) for shards and manifest.json."
        ),
    ],
    pipeline: opt.PipelineOpt = None,
    horizon: Annotated[int | None, typer.Option("--horizon", "-H", help="Action chunk length H.")] = None,
    bins: Annotated[int | None, typer.Option("--bins", "-B", help="Quantisation levels B.")] = None,
    workers: opt.WorkersOpt = None,
    engine: opt.EngineOpt = "local",
    ray_address: opt.RayAddressOpt = None,
    val_fraction: Annotated[
        float | None, typer.Option("--val-fraction", help="Share of episodes for validation.")
    ] = None,
    image_size: Annotated[
        str | None, typer.Option("--image-size", help="Per-camera WxH, e.g. 224x224.")
    ] = None,
    image_format: Annotated[str | None, typer.Option("--image-format", help="jpeg or png.")] = None,
    shard_size_mb: Annotated[
        float | None, typer.Option("--shard-size-mb", help="Target shard size (MB).")
    ] = None,
    stats_path: Annotated[
        Path | None, typer.Option("--stats", help="Use these stats instead of computing them.")
    ] = None,
    camera: opt.CameraOpt = None,
    state: opt.StateOpt = None,
    action: opt.ActionOpt = None,
    fps: opt.FpsOpt = None,
    task: opt.TaskOpt = None,
    task_map: opt.TaskMapOpt = None,
    idle_threshold: opt.IdleThresholdOpt = None,
    idle_window: opt.IdleWindowOpt = None,
    idle_keep_edges: opt.IdleEdgesOpt = None,
    frozen_camera: opt.FrozenOpt = None,
    min_episode_frames: opt.MinFramesOpt = None,
    max_episode_seconds: opt.MaxSecondsOpt = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a conversion with another config.")
    ] = False,
    skip_bad_episodes: opt.SkipBadOpt = False,
    as_json: opt.JsonOpt = False,
    storage_endpoint: opt.StorageEndpointOpt = None,
) -> None:
    """Convert recordings into chunked (image, prompt, action text) SFT shards and a manifest."""
    from vla0_data.config.pipeline import Overrides
    from vla0_data.convert.run import convert as convert_recordings
    from vla0_data.io.stats_file import load_stats
    from vla0_data.runner.engine import resolve_workers
    from vla0_data.sources.resolve import parse_image_size, resolve_spec, with_curation

    opt.warn_if_workers_unused(workers, engine, ray_address)
    workers = resolve_workers(workers)
    sources, qualify = opt.locations(sources, storage_endpoint, pipeline)
    out_dir = qualify(out_dir)
    w, h = parse_image_size(image_size)
    spec = resolve_spec(
        sources,
        pipeline,
        camera or (),
        state,
        action,
        fps,
        task,
        Overrides(
            horizon=horizon,
            bins=bins,
            val_fraction=val_fraction,
            image_width=w,
            image_height=h,
            image_format=image_format,  # type: ignore[arg-type]  (the schema checks it)
            shard_size_mb=shard_size_mb,
            strict=False if skip_bad_episodes else None,
        ),
    ).without_storage()
    spec = with_curation(spec, locals())  # the curation options, by name
    given = load_stats(stats_path) if stats_path else None
    with opt.phases() as progress:
        writing(None if is_uri(out_dir) else Path(out_dir), folder=True)
        result = convert_recordings(
            sources,
            spec,
            out_dir,
            workers,
            engine,  # type: ignore[arg-type]
            given,
            overwrite,
            progress,
            ray_address,
            allow_empty_task=task == "",
        )
    m = result.manifest
    if as_json:
        opt.print_json(
            {
                "out": display(out_dir),
                "up_to_date": result.up_to_date,
                "resumed_parts": result.resumed_parts,
                "workers": workers,
                "engine": engine,
                "horizon": m.action.horizon,
                "dims": m.action.dims,
                "bins": m.action.bins,
                "splits": {
                    split: {
                        "episodes": m.counts.episodes[split],
                        "frames": m.counts.frames[split],
                        "shards": len(info.shards),
                        "clipped": sum(m.counts.clipped[split]),
                    }
                    for split, info in m.splits.items()
                },
                "dropped": m.counts.dropped,
                "repeated": m.counts.repeated,
            }
        )
        return
    if result.up_to_date:
        out.print(f"{display(out_dir)} is up to date (same sources and config)")
    t = Table(title=f"{display(out_dir)}: {m.action.horizon}x{m.action.dims} actions, B={m.action.bins}")
    for col in ("split", "episodes", "frames", "shards", "clipped values"):
        t.add_column(col, justify="left" if col == "split" else "right")
    for split, info in m.splits.items():
        t.add_row(
            split,
            str(m.counts.episodes[split]),
            str(m.counts.frames[split]),
            str(len(info.shards)),
            str(sum(m.counts.clipped[split])),
        )
    out.print(t)
    out.print(opt.engine_said(engine, workers, ray_address))
    opt.print_dropped(m.counts.dropped)
    if result.resumed_parts:
        out.print(f"resumed: {result.resumed_parts} part(s) were already written")
    if result.remade_parts:
        out.print(f"re-made: {result.remade_parts} part(s) a previous run wrote were damaged (checksum)")
    for stream, n in m.counts.repeated.items():
        warnings.warn(
            f"{n} frame(s) repeat the previous {stream} message: --fps {m.fps:g} is "
            f"above the {stream} stream's rate, so those "
            f"{'images' if stream.startswith('camera:') else 'vectors'} carry no new information",
            Vla0Warning,
            stacklevel=1,
        )
