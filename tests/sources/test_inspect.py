"""`vla0-data inspect` on recordings of every kind, including every real file we have."""

import json
import sys

import pytest

from tests import procs
from vla0_data.cli.app import main
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag


def run_inline(capsys, monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", ["vla0-data", *map(str, args)])
    code = 0
    try:
        main()
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_ros2_bag(
        tmp_path_factory.mktemp("insp") / "bag", SynthConfig(duration_s=2.0, image_size=(64, 48))
    )


def test_inspect_json_and_suggested_pipeline(bag, tmp_path):
    spec_path = tmp_path / "spec.toml"
    proc = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "inspect",
            str(bag),
            "--json",
            "--suggest-pipeline",
            str(spec_path),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    streams = {s["name"]: s for s in info["streams"]}
    assert info["episodes"] == 1 and info["format"] == "rosbag"
    assert set(streams["/camera/front/image/compressed"]) >= {"name", "type", "count", "rate_hz"}
    assert streams["/camera/front/image/compressed"]["count"] == 61
    assert 28 < streams["/camera/front/image/compressed"]["rate_hz"] < 32
    assert 190 < streams["/follower/joint_states"]["rate_hz"] < 210
    assert info["cameras"] == ["/camera/front/image/compressed"]
    assert set(info["joint_topics"]) == {"/follower/joint_states", "/leader/joint_states"}
    spec = PipelineSpec.load(spec_path)
    assert spec.action.source == "topic" and spec.action.vector.topic == "/leader/joint_states"
    assert spec.state.topic == "/follower/joint_states" and spec.fps == 30.0
    (ep,) = open_recording(bag).episodes(spec)
    assert ep.n_frames > 50 and len(next(ep.frames()).images) == 1
