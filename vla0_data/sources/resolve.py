"""The pipeline spec a command runs with: a file, topic flags, or the spec a recording carries of
itself (a LeRobot dataset's defaults: a format registered with ``own_spec``)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from vla0_data.config.pipeline import ActionSpec, CameraSpec, Overrides, PipelineSpec, VectorSpec
from vla0_data.errors import Vla0Error
from vla0_data.sources import detect_format, open_recording, registry


def camera_name(topic: str, taken: set[str]) -> str:
    """A short unique camera name from a topic: /camera/front/image/compressed -> camera_front."""
    base = re.sub(r"[^A-Za-z0-9]+", "_", topic.strip("/")).strip("_")
    base = re.sub(r"(?:_?(?:image_raw|image_rect|image|compressed|color))+$", "", base) or base or "camera"
    while base in taken:
        base += "_"
    taken.add(base)
    return base


def parse_image_size(text: str | None) -> tuple[int | None, int | None]:
    """``224x224`` as (width, height); ``None`` as (None, None): keep the spec's."""
    if not text:
        return None, None
    m = re.fullmatch(r"(\d+)[xX](\d+)", text)
    if not m:
        raise Vla0Error(f"--image-size must look like 224x224, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _own_spec(sources: Sequence[str | Path], under_a_file: bool = False) -> PipelineSpec | None:
    """The spec the first recording carries of itself, when every one carries one; else None.
    ``under_a_file``: a spec file will be laid over it, and may supply what the recording's own
    lacks (its action feature), so the recording's refusal is not final."""
    try:
        fmts = [detect_format(s) for s in sources]
    except Vla0Error:
        if under_a_file:
            return None  # a missing or unknown source: the command refuses it by name later
        raise
    if not fmts or not all(registry.get(f).own_spec for f in fmts):
        return None
    rec = open_recording(sources[0], fmts[0])
    try:
        return rec.default_spec()
    except Vla0Error:
        if under_a_file:
            return None
        raise
    finally:
        rec.close()


def resolve_spec(
    sources: Sequence[str | Path],
    pipeline: str | Path | None = None,
    cameras: Sequence[str] = (),
    state: str | None = None,
    action: str | None = None,
    fps: float | None = None,
    task: str | None = None,
    overrides: Overrides | None = None,
) -> PipelineSpec:
    """The spec from ``pipeline``, else from topic flags, else the one the recordings carry (a
    LeRobot dataset's info.json); ``fps``, ``task`` and ``overrides`` (horizon, bins, ...)
    replace its settings."""
    flags = bool(cameras or state or action)
    if pipeline is not None:
        if flags:
            raise Vla0Error("give either --pipeline or --camera/--state/--action, not both")
        # over recordings that carry a spec of their own, a spec file needs to name only what it
        # changes (strict = false, a task, ...): the rest comes from the recording, as with no file
        spec = PipelineSpec.load(pipeline, _own_spec(sources, under_a_file=True))
    elif flags:
        if not state and not action:
            raise Vla0Error("name the state topic (--state) or a command topic (--action)")
        taken: set[str] = set()
        spec = PipelineSpec(
            name="cli",
            cameras=tuple(CameraSpec(camera_name(c, taken), c) for c in cameras),
            state=VectorSpec(state) if state else None,
            action=ActionSpec("topic", VectorSpec(action)) if action else ActionSpec("next_state"),
        )
    else:
        own = _own_spec(sources)
        if own is None:
            raise Vla0Error(
                f"{registry.without_own_spec()} need a spec: pass --pipeline FILE, or --state TOPIC "
                "[--camera TOPIC ...] [--action TOPIC] [--fps HZ] (see vla0-data inspect --suggest-pipeline)"
            )
        spec = own
    given = overrides or Overrides()
    fps = fps if fps is not None else given.fps
    return replace(given, fps=fps, task=task if task is not None else given.task).apply(spec)


# The command line's curation options (convert, export, doctor), by parameter name.
CURATION_FLAGS = (
    "task_map",
    "idle_threshold",
    "idle_window",
    "idle_keep_edges",
    "frozen_camera",
    "min_episode_frames",
    "max_episode_seconds",
)


def with_curation(spec: PipelineSpec, flags: Mapping[str, Any]) -> PipelineSpec:
    """``spec`` with the command line's filter and task-map options over its ``[filter]`` and
    ``task_map``: ``flags`` holds them by :data:`CURATION_FLAGS` name (a command passes its
    ``locals()``; other names are ignored), None keeping the spec's. ``idle_threshold``: one
    number or one per dimension, comma-separated; any idle option turns the idle filter on."""
    from vla0_data.config.pipeline import FilterSpec, IdleSpec

    got = {k: flags.get(k) for k in CURATION_FLAGS}
    if got["task_map"] is not None:
        spec = replace(spec, task_map=str(got["task_map"]))
    if all(v is None for k, v in got.items() if k != "task_map"):
        return spec
    f = spec.filter or FilterSpec()
    text, window, edges = got["idle_threshold"], got["idle_window"], got["idle_keep_edges"]
    if text is not None or window is not None or edges is not None:
        idle = f.idle or IdleSpec()
        threshold = idle.threshold
        if text is not None:
            try:
                values = tuple(float(v) for v in text.split(",") if v.strip())
            except ValueError:
                raise Vla0Error(f"--idle-threshold: expected numbers, got {text!r}") from None
            threshold = values[0] if len(values) == 1 else values
        idle = replace(
            idle,
            threshold=threshold,
            window=idle.window if window is None else window,
            keep_edges=idle.keep_edges if edges is None else edges,
        )
        f = replace(f, idle=idle)
    for name in ("frozen_camera", "min_episode_frames", "max_episode_seconds"):
        if got[name] is not None:
            f = replace(f, **{name: got[name]})
    return replace(spec, filter=f)
