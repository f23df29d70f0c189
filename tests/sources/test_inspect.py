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


def _stalled_and_doubled(ts):
    """A 30 Hz camera that stalls for 4 s, and a 100 Hz joint stream whose every message was
    logged twice at one instant (a second recorder on the same topic)."""
    import io

    import numpy as np
    from PIL import Image

    from vla0_data.testing.recordings import compressed_image_msg, joint_state_msg

    buf = io.BytesIO()
    Image.new("RGB", (32, 24), (200, 0, 0)).save(buf, "JPEG")
    out = []
    for i in range(300):  # 10 s at 30 Hz, none from 3 s to 7 s
        t = i / 30
        if not 3 <= t < 7:
            msg = compressed_image_msg(ts, t, "cam", buf.getvalue(), "jpeg", False)
            out.append(("/cam", "sensor_msgs/msg/CompressedImage", round(t * 1e9), msg))
    for i in range(1000):
        msg = joint_state_msg(ts, i / 100, ("a", "b"), np.array([i, -i], float), False)
        out += [("/joints", "sensor_msgs/msg/JointState", round(i * 1e7) + 1, msg)] * 2
    return sorted(out, key=lambda m: m[2])


def test_rates_leave_out_a_dropout_and_count_a_doubled_instant_once(tmp_path):
    from vla0_data.sources.inspect import inspect_recording
    from vla0_data.sources.suggest import suggest_spec
    from vla0_data.testing.recordings import write_ros2_messages

    bag = write_ros2_messages(tmp_path / "bag", _stalled_and_doubled)
    info = inspect_recording(bag)
    rate = {s["name"]: s["rate_hz"] for s in info["streams"]}
    assert rate["/cam"] == pytest.approx(30, rel=1e-3) and rate["/joints"] == pytest.approx(100, rel=1e-3)
    (problem,) = info["problems"]
    assert "'/joints': 1000 message(s) logged at the same instant" in problem
    spec = suggest_spec(bag).spec
    assert spec.fps == 30 and spec.cameras[0].align.max_age_ms == 100  # the stall is a gap, not jitter


def _velocities_only(ts):
    """A 50 Hz JointState stream of a driver that reports velocities alone, and a camera."""
    import io

    import numpy as np
    from PIL import Image

    from vla0_data.testing.recordings import compressed_image_msg

    T = ts.types
    buf = io.BytesIO()
    Image.new("RGB", (32, 24), (0, 0, 200)).save(buf, "JPEG")
    out = []
    for i in range(100):
        stamp = T["builtin_interfaces/msg/Time"](sec=1 + i // 50, nanosec=(i % 50) * 20_000_000)
        msg = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
            name=["a", "b"],
            position=np.zeros(0),
            velocity=np.array([i, -i], float),
            effort=np.zeros(0),
        )
        out.append(("/joint_states", "sensor_msgs/msg/JointState", 10**9 + i * 20_000_000, msg))
    for i in range(20):
        t = 1 + i / 10
        msg = compressed_image_msg(ts, t, "cam", buf.getvalue(), "jpeg", False)
        out.append(("/cam", "sensor_msgs/msg/CompressedImage", round(t * 1e9) + 1, msg))
    return sorted(out, key=lambda m: m[2])


def test_a_joint_stream_without_positions_is_read_from_its_filled_array(tmp_path):
    from vla0_data.config.pipeline import VectorSpec
    from vla0_data.errors import Vla0Error
    from vla0_data.sources.suggest import suggest_spec
    from vla0_data.testing.recordings import write_ros2_messages

    bag = write_ros2_messages(tmp_path / "bag", _velocities_only)
    suggestion = suggest_spec(bag)
    assert suggestion.spec.state.field == "velocity"
    assert any(
        "/joint_states: its messages carry no positions; field = 'velocity'" in n for n in suggestion.notes
    )
    (ep,) = open_recording(bag).episodes(suggestion.spec)
    assert ep.states()[:, 0].max() > 0 and (ep.states()[:, 1] <= 0).all()
    spec = PipelineSpec(fps=10.0, state=VectorSpec("/joint_states"))
    with pytest.raises(
        Vla0Error, match=r"2 joint names but 0 position values \(its velocity has 2: set field = 'velocity'\)"
    ):
        open_recording(bag).episodes(spec)
