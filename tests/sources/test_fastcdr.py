import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from vla0_data.sources.fastcdr import joint_state_cdr, joint_state_ros1

names = st.lists(st.text(alphabet="abcdefgh_xyz0123456789", min_size=0, max_size=13), max_size=9)
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
# Each fast decoder beside the rosbags serializer whose bytes it reads.
BOTH = ((Stores.ROS2_HUMBLE, "serialize_cdr"), (Stores.ROS1_NOETIC, "serialize_ros1"))


def _serialized(store, serialize: str, msgtype: str, stamp: tuple[int, int, str], **fields) -> bytes:
    """A message of ``msgtype`` with a header (sec, nanosec, frame), as rosbags writes it for ``store``."""
    sec, nsec, frame = stamp
    ts = get_typestore(store)
    T = ts.types
    kw = {"seq": 7} if store == Stores.ROS1_NOETIC else {}
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame, **kw
    )
    return getattr(ts, serialize)(T[msgtype](header=header, **fields), msgtype)


@given(
    frame=st.text(alphabet="abcxyz_/", max_size=11),
    joint_names=names,
    pos=st.lists(floats, max_size=9),
    vel=st.lists(floats, max_size=3),
    eff=st.lists(floats, max_size=5),
    sec=st.integers(0, 2**31 - 1),
    nsec=st.integers(0, 999_999_999),
)
def test_fast_joint_state_matches_rosbags(frame, joint_names, pos, vel, eff, sec, nsec):
    for (store, serialize), fast in zip(BOTH, (joint_state_cdr, joint_state_ros1), strict=True):
        arrays = dict(zip(("position", "velocity", "effort"), map(np.float64, (pos, vel, eff)), strict=True))
        raw = _serialized(
            store, serialize, "sensor_msgs/msg/JointState", (sec, nsec, frame), name=joint_names, **arrays
        )
        view = fast(raw)
        assert view is not None
        assert view.name == joint_names and view.header.frame_id == frame
        assert (view.header.stamp.sec, view.header.stamp.nanosec) == (sec, nsec)
        for a, b in ((view.position, pos), (view.velocity, vel), (view.effort, eff)):
            assert np.array_equal(a, np.array(b, dtype=np.float64))


@given(
    frame=st.text(alphabet="abc_/", max_size=9),
    fmt=st.sampled_from(["jpeg", "png", "rgb8; jpeg compressed bgr8", ""]),
    data=st.binary(max_size=64),
    sec=st.integers(0, 2**31 - 1),
)
def test_fast_compressed_image_matches_rosbags(frame, fmt, data, sec):
    from vla0_data.sources.fastcdr import compressed_image_cdr, compressed_image_ros1

    for (store, serialize), fast in zip(BOTH, (compressed_image_cdr, compressed_image_ros1), strict=True):
        image = dict(format=fmt, data=np.frombuffer(data, np.uint8))
        raw = _serialized(store, serialize, "sensor_msgs/msg/CompressedImage", (sec, 5, frame), **image)
        view = fast(raw)
        assert view is not None and bytes(view.data) == data and view.format == fmt
        assert view.header.frame_id == frame and view.header.stamp.sec == sec


def test_fast_joint_state_rejects_garbage():
    assert joint_state_cdr(b"\x00\x01\x00\x00" + b"\xff" * 30) is None
    assert joint_state_cdr(b"\x00\x00\x00\x00" + b"\x00" * 40) is None  # big-endian: not handled here
    assert joint_state_ros1(b"\x01\x02") is None
