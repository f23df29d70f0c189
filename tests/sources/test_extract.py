import math

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from vla0_data import Vla0Error
from vla0_data.sources.extract import detect_kind, make_extractor, numeric_leaves, quat_to_rpy, stamp_ns

T = get_typestore(Stores.ROS2_HUMBLE).types


def header(sec=1, nsec=5):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=""
    )


def joint_state(names, pos):
    return T["sensor_msgs/msg/JointState"](
        header=header(), name=names, position=np.array(pos, float), velocity=np.zeros(0), effort=np.zeros(0)
    )


def test_joint_state_by_name_follows_requested_order_per_message():
    first = joint_state(["a", "b", "c"], [1, 2, 3])
    fn, names = make_extractor("joint_state", first, "/js", joints=("c", "a"))
    assert names == ["c", "a"]
    assert fn(first).tolist() == [3, 1]
    assert fn(joint_state(["b", "a", "c"], [20, 10, 30])).tolist() == [30, 10]  # reordered message
    with pytest.raises(Vla0Error, match=r"joints \['z'\] not in the message; it has \['a', 'b', 'c'\]"):
        make_extractor("joint_state", first, "/js", joints=("z",))
    with pytest.raises(Vla0Error, match="lacks joint 'c'"):
        fn(joint_state(["a", "b"], [1, 2]))


def test_joint_state_without_names_goes_by_order():
    first = joint_state([], [1, 2])
    fn, names = make_extractor("joint_state", first, "/js")
    assert names == ["joint_0", "joint_1"] and fn(first).tolist() == [1, 2]
    with pytest.raises(Vla0Error, match="no joint names"):
        make_extractor("joint_state", first, "/js", joints=("a",))


def test_pose_rpy_and_quat_and_transform():
    s = math.sqrt(0.5)
    pose = T["geometry_msgs/msg/PoseStamped"](
        header=header(),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=s, w=s),
        ),
    )
    fn, names = make_extractor("pose", pose, "/p")
    assert names == ["x", "y", "z", "roll", "pitch", "yaw"]
    assert np.allclose(fn(pose), [1, 2, 3, 0, 0, math.pi / 2])
    fq, nq = make_extractor("pose", pose, "/p", rotation="quat")
    assert nq[-1] == "qw" and np.allclose(fq(pose), [1, 2, 3, 0, 0, s, s])
    tf = T["geometry_msgs/msg/TransformStamped"](
        header=header(),
        child_frame_id="ee",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=4.0, y=5.0, z=6.0),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    ft, _ = make_extractor("pose", tf, "/tf")
    assert np.allclose(ft(tf), [4, 5, 6, 0, 0, 0])
    assert np.allclose(quat_to_rpy(*[math.sin(0.25), 0, 0, math.cos(0.25)]), [0.5, 0, 0])


def test_twist_multiarray_fields_and_dicts():
    v3 = T["geometry_msgs/msg/Vector3"]
    tw = T["geometry_msgs/msg/TwistStamped"](
        header=header(),
        twist=T["geometry_msgs/msg/Twist"](linear=v3(x=1.0, y=2.0, z=3.0), angular=v3(x=4.0, y=5.0, z=6.0)),
    )
    fn, names = make_extractor("twist", tw, "/cmd")
    assert fn(tw).tolist() == [1, 2, 3, 4, 5, 6] and names[3] == "angular.x"
    arr = T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0), data=np.array([9.0, 8.0, 7.0])
    )
    fa, na = make_extractor("multiarray", arr, "/a", indices=(2, 0))
    assert fa(arr).tolist() == [7, 9] and na == ["data[2]", "data[0]"]
    js = {"timestamp": {"sec": 1, "nsec": 2}, "positions": [1, 2, 3], "grip": {"width": 0.5}}
    ff, nf = make_extractor("fields", js, "/j", paths=("positions[0:2]", "grip.width"))
    assert ff(js).tolist() == [1, 2, 0.5] and nf == ["positions[0:2][0]", "positions[0:2][1]", "grip.width"]
    with pytest.raises(
        Vla0Error, match=r"field 'nope' of path 'grip\.nope' does not exist; fields here: width"
    ):
        make_extractor("fields", js, "/j", paths=("grip.nope",))
    assert numeric_leaves(js) == ["grip.width", "positions"]  # JSON objects: in field-name order
    assert stamp_ns(js) == 1_000_000_002 and stamp_ns(tw) == 1_000_000_005


def test_detect_kind_is_strict_about_packages():
    assert detect_kind("sensor_msgs/msg/JointState") == "joint_state"
    assert detect_kind("geometry_msgs/msg/PoseStamped") == "pose"
    assert detect_kind("turtlesim/msg/Pose") is None
    assert detect_kind("geometry_msgs/msg/Twist") == "twist"
    assert detect_kind("std_msgs/msg/Float32MultiArray") == "multiarray"
    assert detect_kind("std_msgs/msg/String") is None
