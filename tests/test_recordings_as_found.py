"""Recordings as people actually have them: LeRobot datasets from other versions and tools,
absurd settings, and conversions that would have succeeded on nothing. Each is read right or
refused in one line (exit 2) naming the file, field or value."""

from __future__ import annotations

import json
import shutil
import signal
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.jobs.stats import stats_of_recordings
from vla0_data.sources import open_recording
from vla0_data.synth.lerobot import EpisodeData, write_lerobot_v3
from vla0_data.synth.recordings import SynthConfig, camera_image, write_ros2_bag

CLI = [sys.executable, "-m", "vla0_data"]
SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)


def cli(*args) -> tuple[int, str, str]:
    r = procs.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    return r.returncode, r.stdout, r.stderr


def one_line_error(code: int, err: str, *fragments: str) -> None:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, (code, err)
    assert "internal error" not in err and "Traceback" not in err, err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A LeRobot v3.0 dataset written as LeRobot writes one (pyarrow + PyAV, h264)."""
    rng = np.random.default_rng(0)
    eps, base = [], 0
    for e, n in enumerate((20, 24)):
        imgs = {"observation.images.front": np.stack([camera_image(base + i, (64, 48)) for i in range(n)])}
        eps.append(EpisodeData(rng.normal(size=(n, 6)), rng.normal(size=(n, 6)), imgs, f"task {e}"))
        base += n
    return write_lerobot_v3(tmp_path_factory.mktemp("lr") / "ds", eps)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _edit_info(root: Path, **changes) -> None:
    info = json.loads((root / "meta/info.json").read_text())
    info.update(changes)
    (root / "meta/info.json").write_text(json.dumps(info))


def _frames(root: Path) -> list[tuple[int, int]]:
    rec = open_recording(root)
    return [(e.index, e.n_frames) for e in rec.episodes()]


# -- LeRobot path templates ----------------------------------------------------------------------


def test_every_template_field_name_a_lerobot_version_wrote_is_accepted(dataset, tmp_path):
    want = _frames(dataset)
    renamed = _copy(dataset, tmp_path / "renamed")
    _edit_info(renamed, data_path="data/chunk-{episode_chunk:03d}/file-{file_index:03d}.parquet")
    assert _frames(renamed) == want


def test_v2_1_dataset_with_chunk_index_in_its_template(shared_real, tmp_path):
    """v2.1 datasets with ``data/chunk-{chunk_index:03d}/episode_{episode_index:06d}.parquet`` exist."""
    src = shared_real / "YifanTian07__G1-policy-train"
    ds = tmp_path / "v21"
    shutil.copytree(src / "meta", ds / "meta")
    lines = (src / "meta/episodes.jsonl").read_text().splitlines()[1:3]  # episodes 1 and 2 have videos
    (ds / "meta/episodes.jsonl").write_text("\n".join(lines) + "\n")
    for line in lines:
        i = json.loads(line)["episode_index"]
        for sub in ("data/chunk-000", "videos/chunk-000/observation.images.cam_high"):
            name = f"episode_{i:06d}.{'parquet' if sub.startswith('data') else 'mp4'}"
            (ds / sub).mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / sub / name, ds / sub / name)
    _edit_info(
        ds,
        data_path="data/chunk-{chunk_index:03d}/episode_{episode_index:06d}.parquet",
        video_path="videos/chunk-{chunk_index:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    )
    rec = open_recording(ds)
    eps = rec.episodes()
    assert [e.n_frames for e in eps] == [json.loads(x)["length"] for x in lines]
    assert not [p for p in rec.problems() if "missing" in p]


@pytest.mark.parametrize(
    ("template", "message"),
    [
        ("data/chunk-{chunk:03d}/file-{file_index:03d}.parquet", "uses {chunk}; the accepted fields are"),
        ("data/{chunk_index.__class__.__mro__}.parquet", "uses {chunk_index.__class__.__mro__}"),
        ("data/{chunk_index[0]}.parquet", "uses {chunk_index[0]}"),
        ("data/{file_index!r}.parquet", "uses {file_index!r}"),
        ("../../../etc/{file_index:03d}.parquet", "outside the dataset"),
        ("data/../../{file_index:03d}.parquet", "outside the dataset"),
        ("/etc/{file_index:03d}.parquet", "is an absolute path"),
        ("data/{file_index:>99}.parquet", "format '>99' of {file_index} is not allowed"),
        (17, "must be a path template string"),
    ],
)
def test_templates_are_untrusted_text(dataset, tmp_path, template, message):
    bad = _copy(dataset, tmp_path / "bad")
    _edit_info(bad, data_path=template)
    with pytest.raises(Vla0Error, match=r"info\.json") as e:
        open_recording(bad)
    assert message in str(e.value) and "data_path" in str(e.value)
    code, _, err = cli("inspect", bad)
    one_line_error(code, err, "info.json", message)


# -- videos, timestamps, counts --------------------------------------------------------------------


def test_videos_under_another_folder_than_declared_are_found_and_reported(dataset, tmp_path):
    want = _frames(dataset)
    moved = _copy(dataset, tmp_path / "moved")
    (moved / "videos").rename(moved / "video")
    rec = open_recording(moved)
    assert [p for p in rec.problems() if "under video/ (same layout): read from there" in p]
    assert _frames(moved) == want
    first = next(rec.episodes()[0].frames())
    assert first.images["front"].shape == (48, 64, 3)
    code, out, _ = cli("inspect", moved)
    assert code == 0 and "video/" in out


def test_videos_in_another_layout_are_named_in_the_error(dataset, tmp_path):
    moved = _copy(dataset, tmp_path / "moved")
    (moved / "video").mkdir()
    (moved / "videos").rename(moved / "video" / "elsewhere")
    with pytest.raises(Vla0Error, match=r"is missing .*the dataset has \.mp4 files under video/"):
        open_recording(moved).episodes()


def test_stats_need_no_videos(dataset, tmp_path):
    bare = _copy(dataset, tmp_path / "bare")
    shutil.rmtree(bare / "videos")
    spec = open_recording(bare).default_spec()
    with pytest.raises(Vla0Error, match=r"video for 'observation\.images\.front' is missing"):
        open_recording(bare).episodes(spec)  # converting needs them ...
    got = stats_of_recordings([bare], spec).stats  # ... stats do not
    actions = np.array(pq.read_table(bare / "data/chunk-000/file-000.parquet").column("action").to_pylist())
    assert np.array_equal(got.min, actions.min(axis=0)) and np.array_equal(got.max, actions.max(axis=0))
    code, _, err = cli("stats", bare, "--out", tmp_path / "s.json")
    assert code == 0, err


def test_stats_of_a_real_dataset_without_its_videos(shared_real, tmp_path):
    root = shared_real / "SamueleSandrini__record-test"
    code, _, err = cli("stats", root, "--out", tmp_path / "s.json")
    assert code == 0, err
    doc = json.loads((tmp_path / "s.json").read_text())
    actions = np.array(pq.read_table(root / "data/chunk-000/file-000.parquet").column("action").to_pylist())
    assert doc["min"] == actions.min(axis=0).tolist() and doc["max"] == actions.max(axis=0).tolist()


# -- malformed info.json and metadata ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"features": ["action"]}, "field 'features' must be an object"),
        ({"features": {"action": {"dtype": "float32", "shape": "6"}}}, "'shape' must be a list"),
        ({"features": {"action": {"dtype": "float32", "shape": [-1]}}}, "'shape' must be a list"),
        ({"features": {"action": {"shape": [6]}}}, "'dtype' must be a string"),
        ({"fps": "fast"}, "field 'fps' must be a number"),
        ({"fps": -30}, "field 'fps' must be a positive number"),
        ({"total_frames": -3}, "field 'total_frames' -3 is out of range"),
        ({"chunks_size": "many"}, "field 'chunks_size' must be an integer"),
    ],
)
def test_malformed_info_json_is_one_line(dataset, tmp_path, change, message):
    bad = _copy(dataset, tmp_path / "bad")
    _edit_info(bad, **change)
    code, _, err = cli("inspect", bad)
    one_line_error(code, err, "info.json", message)


def test_fps_given_as_text_is_read_and_reported(dataset, tmp_path):
    odd = _copy(dataset, tmp_path / "odd")
    _edit_info(odd, fps="30")
    rec = open_recording(odd)
    assert rec.fps == 30.0 and "info.json: 'fps' is a string ('30'), read as 30" in rec.problems()


@pytest.mark.parametrize("value", [-1, 2**62])
def test_episode_index_out_of_range_is_one_line(dataset, tmp_path, value):
    bad = _copy(dataset, tmp_path / "bad")
    meta = bad / "meta/episodes/chunk-000/file-000.parquet"
    t = pq.read_table(meta)
    col = t.column("episode_index").to_pylist()
    col[1] = value
    pq.write_table(
        t.set_column(t.schema.get_field_index("episode_index"), "episode_index", pa.array(col)), meta
    )
    code, _, err = cli("inspect", bad)
    one_line_error(code, err, "file-000.parquet row 1", f"episode_index {value} is out of range")


# -- never a success on nothing ------------------------------------------------------------------------


def test_convert_refuses_when_every_image_is_malformed(tmp_path):
    bag = write_ros2_bag(
        tmp_path / "bad", SynthConfig(duration_s=1.0, image_size=(64, 48), faults=("corrupt_image:1",))
    )
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)
    code, _, err = cli("convert", bag, "-p", spec, "--out", tmp_path / "out")
    one_line_error(code, err, "no frame could be written", "decode_error")
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_convert_refuses_without_a_camera(tmp_path):
    bag = write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=1.0, image_size=(64, 48)))
    code, _, err = cli(
        "convert", bag, "--state", "/follower/joint_states", "--fps", "10", "--out", tmp_path / "o"
    )
    one_line_error(code, err, "no camera selected", "--camera")


def test_stats_report_what_they_dropped(tmp_path):
    bag = write_ros2_bag(
        tmp_path / "nan", SynthConfig(duration_s=2.0, image_size=(64, 48), faults=("nan_joint:3",))
    )
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)
    code, out, err = cli("stats", bag, "-p", spec)
    assert code == 0, err
    rec = stats_of_recordings([bag], SPEC)
    assert rec.dropped_total > 0 and f"{rec.dropped_total} tick(s) dropped and not counted" in out
    assert "non_finite_message" in out


# -- absurd settings ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--image-size", "100000x100000"], "image_width"),
        (["-H", "1024"], "horizon"),
        (["--fps", "1001"], "fps"),
        (["--fps", "nan"], "is not a finite number"),
        (["--fps", "inf"], "fps"),
        (["--workers", "0"], "workers must be a whole number of at least 1"),
        (["--shard-size-mb", "inf"], "shard_size_mb"),
    ],
)
def test_absurd_settings_are_refused_before_any_work(tmp_path, args, message):
    bag = write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=0.5, image_size=(64, 48)))
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)
    code, _, err = cli("convert", bag, "-p", spec, "--out", tmp_path / "o", *args)
    one_line_error(code, err, message)
    assert not (tmp_path / "o").exists()


# -- operating-system errors ----------------------------------------------------------------------


def test_a_file_size_limit_is_one_line_naming_the_output(tmp_path):
    import resource

    bag = write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=2.0, image_size=(160, 120)))
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    out = tmp_path / "o"
    r = procs.run(
        [*CLI, "convert", bag, "-p", spec, "--out", out],
        capture_output=True,
        text=True,
        cwd=ROOT,
        preexec_fn=limit,
    )
    one_line_error(r.returncode, r.stderr, str(out), "File too large")


def test_an_output_under_a_file_is_one_line_naming_the_path(tmp_path):
    bag = write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=0.5, image_size=(64, 48)))
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)
    (tmp_path / "afile").write_text("x")
    code, _, err = cli("convert", bag, "-p", spec, "--out", tmp_path / "afile" / "o")
    one_line_error(code, err, str(tmp_path / "afile"), "Not a directory")


def test_fps_above_the_state_rate_warns_and_counts_repeated_ticks(tmp_path):
    bag = write_ros2_bag(
        tmp_path / "slow", SynthConfig(duration_s=1.0, joint_hz=50.0, camera_hz=200.0, image_size=(32, 24))
    )
    spec = tmp_path / "spec.toml"
    SPEC.with_overrides(fps=200.0).save(spec)
    code, _, err = cli("convert", bag, "-p", spec, "--out", tmp_path / "o")
    assert code == 0, err
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    frames = m["counts"]["frames"]["train"] + m["counts"]["frames"]["val"]
    # 50 Hz sampled at 200 Hz: about three of every four frames repeat the state before them
    assert 0.6 * frames <= m["counts"]["repeated"]["state"] <= 0.8 * frames, (m["counts"], frames)
    assert "warning:" in err and "repeat the previous state message" in err
    code, _, err = cli("convert", bag, "-p", spec, "--fps", "30", "--out", tmp_path / "o30")
    assert code == 0 and "warning" not in err
    assert json.loads((tmp_path / "o30" / "manifest.json").read_text())["counts"]["repeated"] == {}


# -- damaged files name themselves --------------------------------------------------------------------


def _damaged_copies(src: Path, tmp: Path, n: int = 12) -> list[Path]:
    """Copies of one file with a run of bytes overwritten at n places spread through it (and one
    cut short), the damage a killed recorder or a bad disk leaves."""
    data = src.read_bytes()
    out = []
    for k in range(n):
        at = 16 + (len(data) - 64) * k // n
        bad = bytearray(data)
        bad[at : at + 24] = bytes((at + i * 97) % 251 for i in range(24))
        p = tmp / f"d{k}" / src.name
        p.parent.mkdir(parents=True)
        p.write_bytes(bytes(bad))
        out.append(p)
    cut = tmp / "cut" / src.name
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) * 2 // 3])
    return [*out, cut]


@pytest.mark.parametrize("kind", ["ros2-mcap", "ros1", "foxglove-mcap"])
def test_every_error_from_a_damaged_file_names_it(tmp_path, kind):
    from vla0_data.convert.tasks import scan_source
    from vla0_data.jobs.inspect import inspect_recording
    from vla0_data.synth.recordings import write_foxglove_mcap, write_ros1_bag

    cfg = SynthConfig(duration_s=1.0, image_size=(32, 24))
    spec = SPEC
    if kind == "ros2-mcap":
        src = next(write_ros2_bag(tmp_path / "bag", cfg).glob("*.mcap"))
    elif kind == "ros1":
        src = write_ros1_bag(tmp_path / "r.bag", cfg)
    else:
        src = write_foxglove_mcap(tmp_path / "f.mcap", cfg)
        spec = PipelineSpec.load(ROOT / "pipelines/foxglove_mcap.toml").with_overrides(fps=15.0)
    failed = 0
    for p in _damaged_copies(src, tmp_path / "damaged"):
        for step in (lambda p=p: inspect_recording(p), lambda p=p: scan_source(str(p), spec.dumps())):
            try:
                step()
            except Vla0Error as e:
                failed += 1
                assert str(p) in str(e), str(e)
                assert "\n" not in str(e)
    assert failed, "no copy was damaged enough to fail: the test tests nothing"
