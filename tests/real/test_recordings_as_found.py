"""Recordings as people actually have them: LeRobot datasets from other versions and tools,
absurd settings, and conversions that would have succeeded on nothing. Each is read right or
refused in one line (exit 2) naming the file, field or value."""

from __future__ import annotations

import importlib.util
import json
import shutil
import signal
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.sources import open_recording
from vla0_data.stats.measure import stats_of_recordings
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import SynthConfig, camera_image, write_ros2_bag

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
    # the refusal, after the one warning (per worker) that says why the camera's images fail
    *why, refusal = err.strip().splitlines()
    one_line_error(code, refusal, "no frame could be written", "decode_error")
    assert why and all("camera 'front'" in w and "corrupt or unsupported compressed image" in w for w in why)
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
    assert rec.dropped.total > 0 and f"{rec.dropped.total} tick(s) dropped and not counted" in out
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
        (["--workers", "100000"], "--workers 100000: this machine has"),
        (["--shard-size-mb", "inf"], "shard_size_mb"),
        *(
            [(["--engine", "ray", "--workers", "100000"], "a Ray started here of more than")]
            if importlib.util.find_spec("ray")
            else []
        ),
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


@pytest.mark.parametrize(
    ("stream", "rates", "fps", "share", "native", "kind"),
    [
        # 50 Hz sampled at 200 Hz: about three of every four frames repeat the state before them
        ("state", dict(duration_s=1.0, joint_hz=50.0, camera_hz=200.0), 200.0, (0.6, 0.8), 30, "vectors"),
        # a 15 Hz camera at 30 fps shows each image on two frames
        (
            "camera:front",
            dict(duration_s=2.0, joint_hz=200.0, camera_hz=15.0),
            30.0,
            (0.4, 0.6),
            15,
            "images",
        ),
    ],
)
def test_fps_above_a_streams_rate_warns_and_counts_repeated_frames(
    tmp_path, stream, rates, fps, share, native, kind
):
    bag = write_ros2_bag(tmp_path / "slow", SynthConfig(image_size=(32, 24), **rates))
    spec = tmp_path / "spec.toml"
    SPEC.with_overrides(fps=fps).save(spec)
    code, _, err = cli("convert", bag, "-p", spec, "--out", tmp_path / "o")
    assert code == 0, err
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    frames = m["counts"]["frames"]["train"] + m["counts"]["frames"]["val"]
    lo, hi = share
    assert lo * frames <= m["counts"]["repeated"][stream] <= hi * frames, (m["counts"], frames)
    assert "warning:" in err and f"repeat the previous {stream} message" in err
    assert f"those {kind} carry no new information" in err
    code, _, err = cli("convert", bag, "-p", spec, "--fps", str(native), "--out", tmp_path / "native")
    assert code == 0 and "warning" not in err
    assert json.loads((tmp_path / "native" / "manifest.json").read_text())["counts"]["repeated"] == {}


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
    from vla0_data.runner.scan import scan_source
    from vla0_data.sources.inspect import inspect_recording
    from vla0_data.testing.recordings import write_foxglove_mcap, write_ros1_bag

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
        for step in (lambda p=p: inspect_recording(p), lambda p=p: scan_source(str(p), spec)):
            try:
                step()
            except Vla0Error as e:
                failed += 1
                assert str(p) in str(e), str(e)
                assert "\n" not in str(e)
    assert failed, "no copy was damaged enough to fail: the test tests nothing"


# -- ROS 2 CDR MCAP from non-ROS tools, custom types ------------------------------------------------------

HEADER = (
    "=" * 80
    + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + "=" * 80
    + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
ARM = "std_msgs/Header header\nfloat64[] position\nstring[] name\n"
JOINTS = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"


def _mcap_ros2(path: Path, schema_name: str, definition: str, n: int = 50, stored: str | None = None) -> Path:
    """An MCAP written by mcap's own ROS 2 CDR serializer (no ROS, no rosbags), as non-ROS tools
    write; ``stored`` is the definition its schema record carries (default: the real one)."""
    from mcap.writer import Writer
    from mcap_ros2._dynamic import serialize_dynamic

    encode = serialize_dynamic(schema_name, definition)[schema_name]
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        text = definition if stored is None else stored
        schema_id = w.register_schema(schema_name, "ros2msg", text.encode())
        channel = w.register_channel("/arm/state", "cdr", schema_id)
        for i in range(n):
            t = 1_000_000_000 + i * 20_000_000
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "base"},
                "name": ["a", "b", "c"],
                "position": [0.01 * i, 0.2, -0.3],
                "velocity": [],
                "effort": [],
            }
            if "velocity" not in definition:
                del msg["velocity"], msg["effort"]
            w.add_message(channel, log_time=t, data=encode(msg), publish_time=t)
        w.finish()
    return path


def _positions(path: Path, spec: PipelineSpec) -> np.ndarray:
    (ep,) = open_recording(path, msg_files=spec.msg_files).episodes(spec)
    return ep.states()


def test_custom_types_come_from_the_files_own_schemas(tmp_path):
    path = _mcap_ros2(tmp_path / "arm.mcap", "my_robot/ArmState", ARM + HEADER)
    spec = PipelineSpec.from_dict(
        {"fps": 10.0, "state": {"topic": "/arm/state", "kind": "fields", "paths": ["position"]}}
    )
    states = _positions(path, spec)
    assert states.shape[1] == 3 and np.allclose(states[:, 1:], [0.2, -0.3])
    assert np.allclose(np.diff(states[:, 0]), 0.05)  # 10 Hz over 50 Hz messages, 0.01 a message


def test_msg_files_reach_a_file_whose_schema_lacks_the_definition(tmp_path):
    path = _mcap_ros2(tmp_path / "arm.mcap", "my_robot/ArmState", ARM + HEADER, stored="")
    spec = {"fps": 10.0, "state": {"topic": "/arm/state", "kind": "fields", "paths": ["position"]}}
    with pytest.raises(Vla0Error, match=r"empty definition of my_robot/msg/ArmState: add its \.msg") as e:
        _positions(path, PipelineSpec.from_dict(spec))
    assert str(path) in str(e.value)
    msg = tmp_path / "defs" / "my_robot" / "msg" / "ArmState.msg"
    msg.parent.mkdir(parents=True)
    msg.write_text(ARM)
    states = _positions(path, PipelineSpec.from_dict({**spec, "msg_files": [str(msg)]}))
    assert states.shape == (9, 3) and np.allclose(states[:, 1:], [0.2, -0.3])


def test_joint_states_named_without_msg_are_joint_states(tmp_path):
    path = _mcap_ros2(tmp_path / "js.mcap", "sensor_msgs/JointState", JOINTS + HEADER)
    streams = {s.name: s for s in open_recording(path).streams()}
    assert (
        streams["/arm/state"].type == "sensor_msgs/msg/JointState" and streams["/arm/state"].role == "joints"
    )
    spec = PipelineSpec.from_dict({"fps": 10.0, "state": {"topic": "/arm/state", "joints": ["c", "a"]}})
    states = _positions(path, spec)
    assert np.allclose(states[:, 0], -0.3) and np.allclose(np.diff(states[:, 1]), 0.05)


# -- a ROS 2 bag folder without metadata.yaml ----------------------------------------------------------------


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_killed_recording_without_metadata_yaml_reads_with_a_warning(tmp_path, storage):
    cfg = SynthConfig(duration_s=1.0, image_size=(32, 24))
    whole = write_ros2_bag(tmp_path / "whole" / "rec", cfg, storage=storage)
    killed = tmp_path / "killed" / "rec"
    shutil.copytree(whole, killed)
    (killed / "metadata.yaml").unlink()
    spec = tmp_path / "spec.toml"
    SPEC.save(spec)
    code, _, err = cli("convert", whole, "-p", spec, "--out", tmp_path / "a")
    assert code == 0, err
    code, _, err = cli("convert", killed, "-p", spec, "--out", tmp_path / "b")
    assert code == 0, err
    assert "vla0-data: warning:" in err and "no metadata.yaml" in err and str(killed) in err
    for p in sorted((tmp_path / "a" / "data").iterdir()):
        assert (tmp_path / "b" / "data" / p.name).read_bytes() == p.read_bytes()


# -- suggesting a pipeline -------------------------------------------------------------------------------


def _with_log_topics(cfg: SynthConfig):
    """The synthetic recording's messages plus a busy /rosout (rcl_interfaces/msg/Log) and
    /diagnostics, as a real robot's bag holds them."""
    from vla0_data.testing.recordings import _ros_messages

    def messages(ts):
        T = ts.types
        out = list(_ros_messages(cfg, ts, ros1=False))
        t0 = out[0][2]
        for i in range(int(cfg.duration_s * 500)):  # more messages than any other topic
            t = t0 + i * 2_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            log = T["rcl_interfaces/msg/Log"](
                stamp=stamp, level=20, name="node", msg="hello", file="f.cpp", function="g", line=i
            )
            out.append(("/rosout", "rcl_interfaces/msg/Log", t, log))
        return sorted(out, key=lambda m: m[2])

    return messages


def test_suggested_spec_ranks_joint_states_and_never_picks_logs(tmp_path):
    from vla0_data.testing.recordings import write_ros2_messages

    cfg = SynthConfig(duration_s=2.0, image_size=(32, 24))
    bag = write_ros2_messages(tmp_path / "bag", _with_log_topics(cfg))
    spec_path = tmp_path / "spec.toml"
    code, _, err = cli("inspect", bag, "--suggest-pipeline", spec_path)
    assert code == 0, err
    spec = PipelineSpec.load(spec_path)
    assert spec.state.topic == "/follower/joint_states"
    assert spec.action.source == "topic" and spec.action.vector.topic == "/leader/joint_states"


def test_the_suggested_spec_converts_as_written(tmp_path):
    # a slow, jittery state stream: the default fps (the camera's 30 Hz) would repeat its messages,
    # and the default 100 ms hold would drop ticks on its late messages
    cfg = SynthConfig(duration_s=4.0, joint_hz=12.0, jitter_ms=25.0, image_size=(32, 24))
    bag = write_ros2_bag(tmp_path / "bag", cfg)
    spec_path = tmp_path / "spec.toml"
    code, _, err = cli("inspect", bag, "--suggest-pipeline", spec_path)
    assert code == 0, err
    spec = PipelineSpec.load(spec_path)
    assert spec.fps <= 12.0
    assert spec.state.align.max_age_ms >= 1.5 * 1000 / 12
    # the recording names no instruction: the spec says where to write it, and convert refuses it unwritten
    text = spec_path.read_text()
    assert 'task = ""' in text and 'write it in task = "..."' in text
    code, _, err = cli("convert", bag, "-p", spec_path, "--out", tmp_path / "refused")
    assert code == 2 and "no instruction" in err, err
    spec_path.write_text(text.replace('task = ""', 'task = "pick up the cube"'))
    code, _, err = cli("convert", bag, "-p", spec_path, "--out", tmp_path / "o")
    assert code == 0 and "warning" not in err, err
    m = json.loads((tmp_path / "o" / "manifest.json").read_text())
    frames = m["counts"]["frames"]["train"] + m["counts"]["frames"]["val"]
    assert frames >= 0.9 * 4.0 * spec.fps and m["counts"]["repeated"] == {}
    stale = sum(n for s, r in m["counts"]["dropped"].items() for k, n in r.items() if k == "stale")
    assert stale == 0, m["counts"]["dropped"]


def test_a_lerobot_dataset_without_an_action_named_action_still_gets_a_spec(dataset, tmp_path):
    for name, expect in (("actions", "actions"), ("joint_commands", "joint_commands"), ("qpos", "FILL_IN")):
        ds = _copy(dataset, tmp_path / name)
        info = json.loads((ds / "meta/info.json").read_text())
        info["features"][name] = info["features"].pop("action")
        (ds / "meta/info.json").write_text(json.dumps(info))
        f = ds / "data/chunk-000/file-000.parquet"
        t = pq.read_table(f)
        pq.write_table(t.rename_columns([name if c == "action" else c for c in t.column_names]), f)
        spec_path = tmp_path / f"{name}.toml"
        code, _, err = cli("inspect", ds, "--suggest-pipeline", spec_path)
        assert code == 0, err
        assert PipelineSpec.load(spec_path).action.vector.topic == expect
        text = spec_path.read_text()
        if expect == "FILL_IN":
            assert text.startswith("# no feature is named like an action") and "FILL_IN" in err
        if expect == "actions":  # LeRobot's other spelling converts without a spec at all
            assert not text.startswith("#")
            code, _, err = cli("convert", ds, "--out", tmp_path / f"{name}-out")
            assert code == 0, err


# -- protobuf and JSON give one vector -------------------------------------------------------------------


def test_protobuf_and_json_encodings_of_one_message_give_the_same_vector(tmp_path):
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from google.protobuf import descriptor_pb2
    from google.protobuf.json_format import MessageToDict
    from mcap.writer import Writer

    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name not in seen:
            seen.add(fd.name)
            for dep in fd.dependencies:
                add(dep)
            fd.CopyToProto(fds.file.add())

    add(CameraCalibration.DESCRIPTOR.file)
    files = {}
    for enc in ("protobuf", "json"):
        path = tmp_path / f"{enc}.mcap"
        with open(path, "wb") as f:
            w = Writer(f)
            w.start(profile="", library="test")
            if enc == "protobuf":
                sid = w.register_schema(
                    CameraCalibration.DESCRIPTOR.full_name, "protobuf", fds.SerializeToString()
                )
            else:
                sid = w.register_schema("foxglove.CameraCalibration", "jsonschema", b'{"type": "object"}')
            ch = w.register_channel("/calib", enc, sid)
            for i in range(30):
                m = CameraCalibration(width=640 + i, height=480, frame_id="cam", distortion_model="plumb_bob")
                m.D.extend([0.1 * i, 0.2, 0.3, 0.4, 0.5])
                m.K.extend([float(k + i) for k in range(9)])
                m.R.extend([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])
                m.P.extend([float(k) for k in range(12)])
                m.timestamp.FromNanoseconds(1_000_000_000 + i * 50_000_000)
                data = (
                    m.SerializeToString()
                    if enc == "protobuf"
                    else json.dumps(MessageToDict(m, preserving_proto_field_name=True)).encode()
                )
                t = 1_000_000_000 + i * 50_000_000
                w.add_message(ch, log_time=t, data=data, publish_time=t)
            w.finish()
        files[enc] = path
    spec = PipelineSpec.from_dict({"format": "mcap", "fps": 5.0, "state": {"topic": "/calib"}})
    got = {}
    for enc, path in files.items():
        (ep,) = open_recording(path).episodes(spec)
        got[enc] = (ep.state_names, ep.states())
    names, values = got["protobuf"]
    assert len(names) == 2 + 5 + 9 + 9 + 12  # the scalars and every repeated field
    assert names == got["json"][0]
    assert np.array_equal(values, got["json"][1])


def test_inspect_counts_from_the_data_and_lists_every_mismatch(dataset, tmp_path):
    odd = _copy(dataset, tmp_path / "odd")
    info = json.loads((odd / "meta/info.json").read_text())
    info["total_frames"] = 27623
    info["features"]["action"]["shape"] = [7]
    info["features"]["observation.state"]["dtype"] = "complex128"
    (odd / "meta/info.json").write_text(json.dumps(info))
    code, out, err = cli("inspect", odd, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert {s["name"]: s["count"] for s in doc["streams"]}["action"] == 44  # rows, not info.json's total
    problems = "\n".join(doc["problems"])
    assert "info.json declares total_frames=27623, the data files hold 44 rows" in problems
    assert "feature 'action': info.json declares shape [7] (7 values)" in problems and "holds 6" in problems
    assert "feature 'observation.state': dtype 'complex128' is not one LeRobot writes" in problems


def test_every_episode_with_problems_names_an_episodes_problem(dataset, tmp_path):
    bare = _copy(dataset, tmp_path / "bare")
    shutil.rmtree(bare / "videos")
    _edit_info(bare, total_frames=1)  # a dataset-wide problem listed first
    spec = replace(open_recording(bare).default_spec(), strict=False)
    with pytest.raises(Vla0Error, match=r"every episode has problems; the first: episode 0: video for"):
        open_recording(bare).episodes(spec)


def test_timestamps_drifting_from_a_one_frame_per_row_video_map_by_index(dataset, tmp_path):
    from vla0_data.testing.recordings import camera_index

    drifted = _copy(dataset, tmp_path / "drift")
    f = drifted / "data/chunk-000/file-000.parquet"
    t = pq.read_table(f)
    ts = (
        np.asarray(t.column("timestamp").to_numpy(), dtype=np.float64) * 1.075
    )  # the recorder's clock ran fast
    t = t.set_column(t.schema.get_field_index("timestamp"), "timestamp", pa.array(ts.astype(np.float32)))
    pq.write_table(t, f)
    rec = open_recording(drifted)
    with pytest.warns(Warning, match="timestamps drift up to .* mapped by index"):
        frames = [fr for ep in rec.episodes() for fr in ep.frames()]
    assert len(frames) == 44  # every frame; before, the late rows were dropped as missing_video_frame
    assert [camera_index(fr.images["front"]) for fr in frames] == list(range(44))


def test_fps_on_a_lerobot_dataset_resamples_it(dataset, tmp_path):
    """A 30 Hz dataset converted at 15 Hz gives frames 1/15 s apart, never 30 Hz frames under a
    manifest that says 15."""
    from vla0_data.testing.recordings import camera_index

    rec = open_recording(dataset)
    spec = rec.default_spec().with_overrides(fps=15.0)
    table = pq.read_table(dataset / "data/chunk-000/file-000.parquet")
    actions = np.array(table.column("action").to_pylist())
    ep_col = np.array(table.column("episode_index").to_pylist())
    base = 0
    for ep in rec.episodes(spec):
        rows = actions[ep_col == ep.index]
        frames = list(ep.frames())
        assert ep.n_frames == len(frames) == (len(rows) + 1) // 2
        assert np.allclose(np.diff([f.timestamp_ns for f in frames]) / 1e9, 1 / 15, atol=1e-6)
        assert np.array_equal(ep.actions(), rows[::2])  # hold: the row at each 1/15 s tick
        assert [camera_index(f.images["front"]) for f in frames] == [base + k for k in range(0, len(rows), 2)]
        base += len(rows)
    code, _, err = cli("convert", dataset, "--fps", "15", "--out", tmp_path / "o15")
    assert code == 0, err
    m = json.loads((tmp_path / "o15" / "manifest.json").read_text())
    assert m["config"]["fps"] == 15.0 and m["counts"]["frames"]["train"] + m["counts"]["frames"]["val"] == 22
    code, _, err = cli("convert", dataset, "--fps", "60", "--out", tmp_path / "o60")
    assert code == 0 and "repeat the previous state message" in err, err
