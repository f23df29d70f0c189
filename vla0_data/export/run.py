"""``vla0-data export``: recordings to a dataset of an export target (LeRobot v3.0 by default).

The same reading as ``convert`` (pipeline spec, alignment, episode splitting, drops), then,
per episode and in parallel, its vectors to a part file and each camera to its own mp4; then,
in episode order, every episode handed to the target's writer (for LeRobot: every part into the
dataset's data files and every mp4 appended to its camera's video file; see
:mod:`vla0_data.export.target`). The dataset depends only on the inputs and the options, never
on the worker count or engine.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data._version import __version__
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.curate.apply import Curation, check_instructions
from vla0_data.errors import CurationError, Vla0Error
from vla0_data.export.episode import EpisodeTask, export_episode, png, trim_heap
from vla0_data.export.lerobot_v3 import LEROBOT_V3
from vla0_data.export.target import DatasetShape, ExportedEpisode, ExportTarget, TargetWriter
from vla0_data.export.video import VideoSettings, check_crf, check_video_size, transcode
from vla0_data.io.durable import is_temp_name, remove_temps, written
from vla0_data.io.folders import nothing_done
from vla0_data.io.jsonfile import read_json, write_json_atomic
from vla0_data.io.lock import LOCK, FolderLock
from vla0_data.io.schemas import validate
from vla0_data.runner.checks import check_output_folder, check_run, check_sources_exist
from vla0_data.runner.engine import (
    Engine,
    location,
    make_pool,
    ray_engine,
    resolve_workers,
    run_chained,
    usable_cpus,
)
from vla0_data.runner.progress import ChainProgress, Progress
from vla0_data.runner.scan import EpisodeInfo, scan_task
from vla0_data.shards.card import CARD
from vla0_data.shards.manifest import canonical_sha256, sha256_of, source_fingerprint, source_names
from vla0_data.sources import Episode
from vla0_data.sources.lerobot.layout import INFO
from vla0_data.sources.model import Drops
from vla0_data.storage.rpath import sources_held
from vla0_data.storage.uri import is_uri

WORK = ".work"
# The targets export writes, by name: a new one is a module implementing export.target's Protocol.
TARGETS: dict[str, ExportTarget] = {t.name: t for t in (LEROBOT_V3,)}


@dataclass(frozen=True)
class ExportOptions:
    """How the dataset is written, beside the pipeline spec that says how it is read."""

    video: str = "auto"  # auto (AV1 where PyAV has it, else H.264), libsvtav1, libx264, or image (PNG)
    crf: int = 30
    image_size: tuple[int, int] | None = None  # per camera (w, h); None: as recorded
    robot_type: str = "unknown"  # unknown: a LeRobot source's own, when every source agrees
    data_files_size_in_mb: float = 100  # roll over to a new file past this (LeRobot's defaults)
    video_files_size_in_mb: float = 200


@dataclass(frozen=True)
class ExportResult:
    out_dir: Path
    episodes: int
    frames: int
    dropped: dict[str, dict[str, int]]
    resized: dict[str, int]  # camera -> episodes recorded at another size, resized to the first's
    codec: str | None  # None: images as PNG
    workers: int
    resumed: int = 0  # episodes an interrupted run had encoded, kept


def export(
    sources: Sequence[str | os.PathLike[str]],
    spec: PipelineSpec,
    out_dir: str | os.PathLike[str],
    options: ExportOptions = ExportOptions(),
    workers: int | None = None,
    engine: Engine = "local",
    overwrite: bool = False,
    progress: Progress | None = None,
    target: str | ExportTarget = LEROBOT_V3.name,
    ray_address: str | None = None,
    allow_empty_task: bool = False,
) -> ExportResult:
    """Export ``sources`` as one dataset of ``target`` (a name in ``TARGETS``, or a target) in
    ``out_dir`` (a new or empty folder, or with ``overwrite`` one this command wrote). With
    engine "ray", ``ray_address`` (or ``RAY_ADDRESS``) names a running cluster to join, as for
    ``convert``. The spec's ``[filter]`` and task map apply as in ``convert``; an episode without
    an instruction is refused unless ``allow_empty_task``."""
    if not sources:
        raise Vla0Error("no sources given")
    into = _target(target)
    workers = resolve_workers(workers)
    check_run(spec, workers, engine)
    into.check(spec, options)
    if options.image_size is not None:
        w, h = options.image_size
        spec = spec.with_overrides(image_width=w, image_height=h)
    srcs = tuple(str(s) for s in sources)
    check_output_folder(srcs, out_dir)
    with sources_held(srcs):  # in storage: each source's objects looked up once, for every phase
        check_sources_exist(srcs)
        if is_uri(str(out_dir)):
            return _export_to_store(
                srcs,
                spec,
                str(out_dir),
                options,
                workers,
                engine,
                overwrite,
                progress,
                target,
                ray_address,
                allow_empty_task,
            )
        out = Path(location(out_dir, engine))
        curation = Curation.of(spec.filter, spec.task_map, tuple(source_names(srcs)), srcs)
        pool = make_pool(engine, workers)
        existed = out.exists()
        try:
            with ray_engine(engine, workers, ray_address), contextlib.ExitStack() as held:

                def prepare() -> VideoSettings | None:
                    """The encoder, the folder locked and made ready (or resumed): run_chained's
                    meanwhile, done while the workers start or scan, since it imports PyAV to find
                    the encoder."""
                    video = _video(into, options, workers)
                    held.enter_context(FolderLock(out, "export"))
                    _prepare(out, overwrite, into, _fingerprint(srcs, spec, options, video))
                    return video

                work = out / WORK
                try:
                    scanned = _scan_and_encode(
                        srcs, spec, options, prepare, work, engine, workers, pool, progress, curation
                    )
                    if not allow_empty_task:
                        check_instructions([info for info, _ in scanned.episodes])
                except Vla0Error as e:
                    if isinstance(e, CurationError) or nothing_done(work):  # refused: nothing of it is kept
                        shutil.rmtree(work, ignore_errors=True)
                    raise
                trim_heap()
                result = _assemble(out, srcs, spec, options, scanned, workers, progress, into)
                shutil.rmtree(work, ignore_errors=True)
        except Vla0Error as e:
            if not existed and (isinstance(e, CurationError) or not (out / WORK).exists()):
                shutil.rmtree(out, ignore_errors=True)
            raise
        return replace(result, resumed=scanned.resumed)


def _video(into: ExportTarget, options: ExportOptions, workers: int) -> VideoSettings | None:
    """The target's encoder settings, each worker's SVT-AV1 with :func:`encoder_threads` (its
    bitstream is the same for any count: tested); None for images."""
    video = into.video(options)
    if video is not None:
        check_crf(video.crf, video.encoder)
    if video is not None and video.encoder == "libsvtav1":
        video = replace(video, threads=encoder_threads(usable_cpus(), workers))
    if options.image_size is not None and video is not None:
        check_video_size(options.image_size, video.encoder, "--image-size")
    return video


def encoder_threads(cpus: int, workers: int) -> int:
    """SVT-AV1 threads for each worker's encoder: twice its share of the CPUs, at most all of them.

    While every worker encodes, their threads share the cores. At the end of an export fewer
    episodes are left than workers, and an encoder given only its share would leave the finished
    workers' cores idle (`make bench` times both). Twice, not every CPU: the encoder's memory
    grows with its threads (docs/export.md), and 32 workers must not start 32 threads each."""
    return min(cpus, 2 * max(1, cpus // workers))


def _export_to_store(
    srcs: tuple[str, ...],
    spec: PipelineSpec,
    location: str,
    options: ExportOptions,
    workers: int,
    engine: Engine,
    overwrite: bool,
    progress: Progress | None,
    target: str | ExportTarget,
    ray_address: str | None = None,
    allow_empty_task: bool = False,
) -> ExportResult:
    """``--out s3://...``: the prefix locked, the dataset built in a staging folder by the local
    export, then published with its report (``meta/vla0_export.json``) last: a prefix holding the
    report holds a whole dataset (see :mod:`vla0_data.storage.commit`). ``PREFIX/.work/export``
    marks an unfinished export: its rerun keeps the objects it had published."""
    from vla0_data.export.lerobot_v3 import REPORT
    from vla0_data.storage import commit
    from vla0_data.storage.lock import LOCK as PREFIX_LOCK
    from vla0_data.storage.uri import child, display

    marker = f"{WORK}/export"
    with commit.staged(location, "export") as (folder, lock):
        there = {k: v for k, v in commit.remote_files(location).items() if k != PREFIX_LOCK}
        if REPORT in there:
            if not overwrite:
                raise Vla0Error(
                    f"{display(location)} already holds a dataset; choose another --out or pass --overwrite"
                )
            commit.delete_object(child(location, REPORT))  # uncommitted first
        elif there and marker not in there and not overwrite:
            raise Vla0Error(f"{display(location)} is not empty; choose an empty or new prefix")
        commit.put_bytes(b"", child(location, marker))
        result = export(
            srcs,
            spec,
            folder,
            options,
            workers,
            engine,
            True,
            progress,
            target=target,
            ray_address=ray_address,
            allow_empty_task=allow_empty_task,
        )
        commit.publish(folder, location, REPORT, lock, keep=lambda rel: rel == marker)
        commit.delete_object(child(location, marker))
    return result


def _target(target: str | ExportTarget) -> ExportTarget:
    if not isinstance(target, str):
        return target
    if target not in TARGETS:
        raise Vla0Error(f"unknown export target {target!r}; use {', '.join(TARGETS)}")
    return TARGETS[target]


def _fingerprint(
    srcs: tuple[str, ...], spec: PipelineSpec, options: ExportOptions, video: VideoSettings | None
) -> str:
    """What an unfinished export must match to be resumed: config, options, encoder, sources."""
    return canonical_sha256(
        {
            "config": spec.to_dict(),
            "options": _options_doc(options),
            "encoder": video.encoder if video else "image",
            "sources": [[n, source_fingerprint(s)] for n, s in zip(source_names(srcs), srcs, strict=True)],
            "tool": __version__,
        }
    )


def _prepare(out: Path, overwrite: bool, into: ExportTarget, fingerprint: str) -> None:
    """Make ``out`` ready: new, resumed (an unfinished export of the same inputs, options and
    target: its encoded episodes are kept, what the assembly had written is made again), or
    with ``overwrite`` emptied of a dataset this command wrote. Nothing is deleted before the
    run knows it goes ahead."""
    work, marker = out / WORK, out / WORK / "fingerprint"
    entries = [p for p in out.iterdir() if p.name != LOCK]
    foreign = sorted(
        p.name for p in entries if not (into.owns(p.name) or p.name == WORK or is_temp_name(p.name))
    )
    if foreign:  # never discarded, not even with --overwrite
        raise Vla0Error(
            f"{out} is not empty and holds no export ({foreign[0]} is not one of its files); "
            "choose an empty or new folder"
        )
    done, unfinished = (out / into.report_path).exists(), work.is_dir()
    same = not done and marker.is_file() and marker.read_text().strip() == fingerprint
    if unfinished and not done and not same and nothing_done(work):
        unfinished = False  # a run refused before it encoded anything: there is nothing to keep
        shutil.rmtree(work)
        entries = [p for p in entries if p.name != WORK]
    if entries and not same and not (overwrite and (done or unfinished)):
        raise Vla0Error(_refusal(out, into, done, unfinished))
    for p in entries:  # resuming: what the assembly had written, made again from the episodes
        if not (same and p.name == WORK):
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    if same:
        remove_temps(out)
        return
    work.mkdir(parents=True)
    with written(marker) as tmp:
        tmp.write_text(fingerprint)


def _refusal(out: Path, into: ExportTarget, done: bool, unfinished: bool) -> str:
    if unfinished and not done:
        return (
            f"{out} holds an unfinished export of other sources or options (or of another "
            "version); pass --overwrite to discard it"
        )
    if done or into.holds_dataset(out):
        return f"{out} already holds a dataset; choose another --out or pass --overwrite"
    return f"{out} is not empty; choose an empty or new folder"


@dataclass(frozen=True)
class _Scanned:
    episodes: list[tuple[EpisodeInfo, EpisodeTask]]  # in source order
    resumed: int  # episodes a previous run had encoded, their files checked
    video: VideoSettings | None  # as prepared; None: images as PNG


def _scan_and_encode(
    srcs: tuple[str, ...],
    spec: PipelineSpec,
    options: ExportOptions,
    prepare: Callable[[], VideoSettings | None],
    work: Path,
    engine: Engine,
    workers: int,
    pool: Any,
    progress: Progress | None,
    curation: Curation,
) -> _Scanned:
    """Every source scanned, and each of its episodes encoded as soon as its scan is in.
    ``prepare`` runs while the workers start or scan, before the first episode is handed out."""
    native = options.image_size is None
    count = ChainProgress(progress, len(srcs), "encode")
    tasks: dict[int, list[EpisodeTask]] = {}
    video: VideoSettings | None = None

    def ready() -> None:
        nonlocal video
        video = prepare()

    def tasks_of(k: int, scanned: list[tuple[EpisodeInfo, Episode]]) -> list[EpisodeTask]:
        tasks[k] = [
            EpisodeTask(ep, str(work), f"ep-{k:05d}-{i:06d}", options.image_size, video)
            for i, (_, ep) in enumerate(scanned)
        ]
        todo = [t for t in tasks[k] if not _encoded(t)]  # a resumed run keeps what is whole
        count.plan(len(tasks[k]), resumed=len(tasks[k]) - len(todo))
        return todo

    per_source = run_chained(
        scan_task,
        [
            (location(s, engine), spec, native, curation, k)
            if curation.active
            else (location(s, engine), spec, native)
            for k, s in enumerate(srcs)
        ],
        tasks_of,
        export_episode,
        engine,
        workers,
        on_first=count.scanned_one,
        on_then=count.did_one,
        pool=pool,
        meanwhile=ready,
        idle=_import_assembly,
    )
    episodes = [(info, tasks[k][i]) for k, per in enumerate(per_source) for i, (info, _) in enumerate(per)]
    if not episodes:
        raise Vla0Error(f"no episodes in {', '.join(srcs)}")
    return _Scanned(episodes, count.resumed, video)


def _import_assembly() -> None:
    """The assembly's pyarrow and numpy.ma (the stats' ``np.unique`` imports it on first use),
    70 ms, imported once every episode is handed out, while the workers encode: this process has
    nothing else to do then, and the assembly runs alone after them."""
    import numpy.ma  # noqa: F401
    import pyarrow.parquet  # noqa: F401

    import vla0_data.io.arrow  # noqa: F401


def _encoded(task: EpisodeTask) -> bool:
    """Whether a previous run wrote this episode's files whole: its meta, and every file the
    meta lists with the sha256 it lists."""
    try:
        digests = read_json(task.meta).get("sha256") if task.meta.is_file() else None
    except (Vla0Error, AttributeError):
        return False
    if not isinstance(digests, dict) or task.part.name not in digests:
        return False
    folder = Path(task.work)
    return all((folder / n).is_file() and sha256_of(folder / n) == d for n, d in digests.items())


def _assemble(
    out: Path,
    srcs: tuple[str, ...],
    spec: PipelineSpec,
    options: ExportOptions,
    scanned: _Scanned,
    workers: int,
    progress: Progress | None,
    into: ExportTarget,
) -> ExportResult:
    """Every episode's part and videos into the target's writer, in order, then the report."""
    video = scanned.video
    docs = [read_json(task.meta) for _, task in scanned.episodes]
    drops = Drops.merged([info.drops for info, _ in scanned.episodes] + [d["read_drops"] for d in docs])
    kept = [
        (info, task, doc) for (info, task), doc in zip(scanned.episodes, docs, strict=True) if doc["rows"]
    ]
    if not kept:
        why = drops.summary() or "none counted"
        raise Vla0Error(f"{', '.join(srcs)}: no frame could be written; every tick was dropped ({why})")
    first_info, _, first_doc = kept[0]
    for info, _, _ in kept[1:]:
        _check_same(first_info, info)
    cams = tuple(into.camera_key(c) for c in first_info.camera_names)
    sizes = [tuple(s) for s in first_doc["sizes"]]
    states = first_info.state_names if _has_state(kept[0][1]) else None
    shape = DatasetShape(
        fps=spec.fps,
        robot_type=_robot_type(srcs, options.robot_type),
        action_names=first_info.action_names,
        state_names=tuple(states) if states is not None else None,
        cameras=tuple((key, w, h) for key, (w, h) in zip(cams, sizes, strict=True)),
        video=video,
    )
    writer = into.begin(out, shape, options)
    try:
        resized = _add_episodes(writer, kept, cams, sizes, spec, shape, progress)
        wrote = writer.finish()
    except BaseException:
        writer.abort()
        raise
    report = {
        "tool": f"vla0-data {__version__}",
        "config": spec.to_dict(),
        "options": _options_doc(options),
        "sources": [
            {"name": n, "fingerprint": source_fingerprint(s)}
            for n, s in zip(source_names(srcs), srcs, strict=True)
        ],
        "episodes": wrote.episodes,
        "frames": wrote.frames,
        "dropped": drops.to_dict(),
        "dropped_episodes": len(scanned.episodes) - len(kept),
        "resized": resized,
    }
    validate(report, "export_report", "export report")
    with written(out / CARD) as tmp:  # before the report, the commit point
        tmp.write_text(into.card(out, report))
    write_json_atomic(out / into.report_path, report)
    return ExportResult(
        out,
        wrote.episodes,
        wrote.frames,
        drops.to_dict(),
        resized,
        video.codec if video else None,
        workers,
    )


def _add_episodes(
    writer: TargetWriter,
    kept: list[tuple[EpisodeInfo, EpisodeTask, dict[str, Any]]],
    cams: tuple[str, ...],
    sizes: list[tuple[int, ...]],
    spec: PipelineSpec,
    shape: DatasetShape,
    progress: Progress | None,
) -> dict[str, int]:
    """Every kept episode's rows and videos to ``writer``, in order; how many were resized, by camera."""
    import pyarrow.parquet as pq

    from vla0_data.io.arrow import to_numpy

    video = shape.video
    resized: dict[str, int] = {}
    for n, (info, task, doc) in enumerate(kept):
        table = pq.ParquetFile(task.part).read()  # read_table imports pyarrow.dataset: 0.5 s
        videos = []
        for c, key in enumerate(cams):
            path = task.video_path(c)
            if tuple(doc["sizes"][c]) != sizes[c]:
                resized[key] = resized.get(key, 0) + 1
                if video is not None:
                    path = transcode(path, sizes[c], spec.fps, video)
                else:  # PNG cells: resized when the part is read below
                    table = _resize_cells(table, c, sizes[c])
            videos.append(path)
        ticks = to_numpy(table.column("tick"))
        writer.add_episode(
            ExportedEpisode(
                info.task,
                ticks - ticks[0],
                to_numpy(table.column("action")),
                to_numpy(table.column("state")) if shape.state_names is not None else None,
                images=[table.column(f"image{c}").combine_chunks() for c in range(len(cams))]
                if video is None
                else (),
                videos=videos if video is not None else (),
                histograms=[np.asarray(h) for h in doc["pixel_histograms"] if h is not None],
                nbytes=task.part.stat().st_size,
            )
        )
        if progress:
            progress("assemble", n + 1, len(kept))
    return resized


def _options_doc(options: ExportOptions) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in options.__dict__.items()}


def _robot_type(srcs: tuple[str, ...], given: str) -> str:
    """``given``, or where it is ``unknown`` the robot_type every LeRobot source declares."""
    if given != "unknown":
        return given
    declared = set()
    for s in srcs:
        info = Path(s) / INFO
        if not info.is_file():
            return given
        declared.add(str(read_json(info).get("robot_type") or "unknown"))
    return declared.pop() if len(declared) == 1 else given


def _has_state(task: EpisodeTask) -> bool:
    import pyarrow.parquet as pq

    return "state" in pq.read_schema(task.part).names


def _resize_cells(table: Any, c: int, size: tuple[int, int]) -> Any:
    import io

    from PIL import Image

    from vla0_data.io.arrow import array

    cells = []
    for cell in table.column(f"image{c}").to_pylist():
        img = Image.open(io.BytesIO(cell["bytes"])).convert("RGB").resize(size, Image.BILINEAR)
        cells.append({"bytes": png(np.asarray(img)), "path": None})
    i = table.schema.get_field_index(f"image{c}")
    return table.set_column(i, table.schema.field(i), array(cells, table.schema.field(i).type))


def _check_same(first: EpisodeInfo, e: EpisodeInfo) -> None:
    if e.action_names != first.action_names:
        raise Vla0Error(
            f"{e.source}: episode {e.local_index} has actions {list(e.action_names)}, "
            f"{first.source} has {list(first.action_names)}: one dataset needs one action layout"
        )
    if e.camera_names != first.camera_names:
        raise Vla0Error(f"{e.source}: cameras {list(e.camera_names)} differ from {list(first.camera_names)}")
    if e.state_names != first.state_names:
        raise Vla0Error(
            f"{e.source}: episode {e.local_index} has state {list(e.state_names)}, "
            f"{first.source} has {list(first.state_names)}"
        )
