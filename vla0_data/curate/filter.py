"""A ``[filter]`` section applied to one episode: which planned frames stay, and why the others
went. Pure: the caller supplies the frozen-camera flags (see ``measure``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vla0_data.config.pipeline import FilterSpec
from vla0_data.curate import idle as idl
from vla0_data.errors import CurationError

STREAM = "filter"  # the drop table's stream for every frame the filter removed
# A frame removed for several reasons counts once, under the first of these.
REASONS = ("keep", "max_episode_seconds", "frozen_camera", "idle")


@dataclass(frozen=True)
class FrameFilter:
    keep: np.ndarray  # (n,) bool over the episode's planned frames
    removed: dict[str, int]  # reason -> frames removed for it (each frame counted once)


def check_ranges(ranges: tuple[tuple[int, int], ...], n: int, where: str) -> None:
    for a, b in ranges:
        if not 0 <= a < b <= n:
            raise CurationError(
                f"{where}: keep range [{a}, {b}] lies outside the episode's {n} frames "
                f"(0..{n}, stop exclusive)"
            )


def check_window(window: int, n: int, where: str) -> None:
    if window > n:
        raise CurationError(
            f"{where}: idle window of {window} frames is longer than the episode ({n} frames)"
        )


def frame_filter(
    spec: FilterSpec,
    actions: np.ndarray,
    ticks: np.ndarray,
    fps: float,
    threshold: np.ndarray | None,
    frozen: np.ndarray | None = None,
    ranges: tuple[tuple[int, int], ...] | None = None,
    where: str = "episode",
) -> FrameFilter:
    """The frames of one episode that ``spec`` keeps. ``threshold``: the idle thresholds (D,)
    (see :func:`vla0_data.curate.idle.thresholds`); ``frozen`` (n,): frames whose camera froze;
    ``ranges``: this episode's hand-kept ``[start, stop)`` ranges, if any."""
    n = len(actions)
    masks: dict[str, np.ndarray] = {}
    if ranges is not None:
        check_ranges(ranges, n, where)
        inside = np.zeros(n, dtype=bool)
        for a, b in ranges:
            inside[a:b] = True
        masks["keep"] = ~inside
    if spec.max_episode_seconds > 0 and n:
        t = (np.asarray(ticks, dtype=np.int64) - int(ticks[0])) / fps
        masks["max_episode_seconds"] = t >= spec.max_episode_seconds - 1e-9
    if spec.frozen_camera == "drop" and frozen is not None:
        masks["frozen_camera"] = np.asarray(frozen, dtype=bool)
    if spec.idle is not None and threshold is not None:
        check_window(spec.idle.window, n, where)
        m = idl.idle_mask(actions, threshold, spec.idle.window)
        masks["idle"] = idl.trim_edges(m, spec.idle.keep_edges) if spec.idle.keep_edges else m
    gone = np.zeros(n, dtype=bool)
    removed: dict[str, int] = {}
    for reason in REASONS:
        if reason in masks:
            new = masks[reason] & ~gone
            if new.any():
                removed[reason] = int(new.sum())
            gone |= new
    return FrameFilter(~gone, removed)
