"""``vla0-data export``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import writing
from vla0_data.cli._show import out


def export(
    sources: Annotated[list[str], typer.Argument(help=f"Recordings: {opt.RECORDINGS}; paths or URIs.")],
    out_dir: Annotated[
        str,
        typer.Option(
            "--out", "--output", "-o", help="Folder or URI (s3://...) for the LeRobot v3.0 dataset."
        ),
    ],
    pipeline: opt.PipelineOpt = None,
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
    workers: opt.WorkersOpt = None,
    engine: opt.EngineOpt = "local",
    ray_address: opt.RayAddressOpt = None,
    video: Annotated[
        str,
        typer.Option(
            "--video",
            help="auto (AV1 where PyAV has libsvtav1, else H.264), libsvtav1, libx264, mpeg4, or "
            "image (PNG in the parquet).",
        ),
    ] = "auto",
    crf: Annotated[int, typer.Option("--crf", help="Video quality (lower: better, larger).")] = 30,
    image_size: Annotated[
        str | None, typer.Option("--image-size", help="Per-camera WxH (default: as recorded).")
    ] = None,
    robot_type: Annotated[str, typer.Option("--robot-type", help="info.json's robot_type.")] = "unknown",
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace a dataset this command wrote.")
    ] = False,
    skip_bad_episodes: opt.SkipBadOpt = False,
    as_json: opt.JsonOpt = False,
    storage_endpoint: opt.StorageEndpointOpt = None,
) -> None:
    """Export recordings as a LeRobot v3.0 dataset (parquet, mp4, meta) that lerobot loads."""
    opt.warn_if_workers_unused(workers, engine, ray_address)
    from vla0_data.config.pipeline import Overrides
    from vla0_data.export import ExportOptions
    from vla0_data.export import export as export_recordings
    from vla0_data.sources.resolve import parse_image_size, resolve_spec, with_curation
    from vla0_data.storage.uri import display, is_uri

    sources, qualify = opt.locations(sources, storage_endpoint, pipeline)
    out_dir = qualify(out_dir)
    size = parse_image_size(image_size) if image_size else None
    spec = resolve_spec(
        sources,
        pipeline,
        camera or (),
        state,
        action,
        fps,
        task,
        Overrides(strict=False if skip_bad_episodes else None),
    ).without_storage()
    spec = with_curation(spec, locals())  # the curation options, by name
    options = ExportOptions(video=video, crf=crf, image_size=size, robot_type=robot_type)  # type: ignore[arg-type]
    with opt.phases() as progress:
        writing(None if is_uri(out_dir) else Path(out_dir), folder=True)
        r = export_recordings(
            sources,
            spec,
            out_dir,
            options,
            workers,
            engine,  # type: ignore[arg-type]
            overwrite,
            progress,
            ray_address=ray_address,
            allow_empty_task=task == "",
        )
    if as_json:
        from dataclasses import asdict

        opt.print_json(asdict(r))
        return
    out.print(
        f"wrote {display(out_dir)}: LeRobot v3.0, {r.episodes} episode(s), {r.frames} frames, "
        + (f"video {r.codec}" if r.codec else "images as PNG")
        + f"; {opt.engine_said(engine, r.workers, ray_address)}",
        soft_wrap=True,
    )
    for key, n in r.resized.items():
        out.print(f"{key}: {n} episode(s) recorded at another size, resized to the first episode's")
    opt.print_dropped(r.dropped)
    if r.resumed:
        out.print(f"resumed: {r.resumed} episode(s) were already encoded")
