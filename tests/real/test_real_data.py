"""Recordings written by other people's tools (../shared/data/real): read exactly, or fail clearly."""

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.conftest import SHARED_REAL
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec, VectorSpec
from vla0_data.sources import open_recording
from vla0_data.sources.mcap_backend import McapBackend

pytestmark = pytest.mark.real

CONFORMANCE = sorted((SHARED_REAL / "foxglove__mcap/tests/conformance/data").glob("*/*.mcap"))


def test_conformance_files_are_all_there(shared_real):
    assert len(CONFORMANCE) == 161


@pytest.mark.parametrize("path", CONFORMANCE, ids=lambda p: p.stem)
def test_mcap_conformance_yields_exactly_the_expected_messages(path):
    expected = json.loads(path.with_suffix(".json").read_text())
    want = sorted(
        (
            int(f["channel_id"]),
            int(f["log_time"]),
            int(f["publish_time"]),
            int(f["sequence"]),
            bytes(int(b) for b in f["data"]),
        )
        for f in (dict(r["fields"]) for r in expected["records"] if r["type"] == "Message")
    )
    try:
        with McapBackend(path) as b:
            got = sorted(
                (raw[1].id, t, raw[2].publish_time, raw[2].sequence, bytes(raw[2].data))
                for _, t, raw in b.iter_raw(list(b.topics()))
            )
    except Vla0Error as e:  # allowed, if it names the file
        assert str(path) in str(e)
        return
    assert got == want


def _rosbag2_recordings() -> list[Path]:
    root = SHARED_REAL / "ros2__rosbag2"
    bags = sorted({p.parent for p in root.rglob("metadata.yaml")})
    loose = sorted(
        p for p in (root / "rosbag2_cpp/test/rosbag2_cpp/bags").glob("*") if p.suffix in (".mcap", ".db3")
    )
    return bags + loose + [root / "rosbag2_tests/resources/empty_dir"]


@pytest.mark.parametrize(
    "path", _rosbag2_recordings(), ids=lambda p: str(p.relative_to(SHARED_REAL / "ros2__rosbag2"))
)
def test_rosbag2_resources_read_or_fail_clearly(path):
    try:
        rec = open_recording(path)
        streams = rec.streams()
        counts: Counter[str] = Counter()
        for topic, _, raw in rec.backend.iter_raw([s.name for s in streams]):
            rec.backend.decode(topic, raw)
            counts[topic] += 1
    except Vla0Error as e:
        assert str(path) in str(e) or path.name in str(e)
        return
    assert {s.name: s.count for s in streams} == dict(counts) | {
        s.name: 0 for s in streams if s.name not in counts
    }


def test_split_bag_reads_all_its_files(shared_real):
    rec = open_recording(shared_real / "ros2__rosbag2/rosbag2_py/test/resources/sqlite3/wbag")
    streams = {s.name: s.count for s in rec.streams()}
    assert len(streams) == 8 and sum(streams.values()) > 5000  # messages from all five .db3 files


ROSBAG_JS = SHARED_REAL / "cruise-automation__rosbag.js/fixtures"


@pytest.mark.parametrize("name", ["example.bag", "example-bz2.bag", "example-lz4.bag"])
def test_rosbag_js_fixtures_match_the_plain_bag(name):
    def counts(p):
        rec = open_recording(p)
        return {s.name: s.count for s in rec.streams()}

    assert counts(ROSBAG_JS / name) == counts(ROSBAG_JS / "example.bag")
    assert sum(counts(ROSBAG_JS / name).values()) == 8647


def test_rosbag_js_unsorted_chunks_come_out_in_time_order():
    rec = open_recording(ROSBAG_JS / "example-unsorted-chunks.bag")
    times = [t for _, t, _ in rec.backend.iter_raw([s.name for s in rec.streams()])]
    assert len(times) == 3 and times == sorted(times)


@pytest.mark.parametrize("name", ["no-messages.bag", "empty-file.bag"])
def test_rosbag_js_degenerate_fixtures_fail_clearly(name):
    path = ROSBAG_JS / name
    try:
        rec = open_recording(path)
        streams = rec.streams()
    except Vla0Error as e:
        assert name in str(e)
        return
    assert sum(s.count for s in streams) == 0
    with pytest.raises(Vla0Error, match="not in the recording"):
        rec.episodes(PipelineSpec(state=VectorSpec("/joint_states")))


def test_franka_bag_joint_states(shared_real):
    rec = open_recording(shared_real / "priban42__ObjectTrackingDataset/joint_states.bag")
    (ep,) = rec.episodes(PipelineSpec(fps=30.0, state=VectorSpec("/joint_states")))
    assert ep.state_names[:2] == ("panda_joint1", "panda_joint2") and len(ep.state_names) == 9
    assert 950 <= ep.n_frames <= 990
    assert np.isfinite(ep.states()).all()


def test_dvrk_bag_with_empty_joint_names_goes_by_order(shared_real):
    rec = open_recording(shared_real / "careslab__scripts_folder/test.bag")
    spec = PipelineSpec(fps=50.0, state=VectorSpec("/dvrk/MTMR/position_joint_current"))
    (ep,) = rec.episodes(spec)
    assert ep.state_names[0] == "joint_0" and ep.n_frames > 1300
    with pytest.raises(Vla0Error, match="carry no joint names"):
        rec.episodes(replace(spec, state=replace(spec.state, joints=("outer_yaw",))))


def test_ros1_bag_and_its_broken_ros2_conversion(shared_real):
    def strings(p):
        rec = open_recording(p)
        topics = [s.name for s in rec.streams()]
        return [rec.backend.decode(t, raw).data for t, _, raw in rec.backend.iter_raw(topics)]

    base = shared_real / "cerebra-crb__rosbag1-to-ros2-reader"
    assert strings(base / "demo.bag") == ["hello world", "hello again", "diagnostics"]
    # That converter wrote ROS 1 payloads without the CDR encapsulation header: a named error.
    with pytest.raises(
        Vla0Error, match=r"demo_ros2: topic '/chatter': cannot decode a std_msgs/msg/String.*CDR"
    ):
        strings(base / "demo_ros2")
    chatter = strings(shared_real / "foxglove__mcap/testdata/db3/chatter.db3")
    assert len(chatter) == 7 and all(s.startswith("Hello World") for s in chatter)


# -- LeRobot ---------------------------------------------------------------------------------------


def test_lerobot_v30_without_videos(shared_real):
    root = shared_real / "SamueleSandrini__record-test"
    rec = open_recording(root)
    problems = rec.problems()
    assert any("video for 'observation.images.front' is missing" in p for p in problems)
    with pytest.raises(Vla0Error, match=r"video for 'observation\.images\.front' is missing.*strict = false"):
        rec.episodes()
    eps = rec.episodes(replace(rec.default_spec(), cameras=()))
    assert [e.n_frames for e in eps] == [373, 373, 373, 373] or sum(e.n_frames for e in eps) == 1492
    table = pq.read_table(root / "data/chunk-000/file-000.parquet")
    want = np.array(table.column("action").to_pylist())
    assert np.array_equal(np.concatenate([e.actions() for e in eps]), want)
    assert eps[0].task == "Pick the orange cube and place it in the box"
    assert eps[0].action_names[0] == "shoulder_pan.pos"


def test_lerobot_v21_partial_videos(shared_real):
    rec = open_recording(shared_real / "YifanTian07__G1-policy-train")
    missing = [p for p in rec.problems() if "is missing" in p]
    assert len(missing) == 96
    eps = rec.episodes(replace(rec.default_spec(), strict=False))
    assert [e.index for e in eps] == [1, 2, 4, 10]
    assert eps[0].drops.to_dict() == {"episode": {"skipped_problem": 96}}
    frames = eps[0].frames()
    first = next(frames)
    assert first.images["cam_high"].shape == (480, 640, 3) and first.action.shape == (26,)
    assert 1 + sum(1 for _ in frames) == eps[0].n_frames == 393


def test_lerobot_v30_many_files(shared_real):
    rec = open_recording(shared_real / "chenfei-source__ACT-robot-manipulation/dataset")
    eps = rec.episodes(replace(rec.default_spec(), cameras=()))
    assert len(eps) == 55 and sum(e.n_frames for e in eps) == 13331
    assert eps[0].states().shape[1] == 7 and eps[0].actions().shape[1] == 6
