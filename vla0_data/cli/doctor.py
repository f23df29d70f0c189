"""``vla0-data doctor``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli import _shared as opt
from vla0_data.cli._shared import print_json, writing
from vla0_data.cli._show import Table, out


def doctor(
    sources: Annotated[
        list[Path], typer.Argument(help="Recordings: ROS bags, .mcap files, LeRobot datasets.")
    ],
    pipeline: opt.PipelineOpt = None,
    camera: opt.CameraOpt = None,
    state: opt.StateOpt = None,
    action: opt.ActionOpt = None,
    fps: opt.FpsOpt = None,
    task: Annotated[str | None, typer.Option("--task", help="The instruction for every episode.")] = None,
    task_map: opt.TaskMapOpt = None,
    idle_threshold: opt.IdleThresholdOpt = None,
    idle_window: opt.IdleWindowOpt = None,
    idle_keep_edges: opt.IdleEdgesOpt = None,
    frozen_camera: opt.FrozenOpt = None,
    min_episode_frames: opt.MinFramesOpt = None,
    max_episode_seconds: opt.MaxSecondsOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="Write the doctor picture (PNG).")] = None,
) -> None:
    """Report idle spans, frozen cameras, clock problems, flat dimensions and missing task text,
    per episode; with a [filter], what convert and export would drop."""
    from vla0_data.curate.doctor import doctor as run_doctor
    from vla0_data.sources import detect_format
    from vla0_data.sources.resolve import resolve_spec, with_curation

    flags = locals()  # the curation options, by name

    def curated(spec):  # type: ignore[no-untyped-def]
        return with_curation(spec, flags)

    guess = pipeline is None and not (camera or state or action)
    if guess and any(detect_format(s) != "lerobot" for s in sources):
        spec = None  # each bag read with the pipeline inspect --suggest-pipeline guesses
    else:
        spec = curated(resolve_spec(sources, pipeline, camera or (), state, action, fps, task))
    adjust = (lambda s: curated(s.with_overrides(fps=fps, task=task))) if spec is None else None
    with opt.phases() as progress:
        report = run_doctor(sources, spec, progress, adjust)  # type: ignore[arg-type]
    if plot is not None:
        from vla0_data.curate.plot import plot_doctor

        writing(plot)
        plot_doctor(report, plot)
    doc = report.to_dict()
    if as_json:
        from vla0_data.io.schemas import validate

        validate(doc, "doctor_report", "doctor report")
        print_json(doc)
        return
    _tables(doc)
    if plot is not None:
        out.print(f"wrote {plot}")


def _tables(doc: dict) -> None:  # type: ignore[type-arg]
    t = Table(title=f"episodes (idle window {doc['idle_window']} frames)")
    for col in ("episode", "frames", "s", "idle action", "idle state", "frozen", "would drop", "task"):
        t.add_column(col, justify="left" if col in ("episode", "task", "would drop") else "right")
    for e in doc["episodes"]:
        frozen = ", ".join(f"{c} {v['frames']}" for c, v in e["frozen"].items()) or "-"
        would = ", ".join(f"{k} {v}" for k, v in e["would_drop"].items()) or "-"
        task = e["task"] if not e["task_problem"] else f"{e['task']!r} ({e['task_problem']})"
        t.add_row(
            e["id"],
            str(e["frames"]),
            f"{e['seconds']:.1f}",
            str(e["idle_action"]["frames"]),
            "-" if e["idle_state"] is None else str(e["idle_state"]["frames"]),
            frozen,
            would,
            task,
        )
    out.print(t)
    if doc["streams"]:
        s = Table(title="streams")
        cols = (
            "source",
            "topic",
            "role",
            "messages",
            "Hz",
            "backwards",
            "gaps",
            "longest gap s",
            "offset ms",
            "drift ms",
            "stopped s",
        )
        for col in cols:
            s.add_column(col, justify="left" if col in ("source", "topic", "role") else "right")
        for r in doc["streams"]:
            s.add_row(
                r["source"],
                r["topic"],
                r["role"],
                str(r["messages"]),
                f"{r['rate_hz']:.1f}",
                str(r["backwards"]) + (" (stamps unset)" if r["unset_stamps"] else ""),
                str(r["gaps"]),
                f"{r['longest_gap_s']:.3f}",
                f"{r['offset_ms']:.1f}",
                f"{r['drift_ms']:.1f}",
                f"{r['stopped_s']:.2f}",
            )
        out.print(s)
    d = Table(title="dimensions")
    for col in ("source", "vector", "flat (min = max)", "nearly flat (q01 = q99)", "counter-like"):
        d.add_column(col)
    for r in doc["dims"]:
        d.add_row(
            r["source"],
            r["vector"],
            ", ".join(r["flat"]) or "-",
            ", ".join(r["nearly_flat"]) or "-",
            ", ".join(r["counters"]) or "-",
        )
    out.print(d)
    sm = doc["summary"]
    out.print(
        f"summary: {sm['episodes']} episode(s), {sm['frames']} frames; idle {sm['idle_action_frames']} "
        f"(action), {sm['idle_state_frames']} (state); frozen {sm['frozen_frames']}; "
        f"{sm['task_problems']} without a real instruction; {sm['clock_problems']} stream(s) with clock "
        f"problems; {sm['flat_dims']} flat and {sm['counter_dims']} counter-like dimension(s)"
        + (f"; the filter would drop {sm['would_drop']}" if sm["would_drop"] else ""),
        soft_wrap=True,
    )
