"""An episode with some of its planned frames left out (a ``[filter]``), as an Episode.

Its kept frames are renumbered 0..n-1; their ticks keep their places on the timeline, so a
removed span is a hole that no action chunk reaches across (``convert.chunks``) and that an
export's timestamps show.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np

from vla0_data.sources.model import Episode, Frame


class FilteredEpisode(Episode):
    def __init__(self, base: Episode, keep: np.ndarray) -> None:
        self.base = base
        self.keep = np.asarray(keep, dtype=bool)
        self.kept = np.flatnonzero(self.keep)
        self.source = base.source
        self.index = base.index
        self.task = base.task
        self.fps = base.fps
        self.state_names = base.state_names
        self.action_names = base.action_names
        self.camera_names = base.camera_names
        self.drops = base.drops  # the same counts: what reading the images drops lands here too
        self.repeated = base.repeated

    def __getattr__(self, name: str) -> Any:  # what a reader's episode has beyond the protocol
        if name == "base" or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.base, name)

    @property
    def n_frames(self) -> int:
        return len(self.kept)

    def actions(self) -> np.ndarray:
        return self.base.actions()[self.kept]

    def states(self) -> np.ndarray | None:
        s = self.base.states()
        return None if s is None else s[self.kept]

    def ticks(self) -> np.ndarray:
        return self.base.ticks()[self.kept]

    def frame_ranges(self, size: int) -> list[tuple[int, int]]:
        n = len(self.kept)
        if n == 0 or len(self.base.frame_ranges(size)) == 1:
            return [(0, n)]
        k = -(-n // size)
        return [(i * n // k, (i + 1) * n // k) for i in range(k)]

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        stop = len(self.kept) if stop is None else min(stop, len(self.kept))
        if start >= stop:
            return
        position = np.full(len(self.keep), -1, dtype=np.int64)
        position[self.kept] = np.arange(len(self.kept))
        for frame in self.base.frames(int(self.kept[start]), int(self.kept[stop - 1]) + 1):
            i = int(position[frame.index])
            if i >= 0:
                yield replace(frame, index=i)
