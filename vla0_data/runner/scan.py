"""What every job reads first: each source scanned (opened and planned, no image decoded) into its
episodes and what stats need, as plain functions of picklable arguments (for process pools and
Ray alike), and the deterministic train/validation split of the episodes found."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.core.prompt import check_instruction
from vla0_data.core.stats import ActionStats
from vla0_data.errors import Vla0Error
from vla0_data.sources import Episode, naming, open_recording

if TYPE_CHECKING:
    from vla0_data.curate.apply import Curation
    from vla0_data.sources.messages.episode import RecordingRef
    from vla0_data.sources.messages.planning import Streams


@dataclass(frozen=True)
class EpisodeInfo:
    """What the scan learns about one episode, without decoding an image."""

    source: str
    local_index: int
    n_frames: int
    task: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    camera_names: tuple[str, ...]
    stats: dict[str, Any] | None  # ActionStats.to_dict() of its actions, None if it has none
    drops: dict[str, dict[str, int]]
    repeated: dict[str, int]  # stream -> ticks repeating the previous message (fps above its rate)


def scan_source(
    path: str, spec: PipelineSpec, native: bool = False, curation: Curation | None = None, source: int = 0
) -> list[tuple[EpisodeInfo, Episode]]:
    """Open and plan one source (no image decoded): every episode with what stats need.

    The episodes come back picklable (their plan travels, their open file does not), so any
    worker can write any of them without planning the recording again. Their images decode at
    the spec's output size, or with ``native`` at the size they were recorded. The spec travels
    as it is (it was validated where it was read): a worker parses no TOML and imports no JSON
    Schema validator. ``curation`` (source number ``source``) maps instructions and filters
    frames before the stats are taken.
    """
    with naming(path):
        return _scan(path, spec, native, curation, source)


def _scan(
    path: str, spec: PipelineSpec, native: bool, curation: Curation | None, source: int
) -> list[tuple[EpisodeInfo, Episode]]:
    rec = open_recording(path, spec.format, spec.msg_files)
    try:
        out = _describe(path, list(rec.episodes(spec, _size(spec, native))), curation, source)
    finally:
        rec.close()
    for _, ep in out:
        base = getattr(ep, "base", ep)  # a filtered episode's reader
        if hasattr(base, "recording"):
            base.recording = None  # reopened on demand by whoever writes it
    return out


def _size(spec: PipelineSpec, native: bool) -> tuple[int, int] | None:
    return None if native else (spec.output.image_width, spec.output.image_height)


def _describe(
    path: str, eps: list[Episode], curation: Curation | None, source: int
) -> list[tuple[EpisodeInfo, Episode]]:
    """The planned episodes of a source, curated, each with what its stats need."""
    if curation is not None and curation.active:
        from vla0_data.curate.apply import curate_source

        eps = curate_source(eps, source, curation)
    out = []
    for i, ep in enumerate(eps):
        actions = ep.actions()
        names = ep.action_names or ActionStats.default_names(actions.shape[1])
        where = f"{path} episode {ep.index}"
        stats = ActionStats.from_array(actions, names, where=where) if len(actions) else None
        check_instruction(ep.task, where)
        ep.ticks()  # computed now, so that it travels with the episode
        info = EpisodeInfo(
            source=path,
            local_index=i,
            n_frames=ep.n_frames,
            task=ep.task,
            state_names=tuple(ep.state_names),
            action_names=tuple(names),
            camera_names=tuple(ep.camera_names),
            stats=stats.to_dict() if stats is not None else None,
            drops=ep.drops.to_dict(),
            repeated=dict(ep.repeated),
        )
        out.append((info, ep))
    return out


@dataclass(frozen=True)
class WindowTask:
    """Pass 1 over window ``window`` of ``windows`` equal log-time windows of one message
    recording (of format ``format``): a long recording's scan shared by several workers."""

    path: str
    spec: PipelineSpec
    format: str
    window: int
    windows: int


@dataclass(frozen=True)
class Window:
    """What pass 1 read of one window, and what planning needs of its recording."""

    ref: RecordingRef
    streams: Streams


def scan_window(task: WindowTask) -> Window | None:
    """Read one window of a message recording (no image decoded). None where the window cannot
    be read alone (not a message recording, or an error): the recording is then scanned whole,
    which reports the error in its own words."""
    from vla0_data.sources.messages import MessageRecording
    from vla0_data.sources.messages.planning import read_streams
    from vla0_data.sources.reopen import reopen_recording

    try:  # kept open for this process's next window, or part, of the same file
        rec = reopen_recording(task.path, task.format, task.spec.msg_files)
        if not isinstance(rec, MessageRecording):
            return None
        start, stop = window_bounds(rec.time_span(), task.window, task.windows)
        return Window(rec.ref(), read_streams(rec, task.spec, start, stop))
    except Vla0Error:
        return None


# A message recording is scanned in log-time windows of about this many bytes each, at most
# WINDOWS_PER_WORKER a worker: the workers take them as they come up and finish, so none waits
# for a slow one; a short recording's scan is not cut into windows that would each cost more
# than they share.
WINDOW_BYTES = 4 << 20
WINDOWS_PER_WORKER = 4


def windows_for(path: str, fmt: str, workers: int) -> int:
    """How many windows the scan of the recording at ``path`` (format ``fmt``) is cut into."""
    from pathlib import Path

    from vla0_data.sources import registry
    from vla0_data.storage.uri import is_uri

    if workers <= 1 or is_uri(path) or fmt not in registry.FORMATS or not registry.get(fmt).scans_in_windows:
        return 1
    root = Path(path)
    try:
        size = (
            sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
            if root.is_dir()
            else root.stat().st_size
        )
    except OSError:  # opening it reports why
        return 1
    return max(1, min(WINDOWS_PER_WORKER * workers, size // WINDOW_BYTES))


def window_bounds(span: tuple[int, int] | None, window: int, windows: int) -> tuple[int | None, int | None]:
    """Log-time bounds [start, stop) of window ``window``: equal shares of ``span``, the first
    open below and the last open above, so that the windows hold every message whatever the
    index said. Without a span the first window holds everything."""
    if span is None:
        return (None, None) if window == 0 else (0, 0)
    first, last = span
    cuts = [None] + [first + (last - first) * k // windows for k in range(1, windows)] + [None]
    return cuts[window], cuts[window + 1]


def scan_windows(
    path: str,
    spec: PipelineSpec,
    windows: list[Window | None],
    native: bool = False,
    curation: Curation | None = None,
    source: int = 0,
) -> list[tuple[EpisodeInfo, Episode]] | None:
    """:func:`scan_source`'s result from the windows of one recording, planned here (no file is
    opened: the plan is numpy work on the streams); the same episodes as one pass gives. None
    where a window could not be read alone or the windows disagree: scan it whole."""
    from vla0_data.sources.messages.planning import episodes_from_streams, merge_streams

    if any(w is None for w in windows):
        return None
    merged = merge_streams([w.streams for w in windows if w is not None])
    if merged is None:
        return None
    ref = windows[0].ref  # type: ignore[union-attr]
    with naming(path):
        eps = episodes_from_streams(ref, spec, _size(spec, native), merged)
        return _describe(path, list(eps), curation, source)


def scan_task(args: tuple[Any, ...] | WindowTask) -> list[tuple[EpisodeInfo, Episode]] | Window | None:
    """:func:`scan_source` on one (path, spec[, native[, curation, source]]) tuple, the form the
    engines submit; :func:`scan_window` on a :class:`WindowTask`."""
    if isinstance(args, WindowTask):
        return scan_window(args)
    return scan_source(*args)


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, val) episode ids: a seeded permutation picks round(n * fraction) for validation,
    at least one when the fraction is positive and there are two episodes or more."""
    if not 0 <= val_fraction < 1:
        raise Vla0Error(f"val_fraction must lie in [0, 1), got {val_fraction}")
    n_val = round(n * val_fraction)
    if val_fraction > 0 and n >= 2:
        n_val = min(max(n_val, 1), n - 1)
    val = sorted(np.random.default_rng(seed).permutation(n)[:n_val].tolist())
    return [i for i in range(n) if i not in set(val)], val
