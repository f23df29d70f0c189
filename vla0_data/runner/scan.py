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
    size = None if native else (spec.output.image_width, spec.output.image_height)
    try:
        eps = list(rec.episodes(spec, size))
        if curation is not None and curation.active:
            from vla0_data.curate.apply import curate_source

            eps = curate_source(eps, source, curation)
        out = []
        for i, ep in enumerate(eps):
            actions = ep.actions()
            names = ep.action_names or ActionStats.default_names(actions.shape[1])
            stats = (
                ActionStats.from_array(actions, names, where=f"{path} episode {ep.index}")
                if len(actions)
                else None
            )
            check_instruction(ep.task, f"{path} episode {ep.index}")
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
    finally:
        rec.close()
    for _, ep in out:
        base = getattr(ep, "base", ep)  # a filtered episode's reader
        if hasattr(base, "recording"):
            base.recording = None  # reopened on demand by whoever writes it
    return out


def scan_task(args: tuple[Any, ...]) -> list[tuple[EpisodeInfo, Episode]]:
    """:func:`scan_source` on one (path, spec[, native[, curation, source]]) tuple, the form the
    engines submit."""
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
