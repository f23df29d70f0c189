"""JointState streams decoded column-wise against the same streams decoded message by message."""

from dataclasses import replace

import numpy as np
import pytest

from vla0_data.config.pipeline import ActionSpec, PipelineSpec, VectorSpec
from vla0_data.sources import fastcdr, open_recording
from vla0_data.sources.messages import planning
from vla0_data.sources.rosbags_backend import RosbagsBackend
from vla0_data.testing.recordings import START_NS, write_ros1_messages, write_ros2_messages

JOINTS = ("a", "b", "c")
COLUMNS = RosbagsBackend.joint_state_columns


def _irregular(ts, ros1: bool, n: int = 900):
    """200 Hz follower and leader streams with what real bags do now and then: the joint order
    changes, the frame id changes length, velocities appear, a value is NaN."""
    T = ts.types
    rng = np.random.default_rng(1)
    for i in range(n):
        ns = START_NS + i * 5_000_000
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9 + 7)
        for topic in ("/follower/joint_states", "/leader/joint_states"):
            names = list(JOINTS)
            pos = rng.normal(size=3)
            if topic == "/leader/joint_states" and 300 <= i < 400:
                names, pos = names[::-1], pos[::-1]  # same values, other order
            frame = "base_link" if 500 <= i < 520 else "base"
            vel = rng.normal(size=3) if 600 <= i < 650 else np.zeros(0)
            if i == 800:  # in a batch of one layout
                pos = pos.copy()
                pos[1] = np.nan
            h = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **({"seq": i} if ros1 else {}))
            pos = np.ascontiguousarray(pos, float)
            msg = T["sensor_msgs/msg/JointState"](
                header=h, name=names, position=pos, velocity=vel, effort=np.zeros(0)
            )
            yield topic, "sensor_msgs/msg/JointState", ns + 1000, msg


SPEC = PipelineSpec(
    fps=20.0,
    state=VectorSpec("/follower/joint_states", joints=JOINTS),
    action=ActionSpec("topic", VectorSpec("/leader/joint_states", joints=("c", "a"))),
)


@pytest.fixture(scope="module", params=["ros2", "ros1"])
def bag(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(request.param)
    if request.param == "ros2":
        return write_ros2_messages(root / "bag", lambda ts: _irregular(ts, False))
    return write_ros1_messages(root / "bag.bag", lambda ts: _irregular(ts, True))


def _episodes(path, spec, columns: bool, monkeypatch):
    used = []

    def spy(self, topic, raws):
        out = COLUMNS(self, topic, raws) if columns else None
        used.append(out is not None)
        return out

    monkeypatch.setattr(RosbagsBackend, "joint_state_columns", spy)
    monkeypatch.setattr(planning, "JOINT_BATCH", 128)  # several batches, some of them irregular
    (ep,) = open_recording(path).episodes(spec)
    return ep, used


@pytest.mark.parametrize("timeline", ["log", "header"])
def test_columns_and_messages_give_the_same_episode(bag, timeline, monkeypatch):
    spec = replace(SPEC, timeline=timeline)
    a, used = _episodes(bag, spec, True, monkeypatch)
    b, _ = _episodes(bag, spec, False, monkeypatch)
    assert any(used) and not all(used)  # both paths ran: regular batches and irregular ones
    assert np.array_equal(a.states(), b.states()) and np.array_equal(a.actions(), b.actions())
    assert np.array_equal(a.ticks(), b.ticks()) and a.n_frames == b.n_frames >= 85
    assert a.drops.to_dict() == b.drops.to_dict()
    assert a.drops.to_dict()["state"]["non_finite_message"] == 1
    assert a.state_names == JOINTS and a.action_names == ("c", "a")


def test_column_decoding_matches_the_message_decoder(bag):
    backend = open_recording(bag).backend
    raws = [raw for _, _, raw in backend.iter_raw(["/follower/joint_states"])]
    conn = raws[0][0]
    decode = fastcdr.joint_state_ros1 if str(bag).endswith(".bag") else fastcdr.joint_state_cdr
    regular = [d for _, d in raws[:500]]
    cols = backend.joint_state_columns("/follower/joint_states", [(conn, d) for d in regular])
    assert cols is not None and cols.name == list(JOINTS) and cols.frame_id == "base"
    views = [decode(d) for d in regular]
    assert np.array_equal(cols.position, np.stack([v.position for v in views]))
    stamps = [v.header.stamp.sec * 10**9 + v.header.stamp.nanosec for v in views]
    assert cols.stamp_ns.tolist() == stamps
    assert cols.velocity.shape == (500, 0)
    # A frame id of another length, or velocities in some messages: not one layout.
    assert (
        backend.joint_state_columns("/follower/joint_states", [(conn, d) for _, d in raws[490:510]]) is None
    )
    assert (
        backend.joint_state_columns("/follower/joint_states", [(conn, d) for _, d in raws[590:610]]) is None
    )


@pytest.mark.parametrize("columns", [True, False])
def test_a_spec_without_joints_finds_the_first_messages_joints_by_name(bag, columns, monkeypatch):
    """The leader lists its joints in reverse for a while: a spec that names no joints reads them
    as one that names the first message's, not by their place in each message."""
    unnamed = replace(
        SPEC,
        state=replace(SPEC.state, joints=()),
        action=ActionSpec("topic", VectorSpec("/leader/joint_states")),
    )
    named = replace(SPEC, action=ActionSpec("topic", VectorSpec("/leader/joint_states", joints=JOINTS)))
    a, _ = _episodes(bag, unnamed, columns, monkeypatch)
    b, _ = _episodes(bag, named, columns, monkeypatch)
    assert a.action_names == a.state_names == JOINTS
    assert np.array_equal(a.actions(), b.actions()) and np.array_equal(a.states(), b.states())
