"""``vla0-data stats``: exact, mergeable action statistics over files."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from vla0_data.core.stats import DEFAULT_ALPHA, ActionStats
from vla0_data.errors import StatsError
from vla0_data.io.arrays import iter_action_batches
from vla0_data.io.stats_file import load_stats

if TYPE_CHECKING:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.runner.engine import Engine
    from vla0_data.sources.model import Drops


def stats_of_file(
    path: str | os.PathLike[str],
    column: str = "action",
    names: Sequence[str] | None = None,
    quantiles: bool = False,
    alpha: float = DEFAULT_ALPHA,
) -> ActionStats:
    """Stats of one file, accumulated batch by batch (memory bounded by one batch)."""
    acc: ActionStats | None = None
    row = 0
    for batch in iter_action_batches(path, column):
        dim_names = names or ActionStats.default_names(batch.shape[1])
        part = ActionStats.from_array(batch, dim_names, quantiles, alpha, str(path), row_offset=row)
        acc = part if acc is None else acc.merge(part)
        row += len(batch)
    if acc is None or acc.count == 0:
        raise StatsError(f"{path}: holds no actions")
    return acc


def stats_of_files(
    paths: Sequence[str | os.PathLike[str]],
    column: str = "action",
    names: Sequence[str] | None = None,
    quantiles: bool = False,
    alpha: float = DEFAULT_ALPHA,
) -> ActionStats:
    """Per-file stats merged in the given order (the result does not depend on the order)."""
    if not paths:
        raise StatsError("no input files given")
    parts = []
    for p in paths:
        s = stats_of_file(p, column, names, quantiles, alpha)
        if parts and s.dims != parts[0].dims:
            raise StatsError(f"{p}: has {s.dims} action dimensions, {paths[0]} has {parts[0].dims}")
        parts.append(s)
    return ActionStats.merge_all(parts)


def merge_stats_files(paths: Sequence[str | os.PathLike[str]]) -> ActionStats:
    if not paths:
        raise StatsError("no stats files to merge")
    loaded = [load_stats(p) for p in paths]
    for p, s in zip(paths[1:], loaded[1:], strict=True):
        if s.names != loaded[0].names:
            raise StatsError(
                f"{p}: dimensions {list(s.names)} differ from {paths[0]}: {list(loaded[0].names)}"
            )
    return ActionStats.merge_all(loaded)


ARRAY_SUFFIXES = (".npy", ".parquet")


def stats_of_sources(
    sources: Sequence[str | os.PathLike[str]],
    spec: Callable[[], PipelineSpec],
    column: str = "action",
    names: Sequence[str] | None = None,
    quantiles: bool = False,
    workers: int | None = 1,
    progress: Callable[[str, int, int], None] | None = None,
    engine: Engine = "local",
    ray_address: str | None = None,
) -> RecordingStats:
    """Stats over action arrays (every source a ``.npy``/``.parquet`` file) or over recordings,
    read with the spec ``spec()`` resolves to (asked only for recordings); ``progress(phase,
    done, total)`` after each recording is scanned."""
    from vla0_data.sources import registry
    from vla0_data.sources.model import Drops
    from vla0_data.storage.rpath import path_of

    paths = [path_of(p) for p in sources]  # a URI as a RemotePath
    if not paths:
        raise StatsError("no sources given")
    recording_suffixes = registry.suffixes()
    for p in paths:
        if p.is_file() and p.suffix.lower() not in (*ARRAY_SUFFIXES, *recording_suffixes):
            raise StatsError(
                f"{p}: unsupported file type {p.suffix or '(none)'}; expected action arrays "
                f"(.npy, .parquet) or recordings ({', '.join(recording_suffixes)}, or a folder: "
                f"{' or '.join(registry.folders())})"
            )
    if all(p.is_file() and p.suffix.lower() in ARRAY_SUFFIXES for p in paths):
        return RecordingStats(stats_of_files(paths, column, names, quantiles), 0, Drops())
    return stats_of_recordings([str(s) for s in sources], spec(), workers, engine, progress, ray_address)


@dataclass(frozen=True)
class RecordingStats:
    """Stats over recordings, with what was left out of them, as ``convert`` would count it."""

    stats: ActionStats
    episodes: int  # training episodes the stats cover
    dropped: Drops  # ticks by stream and reason, over those episodes


def stats_of_recordings(
    sources: Sequence[str | os.PathLike[str]],
    spec: PipelineSpec,
    workers: int | None = 1,
    engine: Engine = "local",
    progress: Callable[[str, int, int], None] | None = None,
    ray_address: str | None = None,
) -> RecordingStats:
    """Action stats over the training episodes of recordings, exactly as ``convert`` computes
    them: per-episode stats (computed in parallel, one task per source) merged in order;
    ``workers=None`` uses every usable CPU; ``engine`` and ``ray_address`` as for ``convert``.

    No image is decoded, so a format whose cameras do not decide which frames survive (a LeRobot
    dataset, registered with ``cameras_decide_frames=False``) is read without its cameras: its
    videos need not be there (unlike a bag's camera topics, whose message times decide which
    ticks are kept)."""
    from vla0_data.curate.apply import Curation
    from vla0_data.runner.checks import check_run, check_sources_exist
    from vla0_data.runner.engine import location, ray_engine, resolve_workers, run_tasks
    from vla0_data.runner.scan import scan_task, split_episodes
    from vla0_data.shards.manifest import source_names
    from vla0_data.sources import detect_format, registry
    from vla0_data.sources.model import Drops

    workers = resolve_workers(workers)
    check_run(spec, workers, engine)
    no_cameras = replace(spec, cameras=())
    srcs = tuple(str(s) for s in sources)
    check_sources_exist(srcs)
    curation = Curation.of(spec.filter, spec.task_map, tuple(source_names(srcs)), srcs)  # as convert
    tasks: list[Any] = []
    for k, s in enumerate(srcs):
        fmt = detect_format(s) if spec.format == "auto" else spec.format
        read = spec if registry.get(fmt).cameras_decide_frames else no_cameras
        where = location(s, engine)
        tasks.append((where, read, False, curation, k) if curation.active else (where, read))
    scanned = [0]

    def on_done(_: int) -> None:
        scanned[0] += 1
        if progress:
            progress("scan", scanned[0], len(tasks))

    with ray_engine(engine, workers, ray_address):
        per_source = run_tasks(scan_task, tasks, engine, workers, on_done=on_done)  # type: ignore[arg-type]
    infos = [info for per in per_source for info, _ in per]
    train, _ = split_episodes(len(infos), spec.output.val_fraction, spec.output.split_seed)
    parts = [ActionStats.from_dict(infos[i].stats) for i in train if infos[i].stats]
    if not parts:
        raise StatsError(f"no actions in the training episodes of {', '.join(map(str, sources))}")
    drops = Drops.merged(infos[i].drops for i in train)
    return RecordingStats(ActionStats.merge_all(parts), len(train), drops)
