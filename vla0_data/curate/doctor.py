"""``vla0-data doctor``: read recordings as a conversion would and report, per episode, what
curation looks at (idle spans, frozen cameras, clocks, flat dimensions, task text)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from vla0_data.config.pipeline import IdleSpec, PipelineSpec
from vla0_data.curate import dims as dm
from vla0_data.curate import filter as flt
from vla0_data.curate import idle as idl
from vla0_data.curate.apply import Curation
from vla0_data.curate.clock import stopped_s
from vla0_data.curate.frozen import frames_since_change
from vla0_data.curate.ids import episode_id
from vla0_data.curate.measure import (
    SMALL,
    CameraTrace,
    Clocks,
    StreamClock,
    Thumbnails,
    camera_traces,
    frame_index_clock,
    plan_traces,
)
from vla0_data.curate.report import DimReport, DoctorReport, EpisodeReport, StreamReport
from vla0_data.curate.tasks import shared_tasks, task_problem
from vla0_data.errors import Vla0Error
from vla0_data.sources import naming, open_recording
from vla0_data.sources.camera import CameraDecoder

Progress = Callable[[str, int, int], None]
PLOT_POINTS = 400  # clock offsets kept per stream for the picture


def doctor(
    sources: Sequence[str | os.PathLike[str]],
    spec: PipelineSpec | None = None,
    progress: Progress | None = None,
    adjust: Callable[[PipelineSpec], PipelineSpec] | None = None,
) -> DoctorReport:
    """Read every source under ``spec`` (None: a LeRobot dataset's own layout, or the pipeline
    ``inspect --suggest-pipeline`` guesses for a bag) and report what curation looks at. The
    spec's ``[filter]`` sets the idle window and thresholds and says what it would drop.
    ``adjust`` changes each guessed spec (the command line's filter flags, without a spec)."""
    from vla0_data.io.schemas import validate
    from vla0_data.shards.manifest import source_names

    if not sources:
        raise Vla0Error("no sources given")
    srcs = tuple(str(s) for s in sources)
    for s in srcs:
        if not os.path.exists(s):
            raise Vla0Error(f"{s}: No such file or directory")
    if spec is not None:
        validate(spec.to_dict(), "pipeline", "the pipeline spec (with the command-line options)")
    names = tuple(source_names(srcs))
    cur = Curation.of(spec.filter if spec else None, spec.task_map if spec else None, names, srcs)
    idle = (spec.filter.idle if spec and spec.filter else None) or IdleSpec()
    tolerance = spec.filter.frozen_tolerance if spec and spec.filter else 0.0
    episodes: list[EpisodeReport] = []
    streams: list[StreamReport] = []
    dims: list[DimReport] = []
    means: list[np.ndarray] = []
    for k, path in enumerate(srcs):
        with naming(path):
            got = _source(k, path, spec, cur, idle, tolerance, adjust)
        episodes += got[0]
        streams += got[1]
        dims += got[2]
        means += got[3]
        if progress:
            progress("read", k + 1, len(srcs))
    _mark_shared(episodes, means)
    return DoctorReport(episodes, streams, dims, idle.window, tolerance)


def _spec_for(
    path: str, spec: PipelineSpec | None, adjust: Callable[[PipelineSpec], PipelineSpec] | None
) -> PipelineSpec:
    if spec is not None:
        return spec
    from vla0_data.io.schemas import validate
    from vla0_data.sources.suggest import suggest_spec

    guessed = suggest_spec(path).spec
    guessed = adjust(guessed) if adjust else guessed
    validate(guessed.to_dict(), "pipeline", f"{path}: the guessed pipeline (with the command-line options)")
    return guessed


def _source(
    k: int,
    path: str,
    given: PipelineSpec | None,
    cur: Curation,
    idle: IdleSpec,
    tolerance: float,
    adjust: Callable[[PipelineSpec], PipelineSpec] | None,
) -> tuple[list[EpisodeReport], list[StreamReport], list[DimReport], list[np.ndarray]]:
    spec = _spec_for(path, given, adjust)
    rec = open_recording(path, spec.format, spec.msg_files)
    try:
        eps, clocks, thumbs = _scan(rec, spec)
        if not eps:
            raise Vla0Error(f"{path}: no episodes under this pipeline")
        if given is None:
            cur = Curation.of(spec.filter, spec.task_map, cur.names, cur.paths)
            idle = (spec.filter.idle if spec.filter else None) or idle
            tolerance = spec.filter.frozen_tolerance if spec.filter else tolerance
        counts = [len(eps) if j == k else 1 << 62 for j in range(len(cur.names))]
        if cur.task_map is not None:
            cur.task_map.check_episodes(cur.names, counts)
            for i, ep in enumerate(eps):
                text = cur.task_map.lookup(cur.names, cur.paths, k, i)
                if text is not None:
                    ep.task = text
        traces, streams = _traces_and_streams(spec, eps, cur.names[k], clocks, thumbs)
        frame_clocks = [frame_index_clock(ep) for ep in eps]
    finally:
        rec.close()
    actions = np.concatenate([ep.actions() for ep in eps])
    st = [ep.states() for ep in eps]
    states = np.concatenate(st) if all(s is not None and s.size for s in st) else None
    a_thr = idl.thresholds(idle.threshold, actions, path)
    s_thr = idl.default_threshold(states) if states is not None else None
    a_range = _range(actions)
    dim_reports = [_dims("action", eps[0].action_names, actions, a_thr, cur.names[k])]
    if states is not None:
        dim_reports.append(_dims("state", eps[0].state_names, states, s_thr, cur.names[k]))
    single = len(cur.names) == 1
    reports = []
    for i, (ep, tr, fc) in enumerate(zip(eps, traces, frame_clocks, strict=True)):
        a = ep.actions()
        s = ep.states()
        frozen = {c: t.frozen(tolerance) for c, t in tr.items()}
        would: dict[str, int] = {}
        if spec.filter is not None:
            any_frozen = np.logical_or.reduce(list(frozen.values())) if frozen else None
            ff = flt.frame_filter(
                spec.filter,
                a,
                ep.ticks(),
                ep.fps,
                a_thr,
                any_frozen,
                cur.keep_ranges(k, i),
                f"{path} episode {episode_id(cur.names[k], i, single)}",
            )
            would = ff.removed
        ticks = ep.ticks()
        reports.append(
            EpisodeReport(
                id=episode_id(cur.names[k], i, single),
                source=cur.names[k],
                index=i,
                frames=ep.n_frames,
                seconds=float(ticks[-1] - ticks[0] + 1) / ep.fps if len(ticks) else 0.0,
                task=ep.task,
                task_problem=task_problem(ep.task),
                idle_action=idl.idle_mask(a, a_thr, idle.window),
                idle_state=None if s is None or s_thr is None else idl.idle_mask(s, s_thr, idle.window),
                frozen=frozen,
                stale={c: frames_since_change(frozen[c], t.new) for c, t in tr.items()},
                motion=_motion(a, a_range),
                dropped=ep.drops.to_dict(),
                would_drop=would,
                frame_clock=fc,
            )
        )
    means = [ep.actions().mean(axis=0) if ep.n_frames else np.zeros(actions.shape[1]) for ep in eps]
    return reports, streams, dim_reports, [np.append(m, a_range) for m in means]


def _range(values: np.ndarray) -> np.ndarray:
    lo, hi = np.quantile(values, [0.01, 0.99], axis=0) if len(values) else (0.0, 0.0)
    return np.asarray(hi - lo, dtype=np.float64)


def _motion(actions: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """(n,) each frame's largest action step, as a share of its dimension's range."""
    if len(actions) < 2:
        return np.zeros(len(actions))
    step = np.abs(np.diff(actions, axis=0))
    share = np.divide(step, rng, out=np.zeros_like(step), where=rng > 0)
    return np.concatenate([[0.0], share.max(axis=1)])


def _dims(vector: str, names: Sequence[str], values: np.ndarray, thr: np.ndarray, source: str) -> DimReport:
    flat, near = dm.flat_dims(values)
    names = tuple(names) or tuple(f"{vector}_{i}" for i in range(values.shape[1]))
    return DimReport(source, vector, names, flat, near, dm.counter_dims(values), thr.tolist())


def _roles(spec: PipelineSpec) -> dict[str, str]:
    """The topics a conversion under ``spec`` reads, by role."""
    roles = {c.topic: "camera" for c in spec.cameras}
    if spec.state is not None:
        roles.setdefault(spec.state.topic, "state")
    if spec.action.source == "topic" and spec.action.vector is not None:
        roles.setdefault(spec.action.vector.topic, "action")
    return roles


def _scan(rec: object, spec: PipelineSpec) -> tuple[list, Clocks | None, Thumbnails | None]:
    """The episodes under ``spec``. For a message recording, the same pass (the plan reads every
    message of the streams the spec reads) also gathers their clocks and, where the cameras send
    still images, every camera message's thumbnail."""
    if not hasattr(rec, "backend"):
        return list(rec.episodes(spec, SMALL)), None, None  # type: ignore[attr-defined]
    from vla0_data.sources.extract import is_image_type
    from vla0_data.sources.messages.planning import plan_episodes

    backend = rec.backend  # type: ignore[attr-defined]
    types = backend.topics()
    # a missing or non-image camera topic is the plan's to refuse, naming it
    cams = {c.topic: types[c.topic].msgtype for c in spec.cameras if c.topic in types}
    still = all(is_image_type(m) and not CameraDecoder(m).is_video for m in cams.values())
    clocks = Clocks(backend, sorted(_roles(spec)))
    thumbs = Thumbnails(backend, cams) if still else None

    def observe(topic: str, t_log: int, raw: object) -> None:
        clocks.take(topic, t_log, raw)
        if thumbs is not None:
            thumbs.take(topic, t_log, raw)

    return plan_episodes(rec, spec, SMALL, observe=observe), clocks, thumbs  # type: ignore[arg-type]


def _traces_and_streams(
    spec: PipelineSpec, eps: list, source: str, clocks: Clocks | None, thumbs: Thumbnails | None
) -> tuple[list[dict[str, CameraTrace]], list[StreamReport]]:
    """Every episode's camera traces, from the scan's thumbnails where it took them, else frame
    by frame (video; LeRobot, whose clock is per episode: its timestamps against
    frame_index / fps); and the clocks of the streams the spec reads, where the scan took them."""
    streams = _streams(clocks.result(), _roles(spec), source) if clocks is not None else []
    if thumbs is None or not all(hasattr(e, "plan") for e in eps):
        return [camera_traces(ep) for ep in eps], streams
    per_topic = thumbs.result()
    return [plan_traces(ep, per_topic) for ep in eps], streams


def _streams(clocks: dict[str, StreamClock], roles: dict[str, str], source: str) -> list[StreamReport]:
    ends = [int(c.log_ns[-1]) for c in clocks.values() if len(c.log_ns)]
    end = max(ends) if ends else 0
    start = min((int(c.log_ns[0]) for c in clocks.values() if len(c.log_ns)), default=0)
    out = []
    for topic, c in clocks.items():
        offsets = np.zeros((0, 2))
        if c.stamp_ns is not None and len(c.log_ns):
            step = max(1, len(c.log_ns) // PLOT_POINTS)
            offsets = np.stack(
                [(c.log_ns[::step] - start) / 1e9, (c.stamp_ns[::step] - c.log_ns[::step]) / 1e6], axis=1
            )
        last = int(c.log_ns[-1]) if len(c.log_ns) else start
        out.append(StreamReport(source, topic, roles[topic], c.report, stopped_s(last, end), offsets))
    return out


def _mark_shared(episodes: list[EpisodeReport], means: list[np.ndarray]) -> None:
    """Flag a real instruction shared by episodes whose actions lie far apart (one layout only)."""
    if len(episodes) < 2 or len({len(m) for m in means}) != 1:
        return
    m = np.stack(means)
    d = m.shape[1] // 2
    spread = m[:, d:].max(axis=0)
    for i in shared_tasks([e.task for e in episodes], m[:, :d], spread):
        episodes[i] = replace(episodes[i], task_problem="shared")


def write_json(report: DoctorReport, path: str | os.PathLike[str]) -> Path:
    from vla0_data.io.jsonfile import write_json_atomic
    from vla0_data.io.schemas import validate

    doc = report.to_dict()
    validate(doc, "doctor_report", "doctor report")
    write_json_atomic(Path(path), doc)
    return Path(path)
