"""`export`: recordings to LeRobot v3.0 datasets, checked by reading the files back with pyarrow,
pandas and PyAV (what lerobot itself uses), and by converting them again."""

import io
import json
import sys
from dataclasses import replace

import av
import jsonschema
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.core.codec import ActionCodec
from vla0_data.errors import Vla0Error
from vla0_data.export import ExportOptions, export
from vla0_data.shards.load import shard_paths
from vla0_data.shards.manifest import read_manifest
from vla0_data.sources import open_recording
from vla0_data.sources.resolve import resolve_spec
from vla0_data.testing.recordings import (
    SynthConfig,
    camera_image,
    camera_index,
    write_ros1_bag,
    write_ros2_bag,
)

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)
SAMPLE = sorted(str(p) for p in (ROOT / "examples/data/sim/ros2").iterdir())


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """Multi-rate bags (200 Hz joints, 30 Hz camera, 15 Hz out) that drop ticks: a NaN state
    (found by the scan) and corrupt images (found while decoding)."""
    root = tmp_path_factory.mktemp("bags")
    cfg = SynthConfig(
        duration_s=4.0, image_size=(96, 64), seed=3, faults=("nan_joint:37", "corrupt_image:11")
    )
    return [
        str(write_ros2_bag(root / "a", cfg)),
        str(write_ros1_bag(root / "b.bag", SynthConfig(duration_s=2.0, image_size=(96, 64), seed=4))),
    ]


@pytest.fixture(scope="module")
def exported(faulty, tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "ds"
    return export(faulty, SPEC, out, ExportOptions(video="libx264", crf=18), workers=1)


def _data(root):
    files = sorted((root / "data").rglob("*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files])


def _episodes(root):
    return pa.concat_tables(
        [pq.read_table(f) for f in sorted((root / "meta/episodes").rglob("*.parquet"))]
    ).to_pylist()


def _video_frames(path):
    """(pts in seconds, RGB frame) of every frame, in presentation order."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return [(float(f.pts * s.time_base), f.to_ndarray(format="rgb24")) for f in c.decode(s)]


def test_the_files_are_the_layout_lerobot_reads(exported):
    root = exported.out_dir
    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 15
    assert info["total_episodes"] == 2 == exported.episodes
    assert info["total_frames"] == exported.frames == _data(root).num_rows
    feats = info["features"]
    assert feats["action"]["shape"] == [6] and feats["action"]["names"][0] == "shoulder_pan"
    cam = feats["observation.images.front"]
    assert cam["dtype"] == "video" and cam["shape"] == [64, 96, 3]
    assert cam["info"]["video.codec"] == "h264" and cam["info"]["video.pix_fmt"] == "yuv420p"
    # tasks.parquet as lerobot reads it: pandas, the task text as the index.
    tasks = pd.read_parquet(root / "meta/tasks.parquet")
    assert list(tasks.index) == [SPEC.task] and tasks["task_index"].tolist() == [0]
    assert "__index_level_0__" not in pq.read_schema(root / "meta/tasks.parquet").names
    eps = _episodes(root)
    assert [e["dataset_from_index"] for e in eps] == [0, eps[0]["length"]]
    assert eps[-1]["dataset_to_index"] == info["total_frames"]
    stats = json.loads((root / "meta/stats.json").read_text())
    for key in ("action", "observation.state", "observation.images.front", "timestamp", "index"):
        assert set(stats[key]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
    assert np.array(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)
    assert stats["action"]["count"] == [info["total_frames"]]


def test_rows_are_the_recording_frames_exactly_and_dropped_ticks_leave_gaps(exported, faulty):
    root = exported.out_dir
    assert exported.dropped["camera:front"]["decode_error"] > 0
    assert exported.dropped["state"]["non_finite_message"] > 0
    report = json.loads((root / "meta/vla0_export.json").read_text())
    assert report["dropped"] == exported.dropped
    jsonschema.validate(report, json.loads((ROOT / "schemas/export_report.schema.json").read_text()))
    data = _data(root).to_pydict()
    for e, (src, ep_meta) in enumerate(zip(faulty, _episodes(root), strict=True)):
        ep = open_recording(src).episodes(SPEC)[0]
        frames = list(ep.frames())  # what a reader yields: the corrupt images dropped
        rows = [i for i, k in enumerate(data["episode_index"]) if k == e]
        assert len(rows) == len(frames) == ep_meta["length"]
        action = np.array([data["action"][i] for i in rows])
        assert np.array_equal(action, np.stack([f.action for f in frames]).astype(np.float32))
        ticks = np.array([f.tick for f in frames])
        ts = np.array([data["timestamp"][i] for i in rows])
        assert np.allclose(ts, (ticks - ticks[0]) / 15, atol=1e-6)
        assert [data["frame_index"][i] for i in rows] == list(range(len(rows)))
        if e == 0:
            assert (np.diff(ticks) > 1).any()  # the drops are gaps in time, not renumbered rows
        back = open_recording(root).episodes(resolve_spec([root]))[e]
        assert np.array_equal(back.ticks(), ticks - ticks[0])  # and read back as gaps
        # Each row's frame lies in the video at from_timestamp + timestamp, as lerobot looks it up.
        key = "videos/observation.images.front"
        video = root / key / f"chunk-000/file-{ep_meta[key + '/file_index']:03d}.mp4"
        decoded = dict(_video_frames(video))
        start = ep_meta["videos/observation.images.front/from_timestamp"]
        for f, t in zip(frames, ts, strict=True):
            pts = min(decoded, key=lambda p, t=t: abs(p - (start + t)))
            assert abs(pts - (start + t)) < 1e-4
            assert camera_index(decoded[pts]) == camera_index(f.images["front"])


def test_output_is_byte_identical_whatever_the_worker_count(faulty, tmp_path):
    outs = [
        export(faulty, SPEC, tmp_path / f"w{w}", ExportOptions(video="libx264"), workers=w).out_dir
        for w in (1, 2)
    ]
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(outs[1]) for p in outs[1].rglob("*") if p.is_file())
    for f in files:
        assert (outs[0] / f).read_bytes() == (outs[1] / f).read_bytes(), f


def test_av1_is_the_same_whatever_the_encoder_threads(tmp_path):
    """Each worker's SVT-AV1 encoder gets threads by the CPU and worker counts: the bitstream
    must not depend on them."""
    from vla0_data.export.video import VideoEncoder, VideoSettings

    frames = [camera_image(i, (96, 64)) for i in range(40)]
    out = []
    for threads in (1, 2, 3):
        settings = replace(VideoSettings.lerobot("libsvtav1"), threads=threads)
        enc = VideoEncoder(tmp_path / f"t{threads}.mp4", 30.0, (96, 64), settings)
        for i, f in enumerate(frames):
            enc.add(i, f)
        enc.close()
        out.append((tmp_path / f"t{threads}.mp4").read_bytes())
    assert out[0] == out[1] == out[2]


@pytest.mark.parametrize(
    ("cpus", "workers", "threads"),
    [(2, 2, 2), (16, 16, 2), (64, 64, 2), (16, 4, 8), (16, 1, 16), (2, 1, 2), (2, 3, 2), (1, 1, 1)],
)
def test_each_encoder_gets_twice_its_share_of_the_cpus_at_most_all(cpus, workers, threads):
    """Twice its share: when fewer episodes are left than workers, the encoders still running
    take the finished workers' cores; never more threads than CPUs."""
    from vla0_data.export.run import encoder_threads

    assert encoder_threads(cpus, workers) == threads


def test_export_hands_each_encoder_the_threads_it_chose(faulty, tmp_path, monkeypatch):
    import vla0_data.export.run as export_run

    seen = []
    real = export_run.export_episode

    def spy(task):
        seen.append(task.video.threads)
        return real(task)

    monkeypatch.setattr(export_run, "usable_cpus", lambda: 8)
    monkeypatch.setattr(export_run, "encoder_threads", lambda cpus, workers: cpus + workers)
    monkeypatch.setattr(export_run, "export_episode", spy)
    export(faulty[:1], SPEC, tmp_path / "ds", ExportOptions(video="libsvtav1"), workers=1)
    assert seen == [9]


def test_files_roll_over_by_size_and_still_read_back(faulty, tmp_path):
    opts = ExportOptions(video="libx264", data_files_size_in_mb=0.001, video_files_size_in_mb=0.001)
    root = export(faulty, SPEC, tmp_path / "ds", opts, workers=1).out_dir
    assert len(list((root / "data").rglob("*.parquet"))) == 2
    assert len(list((root / "videos").rglob("*.mp4"))) == 2
    eps = _episodes(root)
    assert [e["data/file_index"] for e in eps] == [0, 1]
    assert [e["videos/observation.images.front/from_timestamp"] for e in eps] == [0.0, 0.0]
    back = open_recording(root).episodes(resolve_spec([root]))
    assert [e.n_frames for e in back] == [e["length"] for e in eps]


def test_export_then_convert_gives_the_shards_of_convert(tmp_path):
    """The round trip on multi-rate bags: the same rows, actions within the quantisation bound
    (the dataset holds float32), images within codec error. (Where a corrupt image drops a row,
    ``convert`` still uses that tick's action in its neighbours' chunks; an exported dataset has
    no such row, so the faulty fixture is not used here.)"""
    bags = [
        str(write_ros2_bag(tmp_path / "a", SynthConfig(duration_s=3.0, image_size=(96, 64), seed=5))),
        str(write_ros1_bag(tmp_path / "b.bag", SynthConfig(duration_s=2.0, image_size=(96, 64), seed=6))),
    ]
    ds = export(bags, SPEC, tmp_path / "ds", ExportOptions(video="libx264", crf=18), workers=1).out_dir
    direct = convert(bags, SPEC, tmp_path / "direct", workers=1).out_dir
    again = convert([str(ds)], resolve_spec([ds]), tmp_path / "again", workers=1).out_dir
    rows = {}
    for name, out in (("direct", direct), ("again", again)):
        m = read_manifest(out)
        tables = [pq.read_table(f) for s in m.splits for f in shard_paths(out, s)]
        rows[name] = pa.concat_tables(tables).to_pydict()
    a, b = rows["direct"], rows["again"]
    assert len(a["frame"]) > 50
    assert (a["episode"], a["frame"], a["action_pad"], a["task"]) == (
        b["episode"],
        b["frame"],
        b["action_pad"],
        b["task"],
    )
    bound = ActionCodec(read_manifest(direct).action_stats(), SPEC.output.horizon).bound
    assert (np.abs(np.array(a["actions"]) - np.array(b["actions"])) <= bound + 1e-6).all()
    index = [camera_index(np.asarray(Image.open(io.BytesIO(i[0]["bytes"])))) for i in a["images"]]
    assert index == [camera_index(np.asarray(Image.open(io.BytesIO(i[0]["bytes"])))) for i in b["images"]]


def test_the_command_exports_the_sample_and_reports_it(tmp_path):
    out = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "vla0_data",
        "export",
        *SAMPLE,
        "-p",
        str(ROOT / "pipelines/so100_ros2.toml"),
    ]
    r = procs.run([*cmd, "--out", str(out), "--video", "libx264"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "LeRobot v3.0, 3 episode(s), 585 frames, video h264" in r.stdout
    again = procs.run([*cmd, "--out", str(out)], capture_output=True, text=True)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1
    assert f"{out} already holds a dataset" in again.stderr
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"not a bag")
    r = procs.run(
        [*cmd[:4], str(bad), "--out", str(tmp_path / "x"), "--state", "/j"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and str(bad) in r.stderr


def test_refusals_name_what_is_wrong(faulty, tmp_path):
    with pytest.raises(Vla0Error, match="whole-number fps"):
        export(faulty, SPEC.with_overrides(fps=29.97), tmp_path / "a")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "notes.txt").write_text("mine")
    with pytest.raises(Vla0Error, match="not empty"):
        export(faulty, SPEC, tmp_path / "b", overwrite=True)
    assert (tmp_path / "b" / "notes.txt").read_text() == "mine"  # never deleted
    with pytest.raises(Vla0Error, match="video codec 'vp9'"):
        export(faulty, SPEC, tmp_path / "c", ExportOptions(video="vp9"))
    for video, crf, top in (("libsvtav1", 1000, 63), ("libsvtav1", -5, 63), ("libx264", 60, 51)):
        with pytest.raises(Vla0Error, match=rf"--crf {crf}: {video} takes a crf from 0 \(best\) to {top}"):
            export(faulty, SPEC, tmp_path / "d", ExportOptions(video=video, crf=crf))
        assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("video", ["libx264", "image"])
def test_an_episode_recorded_at_another_size_is_resized_and_said(tmp_path, video):
    bags = [
        str(write_ros2_bag(tmp_path / "a", SynthConfig(duration_s=1.0, image_size=(96, 64), seed=1))),
        str(write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=1.0, image_size=(128, 96), seed=2))),
    ]
    r = export(bags, SPEC, tmp_path / "ds", ExportOptions(video=video), workers=1)
    assert r.resized == {"observation.images.front": 1}
    back = open_recording(r.out_dir).episodes(resolve_spec([r.out_dir]))
    for ep, src in zip(back, bags, strict=True):
        frames, source = list(ep.frames()), list(open_recording(src).episodes(SPEC)[0].frames())
        assert {f.images["front"].shape for f in frames} == {(64, 96, 3)}
        assert [camera_index(f.images["front"]) for f in frames] == [
            camera_index(f.images["front"]) for f in source
        ]
    given = export(bags, SPEC, tmp_path / "sized", ExportOptions(video=video, image_size=(48, 32)))
    assert given.resized == {}
    info = json.loads((given.out_dir / "meta/info.json").read_text())
    assert info["features"]["observation.images.front"]["shape"] == [32, 48, 3]


def test_the_ray_engine_writes_the_same_dataset(faulty, tmp_path):
    pytest.importorskip("ray")
    opts = ExportOptions(video="libx264")
    local = export(faulty, SPEC, tmp_path / "local", opts, workers=1).out_dir
    ray = export(faulty, SPEC, tmp_path / "ray", opts, workers=2, engine="ray").out_dir
    for f in sorted(p.relative_to(local) for p in local.rglob("*") if p.is_file()):
        assert (ray / f).read_bytes() == (local / f).read_bytes(), f


def test_a_run_that_died_is_named_and_can_be_replaced(faulty, tmp_path):
    out = tmp_path / "ds"
    (out / ".work").mkdir(parents=True)
    (out / ".work" / "fingerprint").write_text("another export")
    (out / ".work" / "ep-00000-000000.json").write_text("{}")  # an episode it had encoded
    with pytest.raises(Vla0Error, match=r"unfinished export .*; pass --overwrite"):
        export(faulty, SPEC, out)
    r = export(faulty, SPEC, out, ExportOptions(video="libx264"), overwrite=True)
    assert r.frames > 0 and not (out / ".work").exists()


@pytest.mark.parametrize("command", ["convert", "export"])
def test_a_run_refused_before_it_wrote_anything_leaves_nothing_in_the_way(faulty, tmp_path, command):
    """A topic misspelt in the spec is refused once the scan reads the recording, after the
    output folder was made ready: the folder goes again, and the rerun with the spec mended
    needs no --overwrite (nor does a rerun into a folder a refused run left its fingerprint in)."""
    run = (
        (lambda spec, out: convert(faulty, spec, out, workers=1))
        if command == "convert"
        else (lambda spec, out: export(faulty, spec, out, ExportOptions(video="libx264"), workers=1))
    )
    typo = replace(SPEC, state=replace(SPEC.state, topic="/follower/joint_statez"))
    out = tmp_path / "out"
    with pytest.raises(Vla0Error, match="joint_statez"):
        run(typo, out)
    assert not out.exists()
    (out / ".work").mkdir(parents=True)
    (out / ".work" / "fingerprint").write_text("a run of another spec, refused before its first part")
    assert run(SPEC, out).out_dir == out and not (out / ".work").exists()


def test_overwrite_discards_only_a_dataset_and_never_its_own_source(faulty, tmp_path):
    ds = export(faulty, SPEC, tmp_path / "ds", ExportOptions(video="libx264"), workers=1).out_dir
    (ds / "NOTES.txt").write_text("mine")
    with pytest.raises(Vla0Error, match=r"NOTES\.txt is not one of its files"):
        export(faulty, SPEC, ds, ExportOptions(video="libx264"), overwrite=True)
    assert (ds / "NOTES.txt").read_text() == "mine" and (ds / "meta/info.json").exists()
    (ds / "NOTES.txt").unlink()
    before = sorted(p.relative_to(ds) for p in ds.rglob("*"))
    spec = resolve_spec([str(ds)])
    for out in (ds, ds.parent):  # the dataset itself, a folder holding it
        with pytest.raises(Vla0Error, match=r"the output folder is or holds the source"):
            export([str(ds)], spec, out, overwrite=True)
    with pytest.raises(Vla0Error, match=r"the output folder lies inside the source"):
        convert([str(ds)], spec, ds / "shards", workers=1)
    assert sorted(p.relative_to(ds) for p in ds.rglob("*")) == before


def test_the_embedded_sample_lerobot_copy_is_this_exporter_output(tmp_path):
    from vla0_data.testing.sim_sample import sample_spec

    assert sample_spec() == PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml")
    out = export(SAMPLE, sample_spec(), tmp_path / "ds", ExportOptions(robot_type="so100_follower")).out_dir
    committed = ROOT / "examples/data/sim/lerobot"
    for rel in (
        "data/chunk-000/file-000.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "meta/info.json",
    ):
        assert (out / rel).read_bytes() == (committed / rel).read_bytes(), rel


def test_a_lerobot_dataset_exports_again_with_its_robot_type(tmp_path):
    src = ROOT / "examples/data/sim/lerobot"
    r = export([str(src)], resolve_spec([src]), tmp_path / "again", ExportOptions(video="libx264"))
    info = json.loads((r.out_dir / "meta/info.json").read_text())
    assert info["robot_type"] == "so100_follower" and info["total_frames"] == 585
    original = pq.read_table(src / "data/chunk-000/file-000.parquet")
    again = pq.read_table(r.out_dir / "data/chunk-000/file-000.parquet")
    for col in ("action", "observation.state", "timestamp", "episode_index", "index", "task_index"):
        assert again.column(col).equals(original.column(col)), col


def test_an_export_imports_neither_pandas_nor_pyarrow_dataset(tmp_path):
    """0.4 s and 0.5 s of the command's start-up that no step needs (``pa.array`` imports
    pandas on its first call, ``pq.read_table`` pyarrow.dataset)."""
    code = (
        "from vla0_data.config.pipeline import PipelineSpec\n"
        "from vla0_data.export import export\n"
        f"spec = PipelineSpec.load({str(ROOT / 'pipelines/so100_ros2.toml')!r})\n"
        f"export([{SAMPLE[0]!r}], spec, {str(tmp_path / 'o')!r})\n"
    )
    assert procs.imported_after(code, ("pandas", "pyarrow.dataset", "datasets")) == []


@pytest.mark.parametrize("workers", [1, 2])
def test_the_scans_are_handed_out_before_pyarrow_and_pyav_are_imported(tmp_path, workers):
    """The planning process's start-up and the assembly are the command's serial parts: what
    only the encoding (PyAV) and the assembly (pyarrow) need is imported once the workers have
    the scans, and the assembly's imports are done while they encode."""
    code = (
        "import sys\n"
        "import vla0_data.export.run as run\n"
        "from vla0_data.config.pipeline import PipelineSpec\n"
        "chained, assemble, seen, missing = run.run_chained, run._assemble, [], []\n"
        "def at_scan(*args, **kwargs):\n"
        "    seen.extend(m for m in ('pyarrow', 'av') if m in sys.modules)\n"
        "    return chained(*args, **kwargs)\n"
        "def at_assembly(*args, **kwargs):\n"
        "    missing.extend(m for m in ('pyarrow.parquet', 'numpy.ma') if m not in sys.modules)\n"
        "    return assemble(*args, **kwargs)\n"
        "run.run_chained, run._assemble = at_scan, at_assembly\n"
        f"spec = PipelineSpec.load({str(ROOT / 'pipelines/so100_ros2.toml')!r})\n"
        f"run.export([{SAMPLE[0]!r}], spec, {str(tmp_path / 'o')!r}, workers={workers})\n"
        "assert seen == [] and missing == [], (seen, missing)\n"
    )
    assert procs.imported_after(code, ("pyarrow", "av"))  # the export itself did import them
