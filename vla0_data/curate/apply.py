"""A conversion's curation of one source's episodes: the task map's instructions, then the
``[filter]``. Runs where the source is scanned (a worker), before the stats, so the stats are
those of the frames trained on."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vla0_data.config.pipeline import FilterSpec
from vla0_data.curate import filter as flt
from vla0_data.curate import idle as idl
from vla0_data.curate.episode import FilteredEpisode
from vla0_data.curate.ids import check_episodes, episode_id, parse_episode
from vla0_data.curate.measure import camera_traces
from vla0_data.curate.taskmap import TaskMap
from vla0_data.errors import CurationError
from vla0_data.sources.model import Drops, Episode


@dataclass(frozen=True)
class Curation:
    """What a conversion does to every source's episodes beyond reading them (picklable)."""

    filter: FilterSpec | None
    task_map: TaskMap | None
    names: tuple[str, ...]  # every source's name, as the shards' source column holds it
    paths: tuple[str, ...]

    @classmethod
    def of(
        cls,
        spec_filter: FilterSpec | None,
        task_map: str | None,
        names: tuple[str, ...],
        paths: tuple[str, ...],
    ) -> Curation:
        """From the spec's ``filter`` and ``task_map``, every key checked against the sources."""
        from vla0_data.curate.ids import check_keys

        tm = TaskMap.load(task_map) if task_map else None
        if tm is not None:
            tm.check_sources(names, paths)
        if spec_filter is not None:
            check_keys(list(spec_filter.keep), names, paths, "[filter] keep", sources_ok=False)
        return cls(spec_filter, tm, names, paths)

    @property
    def active(self) -> bool:
        return self.filter is not None or self.task_map is not None

    def keep_ranges(self, source: int, local: int) -> tuple[tuple[int, int], ...] | None:
        if self.filter is None:
            return None
        for key, ranges in self.filter.keep.items():
            if parse_episode(key, self.names) == (source, local):
                return ranges
        return None


def source_thresholds(spec: FilterSpec, eps: list[Episode], where: str) -> np.ndarray | None:
    """The idle thresholds for one source: given, or derived from all its episodes' actions."""
    if spec.idle is None or not eps:
        return None
    actions = np.concatenate([e.actions() for e in eps]) if eps else np.zeros((0, 0))
    return idl.thresholds(spec.idle.threshold, actions, where)


def curate_source(eps: list[Episode], source: int, cur: Curation) -> list[Episode]:
    """The source's episodes with their mapped instructions and filtered frames; an episode the
    filter leaves shorter than ``min_episode_frames`` is gone, its frames counted on the next."""
    if not cur.active:
        return eps
    path, name, single = cur.paths[source], cur.names[source], len(cur.names) == 1
    counts = [len(eps) if k == source else 1 << 62 for k in range(len(cur.names))]  # others: theirs
    if cur.task_map is not None:
        cur.task_map.check_episodes(cur.names, counts)
    if cur.filter is not None:
        check_episodes(list(cur.filter.keep), cur.names, counts, "[filter] keep")
    for i, ep in enumerate(eps):
        if cur.task_map is not None:
            text = cur.task_map.lookup(cur.names, cur.paths, source, i)
            if text is not None:
                ep.task = text
    f = cur.filter
    if f is None:
        return eps
    threshold = source_thresholds(f, eps, path)
    out: list[Episode] = []
    carried = Drops()
    for i, ep in enumerate(eps):
        where = f"{path} episode {episode_id(name, i, single)}"
        frozen = None
        if f.frozen_camera == "drop":
            traces = camera_traces(ep).values()
            frozen = np.logical_or.reduce([t.frozen(f.frozen_tolerance) for t in traces]) if traces else None
        ff = flt.frame_filter(
            f, ep.actions(), ep.ticks(), ep.fps, threshold, frozen, cur.keep_ranges(source, i), where
        )
        for reason, n in ff.removed.items():
            ep.drops.add(flt.STREAM, reason, n)
        kept = int(ff.keep.sum())
        if kept < max(f.min_episode_frames, 1):
            carried.update(ep.drops)
            carried.add(flt.STREAM, "short_episode", kept)
            carried.add("episode", "filtered_out")
            continue
        out.append(ep if kept == ep.n_frames else FilteredEpisode(ep, ff.keep))
    if not out:
        raise CurationError(
            f"{path}: the filter leaves no episode of at least {max(f.min_episode_frames, 1)} frame(s); "
            f"it would drop {carried.summary()}"
        )
    out[0].drops.update(carried)
    return out


def check_instructions(infos: Sequence[Any]) -> None:
    """Refuse episodes without an instruction (VLA-0's prompt is the task text); ``infos``: the
    scan's episode infos (``task``, ``source``, ``local_index``)."""
    empty = [e for e in infos if not e.task.strip()]
    if empty:
        e = empty[0]
        raise CurationError(
            f"{e.source}: {len(empty)} episode(s) have no instruction (episode {e.local_index} the first); "
            'give one with --task TEXT or a task map (--task-map FILE), or pass --task "" to train without'
        )
