"""doctor on every real recording beside the project: it never crashes (it reports, or refuses
in one Vla0Error naming the file), and what it counts is what the readers report."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tests.conftest import SHARED_REAL
from vla0_data.curate.doctor import doctor
from vla0_data.errors import Vla0Error
from vla0_data.sources import LeRobotRecording, open_recording
from vla0_data.sources.suggest import suggest_spec


def _recordings() -> list[Path]:
    if not SHARED_REAL.is_dir():
        return []
    found: set[Path] = set()
    for p in SHARED_REAL.rglob("*"):
        folder = p.is_dir() and ((p / "meta" / "info.json").exists() or (p / "metadata.yaml").exists())
        file = p.is_file() and p.suffix in (".bag", ".mcap") and not (p.parent / "metadata.yaml").exists()
        if folder or file:
            found.add(p)
    return sorted(found)


RECORDINGS = _recordings()
# Recordings with a joint or numeric stream (and LeRobot datasets): these must be read, not refused.
READ = {
    "SamueleSandrini__record-test",
    "YifanTian07__G1-policy-train",
    "chenfei-source__ACT-robot-manipulation/dataset",
    "careslab__scripts_folder/test.bag",
    "priban42__ObjectTrackingDataset/joint_states.bag",
    "cruise-automation__rosbag.js/fixtures/example.bag",
    "cruise-automation__rosbag.js/fixtures/example-lz4.bag",
    "cruise-automation__rosbag.js/fixtures/example-bz2.bag",
    "ros2__rosbag2/rosbag2_tests/resources/mcap/cdr_test",
    "ros2__rosbag2/rosbag2_tests/resources/sqlite3/cdr_test",
    "ros2__rosbag2/rosbag2_transport/test/resources/mcap/rewriter_b",
    "ros2__rosbag2/rosbag2_py/test/resources/mcap/convert_b",
    "ros2__rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek",
}


def test_there_are_real_recordings_to_read(shared_real):
    assert len(RECORDINGS) > 50, RECORDINGS
    assert {str(p.relative_to(SHARED_REAL)) for p in RECORDINGS} >= READ


def _spec(path: Path):
    """The guessed spec; a LeRobot dataset without its videos (as found here) read without cameras."""
    spec = suggest_spec(path).spec
    if isinstance(open_recording(path), LeRobotRecording):
        spec = replace(spec, cameras=())
    return spec


@pytest.mark.real
@pytest.mark.parametrize("path", RECORDINGS, ids=lambda p: str(p.relative_to(SHARED_REAL)))
def test_doctor_reads_or_refuses_and_agrees_with_the_readers(path):
    try:
        spec = _spec(path)
        report = doctor([path], spec)
    except Vla0Error as e:
        assert str(path) in str(e), e  # a refusal names the recording
        assert str(path.relative_to(SHARED_REAL)) not in READ, f"{path} should be read: {e}"
        return
    rec = open_recording(path)
    try:
        eps = rec.episodes(spec)
        assert [e.frames for e in report.episodes] == [e.n_frames for e in eps]
        assert all(e.seconds > 0 for e in report.episodes if e.frames > 1)
        counts = {s.name: s.count for s in rec.streams()}
    finally:
        rec.close()
    for s in report.streams:
        assert s.clock.messages == counts[s.topic], s.topic
    for e in report.episodes:
        assert int(e.idle_action.sum()) <= e.frames and len(e.idle_action) == e.frames
        assert all(len(m) == e.frames for m in e.frozen.values())
    doc = report.to_dict()
    from vla0_data.io.schemas import validate

    validate(doc, "doctor_report", str(path))
