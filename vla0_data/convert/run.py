"""``vla0-data convert``: recordings to chunked (image, prompt, action text) SFT shards.

Three steps. *Scan* every source (no image decoded) to list its episodes and their actions'
stats. *Write* each episode's rows, less the action text, to a part file in ``DIR/.work`` as soon
as its source is scanned, so writing overlaps the other sources' scans (in parallel; a part is
written atomically, so a killed run resumes from the parts it finished). Once every source is
scanned, the episodes are split into train and validation deterministically and the stats are
merged over the training episodes. *Assemble* the parts, in episode order, into shards of equal
row counts, adding the action text, and write the manifest last. The output depends only on the
inputs and the config, never on the worker count or engine.

An output URI (``s3://bucket/prefix``) runs the same steps with ``PREFIX/.work`` in the store:
every task reads its source and PUTs its part or shard itself, and this process writes only the
card and the manifest (:mod:`vla0_data.convert.remote`), so the workers may be on any machine.
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data._version import __version__
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.tasks import FRAMES_PER_PART, WriteTask, part_meta_path, write_episode
from vla0_data.core.prompt import system_prompt
from vla0_data.core.stats import ActionStats
from vla0_data.curate.apply import Curation, check_instructions
from vla0_data.curate.taskmap import TaskMap
from vla0_data.errors import CurationError, Vla0Error, Vla0Warning
from vla0_data.io.durable import is_temp_name, remove_temps, replace_durably, temp_path, written
from vla0_data.io.folders import nothing_done
from vla0_data.io.jsonfile import read_json
from vla0_data.io.lock import LOCK, FolderLock
from vla0_data.runner.checks import check_output_folder, check_run, check_sources_exist
from vla0_data.runner.engine import (
    Engine,
    location,
    make_pool,
    ray_engine,
    resolve_workers,
    run_chained,
    run_tasks,
)
from vla0_data.runner.progress import ChainProgress, Progress
from vla0_data.runner.scan import (
    EpisodeInfo,
    Window,
    WindowTask,
    scan_source,
    scan_task,
    scan_windows,
    split_episodes,
    windows_for,
)
from vla0_data.shards.card import CARD, shards_card
from vla0_data.shards.manifest import (
    BINDING_KEY,
    MANIFEST,
    STATS_KEY,
    WORK,
    ActionLayout,
    Counts,
    Decoding,
    ImageLayout,
    Manifest,
    SourceEntry,
    Split,
    canonical_sha256,
    read_manifest,
    sha256_of,
    source_fingerprint,
    source_names,
)
from vla0_data.sources import Episode, detect_format
from vla0_data.sources.model import Drops
from vla0_data.storage.rpath import one_look, sources_held
from vla0_data.storage.uri import display, is_uri, under


@dataclass(frozen=True)
class ConvertResult:
    out_dir: Path | str  # a str for a URI
    manifest: Manifest
    resumed_parts: int
    up_to_date: bool
    remade_parts: int = 0  # parts a previous run had written that were damaged, so written again


def _resolve_format(spec: PipelineSpec, sources: Sequence[str]) -> list[str]:
    fmts = [detect_format(s) if spec.format == "auto" else spec.format for s in sources]
    return fmts


@dataclass(frozen=True)
class _Plan:
    """Everything a conversion run needs besides the data: resolved once, passed as one."""

    sources: tuple[str, ...]
    names: tuple[str, ...]  # what the shards' source column holds (see source_names)
    formats: tuple[str, ...]
    fingerprints: tuple[str, ...]
    fingerprint: str
    spec: PipelineSpec
    out: str  # a folder, or a URI prefix
    workers: int
    engine: Engine
    stats: ActionStats | None
    curation: Curation
    allow_empty_task: bool

    @property
    def work(self) -> str:
        return under(self.out, WORK)

    @property
    def locations(self) -> tuple[str, ...]:
        """The sources as the tasks open them: on Ray, where any node can."""
        return tuple(location(s, self.engine) for s in self.sources)


def convert(
    sources: Sequence[str | os.PathLike[str]],
    spec: PipelineSpec,
    out_dir: str | os.PathLike[str],
    workers: int | None = 1,
    engine: Engine = "local",
    stats: ActionStats | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
    ray_address: str | None = None,
    allow_empty_task: bool = False,
) -> ConvertResult:
    """Convert ``sources`` into shards and a manifest in ``out_dir``, which this run locks.

    ``workers=None`` uses every CPU this process may use (the command line's default); the
    shards are byte-identical whatever the count and engine. With engine "ray", ``ray_address``
    (or ``RAY_ADDRESS``) names a running cluster to join (see :func:`ray_engine`); its workers
    open the sources and write the parts and shards themselves, so both must lie where every
    node can reach them (a shared folder, or object storage: ``out_dir`` may be a URI). An
    episode without an instruction is refused unless ``allow_empty_task`` (the command line's
    ``--task ""``)."""
    if not sources:
        raise Vla0Error("no sources given")
    workers = resolve_workers(workers)
    check_run(spec, workers, engine)
    if not spec.cameras:
        raise Vla0Error(
            f"{sources[0]}{' ...' if len(sources) > 1 else ''}: no camera selected; VLA-0 rows need an "
            "image (the system prompt says 'Analyze the input image'): name one with --camera or "
            "[[cameras]] in the pipeline spec (vla0-data inspect lists the streams)"
        )
    srcs = tuple(str(s) for s in sources)
    out = location(out_dir, engine)
    check_output_folder(srcs, out)
    with sources_held(srcs):  # in storage: each source's objects looked up once, for every phase
        return _checked(
            srcs, out, spec, workers, engine, stats, overwrite, progress, ray_address, allow_empty_task
        )


def _checked(
    srcs: tuple[str, ...],
    out: str,
    spec: PipelineSpec,
    workers: int,
    engine: Engine,
    stats: ActionStats | None,
    overwrite: bool,
    progress: Progress | None,
    ray_address: str | None,
    allow_empty_task: bool,
) -> ConvertResult:
    """:func:`convert` of sources and an output that passed its checks."""
    with one_look():
        check_sources_exist(srcs)
        fmts = tuple(_resolve_format(spec, srcs))
        # new workers start while the sources are fingerprinted; for a URI, once the prefix is ours
        pool = None if is_uri(out) else make_pool(engine, workers)
        names, fingerprints, fingerprint = fingerprints_of(srcs, spec, stats)
    curation = Curation.of(spec.filter, spec.task_map, names, srcs)
    plan = _Plan(
        srcs,
        names,
        fmts,
        fingerprints,
        fingerprint,
        spec,
        out,
        workers,
        engine,
        stats,
        curation,
        allow_empty_task,
    )
    if is_uri(out):
        return _convert_to_store(plan, progress, overwrite, ray_address)
    existed = Path(out).exists()
    try:
        with ray_engine(engine, workers, ray_address), FolderLock(Path(out)):
            resumed = _prepare_dir(Path(out), fingerprint, overwrite)
            if resumed is None:
                return ConvertResult(Path(out), read_manifest(out), 0, True)
            try:
                return _convert(plan, progress, pool)
            except Vla0Error as e:
                # refused input (or refused before a part was written): nothing of this run is kept
                if (isinstance(e, CurationError) and not resumed) or nothing_done(Path(plan.work)):
                    shutil.rmtree(plan.work, ignore_errors=True)
                raise
    except Vla0Error as e:
        if not existed and (isinstance(e, CurationError) or not (Path(out) / WORK).exists()):
            shutil.rmtree(out, ignore_errors=True)
        raise


def _convert_to_store(
    plan: _Plan, progress: Progress | None, overwrite: bool, ray_address: str | None
) -> ConvertResult:
    """``convert`` into a URI prefix: locked by a lease object, ``PREFIX/.work`` as the work
    folder, the manifest PUT last (see :mod:`vla0_data.convert.remote`). A prefix that is
    refused (another run's, another conversion's) is refused before any worker starts."""
    from vla0_data.convert import remote

    with ray_engine(plan.engine, plan.workers, ray_address), remote.locked(plan.out) as lock:
        resumed = remote.prepare(plan.out, plan.fingerprint, overwrite)
        if resumed is None:
            return ConvertResult(plan.out, read_manifest(plan.out), 0, True)
        try:
            return _convert(plan, progress, make_pool(plan.engine, plan.workers), lock)
        except CurationError:
            if not resumed:  # refused input: the prefix is left as it was
                remote.discard_work(plan.out)
            raise


def fingerprints_of(
    srcs: Sequence[str], spec: PipelineSpec, stats: ActionStats | None
) -> tuple[tuple[str, ...], tuple[str, ...], str]:
    """(source names, source fingerprints, the conversion's fingerprint): what makes two runs the
    same conversion. Neither where the sources lie nor where the output goes enters it."""
    names = tuple(source_names(srcs))
    fingerprints = tuple(source_fingerprint(s) for s in srcs)
    doc: dict[str, Any] = {
        "config": spec.to_dict(),
        "sources": list(zip(names, fingerprints, strict=True)),
        "stats": stats.to_dict() if stats else None,
        "tool": __version__,
    }
    if spec.task_map is not None:  # what the map says, not only where it lies
        doc["task_map"] = [list(e) for e in TaskMap.load(spec.task_map).entries]
    return names, fingerprints, canonical_sha256(doc)


def write_card(path: Path, text: str) -> None:
    with written(path) as tmp:
        tmp.write_text(text)


def _convert(plan: _Plan, progress: Progress | None, pool: Any, lock: Any = None) -> ConvertResult:
    """Scan and write parts (steps 1 and 2), stats, assemble (3), manifest (4). ``lock``: the
    prefix's :class:`~vla0_data.storage.lock.PrefixLock`, for an output URI."""
    from vla0_data.storage import written

    with written.session():  # what this process PUTs is read back from memory, for this run only
        return _convert_in_session(plan, progress, pool, lock)


def _convert_in_session(plan: _Plan, progress: Progress | None, pool: Any, lock: Any) -> ConvertResult:
    from vla0_data.storage.commit import puts_behind

    found = _found_parts(plan, pool) if is_uri(plan.out) else None
    with puts_behind():  # this process's PUTs of parts (an output URI); all made at its end
        scan = _scan_and_write(plan, progress, pool, found)
    spec = plan.spec
    train, val = split_episodes(len(scan.infos), spec.output.val_fraction, spec.output.split_seed)
    if spec.output.val_fraction > 0 and not val:
        warnings.warn(
            f"val_fraction {spec.output.val_fraction:g} asks for a validation split, but "
            f"{len(scan.infos)} episode(s) give none (a split takes whole episodes, and train keeps "
            "one at least): every episode is in train",
            Vla0Warning,
            stacklevel=2,
        )
    ids = {"train": train, "val": val}
    stats, stats_source = _stats(plan, scan.infos, train)
    parts = _Parts.read(plan, scan)
    decoding = _decoding(spec, stats, scan.infos[0])
    with puts_behind():
        splits = _assemble(plan, parts, decoding, ids, progress, pool)
    manifest = _manifest(plan, scan, parts, _Outcome(decoding, stats, stats_source, ids, splits))
    if lock is not None:
        from vla0_data.convert.remote import commit

        commit(plan.out, manifest, lock)
        return ConvertResult(plan.out, manifest, scan.resumed, False, scan.remade)
    out = Path(plan.out)
    remove_temps(out / "data")
    write_card(out / CARD, shards_card(manifest))  # before the manifest, the commit point
    manifest.write(out / MANIFEST)
    shutil.rmtree(plan.work, ignore_errors=True)
    return ConvertResult(out, manifest, scan.resumed, False, scan.remade)


@dataclass(frozen=True)
class _Scan:
    """Steps 1 and 2: every episode found, in source order, its parts written."""

    episodes: list[tuple[int, int, EpisodeInfo, Episode]]  # (source, episode in source, info, episode)
    resumed: int  # parts a previous run had written
    remade: int  # parts a previous run had written that failed their checksum, written again

    @property
    def infos(self) -> list[EpisodeInfo]:
        return [info for _, _, info, _ in self.episodes]


def _scan_and_write(
    plan: _Plan, progress: Progress | None, pool: Any, found: dict[str, str] | None = None
) -> _Scan:
    """Scan each source; write its episodes' parts as soon as it is scanned. ``found``: the
    state of every part a previous run left in the store (see :func:`_found_parts`); without
    it, each part's state is looked up here."""
    spec, work, srcs = plan.spec, plan.work, plan.sources
    count = ChainProgress(progress, len(srcs), "write")
    remade = 0

    def parts_of(k: int, scanned: list[tuple[EpisodeInfo, Episode]]) -> list[WriteTask]:
        tasks = [
            WriteTask(ep, spec.output, _part_path(work, k, i, r), plan.names[k], a, b)
            for i, (_, ep) in enumerate(scanned)
            for r, (a, b) in enumerate(ep.frame_ranges(FRAMES_PER_PART))
        ]
        nonlocal remade
        done = [  # a resumed run keeps its sound parts
            _part_state(t.part_path) if found is None else found.get(t.part_path, "missing") for t in tasks
        ]
        todo = [t for t, d in zip(tasks, done, strict=True) if d != "sound"]
        remade += done.count("damaged")
        count.plan(len(tasks), resumed=len(tasks) - len(todo))
        return todo

    # A long recording is scanned in log-time windows by several workers, and planned here once
    # its windows are in; any other source by one worker.
    windows = [
        1 if plan.curation.active else windows_for(s, f, plan.workers)
        for s, f in zip(plan.locations, plan.formats, strict=True)
    ]
    units = [(k, w, n) for k, n in enumerate(windows) for w in range(n)]
    per_source: list[list[tuple[EpisodeInfo, Episode]]] = [[] for _ in srcs]
    read: dict[int, dict[int, Window | None]] = defaultdict(dict)

    def scanned(i: int, result: Any) -> list[WriteTask]:
        k, w, n = units[i]
        if n > 1:
            read[k][w] = result
            if len(read[k]) < n:
                return []
            got = read.pop(k)
            result = scan_windows(plan.locations[k], spec, [got[j] for j in range(n)])
            if result is None:  # a window that could not be read alone: the whole, here, says why
                result = scan_source(plan.locations[k], spec)
        per_source[k] = result
        count.scanned_one(k)
        return parts_of(k, result)

    run_chained(
        scan_task,
        [
            WindowTask(plan.locations[k], spec, plan.formats[k], w, n)
            if n > 1
            else (plan.locations[k], spec, False, plan.curation, k)
            if plan.curation.active
            else (plan.locations[k], spec)
            for k, w, n in units
        ],
        scanned,
        write_episode,
        plan.engine,
        plan.workers,
        on_then=count.did_one,
        pool=pool,
        meanwhile=_import_assembly if len(units) == len(srcs) else _import_assembly_and_planning,
        first_here=units[0][2] == 1,
    )
    episodes = [(k, i, info, ep) for k, per in enumerate(per_source) for i, (info, ep) in enumerate(per)]
    if not episodes:
        raise Vla0Error(f"no episodes in {', '.join(srcs)}")
    scan = _Scan(episodes, count.resumed, remade)
    _check_consistent(scan.infos)
    if not plan.allow_empty_task:
        check_instructions(scan.infos)
    return scan


def _found_parts(plan: _Plan, pool: Any) -> dict[str, str]:
    """Part location -> ``sound`` or ``damaged``, for every part whose metadata a previous run
    left in the store: checked by the workers, each hashing its part as it reads it from the
    store, so no part's bytes come to this process."""
    from vla0_data.storage.commit import remote_files

    metas = sorted(r for r in remote_files(plan.work) if r.startswith("ep-") and r.endswith(".json"))
    parts = [under(plan.work, f"{r.removesuffix('.json')}.parquet") for r in metas]
    return dict(zip(parts, run_tasks(_part_state, parts, plan.engine, plan.workers, pool=pool), strict=True))


def _import_assembly() -> None:
    """What step 3 imports (pyarrow with it), while the workers write."""
    import vla0_data.convert.assemble  # noqa: F401


def _import_assembly_and_planning() -> None:
    """Step 3's imports and the planning of a recording from its windows, while workers scan."""
    _import_assembly()
    import vla0_data.sources.messages.planning  # noqa: F401


def _stats(plan: _Plan, infos: list[EpisodeInfo], train: list[int]) -> tuple[ActionStats, str]:
    """The given stats (checked against the actions), or those merged over the training episodes."""
    if plan.stats is None:
        parts = [ActionStats.from_dict(infos[i].stats) for i in train if infos[i].stats]
        if not parts:
            raise Vla0Error("the training episodes hold no actions to compute stats from")
        return ActionStats.merge_all(parts), "computed"
    names = infos[0].action_names
    if plan.stats.dims != len(names):
        raise Vla0Error(
            f"the given stats have {plan.stats.dims} dimensions, "
            f"the actions {len(names)} ({', '.join(names)})"
        )
    return plan.stats, "given"


@dataclass(frozen=True)
class _Parts:
    """What the written parts hold, per episode (by global id, in scan order)."""

    paths: list[list[str]]
    docs: list[list[dict[str, Any]]]  # each part's metadata: rows, drops
    sizes: list[list[int]]  # each part's bytes

    @classmethod
    def read(cls, plan: _Plan, scan: _Scan) -> _Parts:
        paths = [
            [_part_path(plan.work, k, i, r) for r in range(len(ep.frame_ranges(FRAMES_PER_PART)))]
            for k, i, _, ep in scan.episodes
        ]
        flat = [p for ps in paths for p in ps]
        if is_uri(plan.out):  # small GETs, many at once; the sizes from one listing
            from concurrent.futures import ThreadPoolExecutor

            from vla0_data.storage import written
            from vla0_data.storage.commit import remote_files

            with ThreadPoolExecutor(16) as threads:
                metas = iter(list(threads.map(lambda p: read_json(part_meta_path(p)), flat)))
            kept = [written.written(p) for p in flat]  # parts this process PUT: their sizes known
            if any(k is None for k in kept):
                listed = remote_files(plan.work)
                sizes = iter([listed[p.split("?", 1)[0].rsplit("/", 1)[-1]].size for p in flat])
            else:
                sizes = iter([len(k) for k in kept if k is not None])
        else:
            metas = (read_json(part_meta_path(p)) for p in flat)
            sizes = (os.path.getsize(p) for p in flat)
        docs = [[next(metas) for _ in ps] for ps in paths]
        parts = cls(paths, docs, [[next(sizes) for _ in ps] for ps in paths])
        if not any(d["rows"] for ds in docs for d in ds):
            why = parts.drops().summary() or "none counted"
            raise Vla0Error(
                f"{', '.join(plan.sources)}: no frame could be written; every tick was dropped ({why})"
            )
        return parts

    def rows(self, gid: int) -> int:
        return sum(d["rows"] for d in self.docs[gid])

    def drops(self) -> Drops:
        return Drops.merged(d["drops"] for ds in self.docs for d in ds)


def _assemble(
    plan: _Plan,
    parts: _Parts,
    decoding: Decoding,
    ids: dict[str, list[int]],
    progress: Progress | None,
    pool: Any,
) -> dict[str, Split]:
    """Step 3: each split's parts, in episode order, into shards of even row counts."""
    # imported here, not at the top: the scan and the first writes need no pyarrow, and this
    # process imports it while the workers write (_import_assembly)
    from vla0_data.convert.assemble import plan_shards, write_shard
    from vla0_data.shards.schema import row_schema

    out = plan.spec.output
    schema = row_schema(out.horizon, decoding.action.dims)
    schema = schema.with_metadata(
        {
            **(schema.metadata or {}),
            STATS_KEY: decoding.stats_sha256.encode(),
            BINDING_KEY: decoding.binding_sha256.encode(),
        }
    )
    splits: dict[str, Split] = {}
    for name, eps in ids.items():
        if not eps:
            continue
        chosen = [
            (p, i, d["rows"], b)
            for i in eps
            for p, d, b in zip(parts.paths[i], parts.docs[i], parts.sizes[i], strict=True)
            if d["rows"] > 0
        ]
        jobs = plan_shards(
            [(p, i) for p, i, _, _ in chosen],
            plan.out,
            name,
            schema,
            out.shard_size_mb * 1e6,
            dict(decoding.stats),
            out.horizon,
            out.bins,
            sizes=[(r, b) for _, _, r, b in chosen],
        )
        shards = run_tasks(write_shard, jobs, plan.engine, plan.workers, pool=pool)
        splits[name] = Split(tuple(eps), tuple(shards))
        if progress:
            progress(f"shards:{name}", len(shards), len(shards))
    return splits


@dataclass(frozen=True)
class _Outcome:
    """What steps 1 to 3 decided, for the manifest."""

    decoding: Decoding
    stats: ActionStats
    stats_source: str
    ids: dict[str, list[int]]  # split -> global episode ids
    splits: dict[str, Split]


def _manifest(plan: _Plan, scan: _Scan, parts: _Parts, done: _Outcome) -> Manifest:
    """Step 4: the manifest, counting every split's episodes, frames, drops and clipped values."""
    clipped = [_clipped(ep.actions(), done.stats) for _, _, _, ep in scan.episodes]
    infos = scan.infos
    return Manifest(
        fingerprint=plan.fingerprint,
        config=plan.spec.to_dict(),
        decoding=done.decoding,
        counts=Counts(
            episodes={k: len(v) for k, v in done.ids.items()},
            frames={k: sum(parts.rows(i) for i in v) for k, v in done.ids.items()},
            dropped=parts.drops().to_dict(),
            clipped={
                k: np.sum([clipped[i] for i in v], axis=0).astype(int).tolist() if v else []
                for k, v in done.ids.items()
            },
            repeated=_repeated(infos),
        ),
        splits=done.splits,
        sources=tuple(
            SourceEntry(n, _where(s), f, fp, sum(1 for e in scan.episodes if e[0] == k))
            for k, (s, n, f, fp) in enumerate(
                zip(plan.sources, plan.names, plan.formats, plan.fingerprints, strict=True)
            )
        ),
        stats_source=done.stats_source,
        tool_version=__version__,
    )


def _where(source: str) -> str:
    """A source's location for the manifest: an absolute path, or a URI without its options."""
    return display(source) if is_uri(source) else os.path.abspath(source)


def _decoding(spec: PipelineSpec, stats: ActionStats, first: EpisodeInfo) -> Decoding:
    """What the shards' action text and image mean, from the spec, the stats and the episodes."""
    h, b, out = spec.output.horizon, spec.output.bins, spec.output
    cams = tuple(first.camera_names)
    return Decoding(
        ActionLayout(
            h, stats.dims, b, tuple(stats.names), system_prompt(h, stats.dims, b), tuple(first.state_names)
        ),
        ImageLayout(cams, out.image_width * len(cams), out.image_height if cams else 0, out.image_format),
        stats.to_dict(),
    )


def _repeated(infos: list[EpisodeInfo]) -> dict[str, int]:
    out: dict[str, int] = {}
    for e in infos:
        for stream, n in e.repeated.items():
            out[stream] = out.get(stream, 0) + n
    return out


def _part_path(work: str, source: int, episode: int, part: int) -> str:
    return under(work, f"ep-{source:05d}-{episode:06d}-{part:05d}.parquet")


def _part_state(part_path: str) -> str:
    """``sound``: written whole by a previous run, its checksum matching; ``missing``: not
    written; ``damaged``: written, but changed since (a flipped bit, a cut) or its metadata unreadable.
    A path or a URI (a task of :func:`_found_parts`)."""
    from vla0_data.storage.rpath import path_of

    part, meta = path_of(part_path), path_of(part_meta_path(part_path))
    if not meta.exists():
        return "missing"
    try:
        digest = read_json(part_meta_path(part_path)).get("sha256")
    except (Vla0Error, AttributeError):
        return "damaged"
    return "sound" if part.is_file() and digest == sha256_of(part_path) else "damaged"


def _clipped(actions: np.ndarray, stats: ActionStats) -> np.ndarray:
    """Values per dimension outside the stats: what the codec clips when it writes them."""
    return ((actions < stats.min) | (actions > stats.max)).sum(axis=0)


def _check_consistent(infos: list[EpisodeInfo]) -> None:
    first = infos[0]
    for e in infos[1:]:
        if len(e.action_names) != len(first.action_names):
            raise Vla0Error(
                f"{e.source}: episode {e.local_index} has {len(e.action_names)} action dimensions, "
                f"{first.source} has {len(first.action_names)}"
            )
        if e.camera_names != first.camera_names:
            raise Vla0Error(
                f"{e.source}: cameras {list(e.camera_names)} differ from {list(first.camera_names)}"
            )


def _prepare_dir(out: Path, fingerprint: str, overwrite: bool) -> bool | None:
    """None: the folder already holds this exact conversion. Otherwise True when resuming.

    Everything is decided before anything is deleted: ``overwrite`` discards only a folder that
    holds nothing but a conversion's files, and only once this run is sure to go ahead."""
    work = out / WORK
    marker = work / "fingerprint"
    if (out / MANIFEST).exists() and not overwrite:
        existing = read_json(out / MANIFEST).get("fingerprint")  # checked in full when returned
        if existing == fingerprint:
            shutil.rmtree(work, ignore_errors=True)  # a run killed after its manifest, while it cleaned up
            return None
        raise Vla0Error(
            f"{out} already holds a conversion with a different config or different sources; "
            "choose another --out or pass --overwrite"
        )
    if not overwrite and marker.exists() and marker.read_text().strip() != fingerprint:
        if not nothing_done(work):
            raise Vla0Error(
                f"{out} holds an unfinished conversion with a different config; "
                "pass --overwrite to discard it"
            )
        shutil.rmtree(work)  # a run refused before it wrote a part: there is nothing to keep
    card = (CARD,) if work.is_dir() or (out / MANIFEST).exists() else ()  # a card only beside them
    ours = (WORK, "data", LOCK, MANIFEST, *card)
    foreign = sorted(p.name for p in out.iterdir() if p.name not in ours and not is_temp_name(p.name))
    if foreign:
        raise Vla0Error(
            f"{out} is not empty and holds no vla0-data conversion ({foreign[0]} is not one of its "
            "files); choose an empty or new folder"
        )
    if overwrite:
        for p in (out / MANIFEST, out / CARD, out / "data", work):
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    remove_temps(out)  # what a killed run was writing (the manifest's, a part's, a shard's)
    resuming = marker.exists()
    work.mkdir(parents=True, exist_ok=True)
    if not resuming:
        tmp = temp_path(marker)
        tmp.write_text(fingerprint)
        replace_durably(tmp, marker)
    if (out / "data").exists():  # shards of an interrupted assembly: rebuilt from the parts
        shutil.rmtree(out / "data")
    return resuming
