"""Bad recordings: a clear, named error or a counted drop, never a traceback or a silent skip."""

from dataclasses import replace

import numpy as np
import pytest

from tests.sources.test_sources import ROS_SPEC
from vla0_data import Vla0Error
from vla0_data.config.pipeline import AlignSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import (
    SynthConfig,
    camera_index,
    make_timeline,
    write_foxglove_mcap,
    write_ros1_bag,
    write_ros2_bag,
)

CFG = SynthConfig(duration_s=1.5, image_size=(96, 72))


def read_all(path, spec=ROS_SPEC):
    eps = open_recording(path).episodes(spec)
    return eps, [list(e.frames()) for e in eps]


def truncate(src, dst, fraction):
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


@pytest.mark.parametrize("fraction", [0.05, 0.5, 0.97])
def test_truncated_ros1_bag(tmp_path, fraction):
    bag = truncate(write_ros1_bag(tmp_path / "ok.bag", CFG), tmp_path / "cut.bag", fraction)
    with pytest.raises(Vla0Error, match=r"cut\.bag"):
        read_all(bag)


@pytest.mark.parametrize("fraction", [0.05, 0.5, 0.97])
def test_truncated_mcap(tmp_path, fraction):
    mcap = truncate(write_foxglove_mcap(tmp_path / "ok.mcap", CFG), tmp_path / "cut.mcap", fraction)
    spec = PipelineSpec(
        fps=10.0,
        cameras=(CameraSpec("front", "/camera/front"),),
        state=VectorSpec("/joints", kind="fields", paths=("positions",)),
    )
    try:
        _, frames = read_all(mcap, spec)
    except Vla0Error as e:
        assert "cut.mcap" in str(e)
        return
    # A reader that recovers what precedes the cut must not invent frames.
    assert 0 < sum(map(len, frames)) < 16


@pytest.mark.parametrize(
    "kind", ["ros2-folder", "ros2-file", "foxglove-zstd", "foxglove-lz4", "foxglove-none"]
)
def test_a_recording_killed_mid_file_is_read_up_to_the_cut(tmp_path, kind):
    """A recorder killed before it closed its MCAP (no summary, no footer, the last chunk cut, and
    for rosbag2 no metadata.yaml): what precedes the cut is read, from a repaired copy that is
    gone from the disk once opened, and its frames are the whole recording's first ones."""
    import glob
    import tempfile

    from vla0_data.errors import Vla0Warning

    cfg = replace(CFG, duration_s=8.0, image_size=(160, 120))
    if kind.startswith("foxglove"):  # the cut falls inside a chunk of each compression
        whole = write_foxglove_mcap(tmp_path / "whole.mcap", cfg, compression=kind.split("-")[1])
        spec = PipelineSpec(
            fps=10.0,
            cameras=(CameraSpec("front", "/camera/front"),),
            state=VectorSpec("/joints", kind="fields", paths=("positions",)),
        )
        killed, store = tmp_path / "killed.mcap", tmp_path / "killed.mcap"
        killed.write_bytes(whole.read_bytes())
    else:
        whole, spec = write_ros2_bag(tmp_path / "whole", cfg), ROS_SPEC
        killed = tmp_path / "killed"
        killed.mkdir()
        store = killed / next(whole.glob("*.mcap")).name
        store.write_bytes(next(whole.glob("*.mcap")).read_bytes())
        if kind == "ros2-file":
            killed = store
    store.write_bytes(store.read_bytes()[: store.stat().st_size * 6 // 10])
    before = set(glob.glob(f"{tempfile.gettempdir()}/vla0-repaired-*"))
    with pytest.warns(Vla0Warning, match=rf"{store.name}: cut short .* from a repaired copy"):
        (ep,), (frames,) = read_all(killed, spec)
    assert set(glob.glob(f"{tempfile.gettempdir()}/vla0-repaired-*")) == before
    (intact,), (intact_frames,) = read_all(whole, spec)
    k = ep.n_frames
    assert 0.3 * intact.n_frames < k < intact.n_frames and len(frames) == k
    assert np.array_equal(ep.ticks(), intact.ticks()[:k])
    assert np.array_equal(ep.states(), intact.states()[:k]) and np.array_equal(
        ep.actions(), intact.actions()[:k]
    )
    assert [camera_index(f.images["front"]) for f in frames] == [
        camera_index(f.images["front"]) for f in intact_frames[:k]
    ]
    assert ep.drops.to_dict().get("camera:front", {}).get("decode_error", 0) == 0


def test_truncated_ros2_bag_storage(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", CFG)
    store = next(bag.glob("*.mcap"))
    store.write_bytes(store.read_bytes()[: store.stat().st_size // 2])
    # rosbag2 writes metadata.yaml once every file is closed: a file it lists as whole was cut later
    with pytest.raises(Vla0Error, match=rf"{store.name} is cut short .* metadata\.yaml lists it as whole"):
        read_all(bag)


def test_corrupt_images_are_dropped_and_counted(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, faults=("corrupt_image:4",)))
    eps, frames = read_all(bag)
    (ep,), (fr,) = eps, frames
    bad = ep.drops.to_dict()["camera:front"]["decode_error"]
    assert bad > 0 and len(fr) + bad == ep.n_frames
    assert all(camera_index(f.images["front"]) % 4 != 3 for f in fr)  # no frame from a broken image


def test_an_undecodable_camera_says_why_once(tmp_path):
    """Every image of the camera fails alike: the count says how many frames were dropped, and one
    warning says why, naming the recording, the camera and its topic."""
    from vla0_data.errors import Vla0Warning

    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, faults=("corrupt_image:1",)))
    with pytest.warns(Vla0Warning) as told:
        (ep,), (fr,) = read_all(bag)
    said = [str(w.message) for w in told if "decode_error" in str(w.message)]
    assert fr == [] and ep.drops.to_dict()["camera:front"]["decode_error"] == ep.n_frames
    assert len(said) == 1
    assert str(bag) in said[0] and "camera 'front'" in said[0] and "/camera/front" in said[0]
    assert "corrupt or unsupported compressed image" in said[0]


def test_nan_joint_messages_are_dropped_and_counted(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, faults=("nan_joint:5",)))
    (ep,), _ = read_all(bag)
    n_joint = len(make_timeline(CFG).joint_t)
    assert ep.drops.to_dict()["state"]["non_finite_message"] == n_joint // 5
    assert np.isfinite(ep.states()).all()


def test_backwards_header_stamps_are_sorted_and_reported(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, faults=("backwards_stamp:9",)))
    (ep,), (frames,) = read_all(bag, replace(ROS_SPEC, timeline="header"))
    assert ep.reordered["state"] > 0 and frames
    assert all(np.diff([f.timestamp_ns for f in frames]) > 0)


def test_missing_topic_lists_what_exists(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", CFG)
    spec = replace(ROS_SPEC, state=VectorSpec("/joint_states"))
    with pytest.raises(
        Vla0Error,
        match=r"topic\(s\) /joint_states not in the recording; it has: "
        r".*/follower/joint_states \(sensor_msgs/msg/JointState\)",
    ):
        read_all(bag, spec)


def test_camera_topic_that_is_not_an_image(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", CFG)
    spec = replace(ROS_SPEC, cameras=(CameraSpec("front", "/leader/joint_states"),))
    with pytest.raises(
        Vla0Error,
        match="camera topic '/leader/joint_states' has type sensor_msgs/msg/JointState, not an image type",
    ):
        read_all(bag, spec)


def test_empty_and_absent_paths(tmp_path):
    empty_dir = tmp_path / "nothing"
    empty_dir.mkdir()
    with pytest.raises(Vla0Error, match="not a LeRobot dataset"):
        open_recording(empty_dir)
    with pytest.raises(Vla0Error, match="no such file"):
        open_recording(tmp_path / "absent.bag")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(Vla0Error, match=r"unknown recording type \.txt"):
        open_recording(tmp_path / "x.txt")


def test_all_frames_stale_is_an_error_with_the_counts(tmp_path):
    bag = write_ros2_bag(tmp_path / "bag", CFG)
    spec = replace(
        ROS_SPEC,
        cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=0.001)),),
    )
    with pytest.raises(
        Vla0Error, match=r"no episode has a usable frame; dropped: .*'camera:front': \{'stale'"
    ):
        read_all(bag, spec)


def test_wrong_joint_count_in_a_later_message(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/js", "sensor_msgs/msg/JointState", typestore=ts)
        for i in range(10):
            n = 3 if i < 5 else 2
            h = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=i), frame_id=""
            )
            m = T["sensor_msgs/msg/JointState"](
                header=h, name=[], position=np.ones(n), velocity=np.zeros(0), effort=np.zeros(0)
            )
            w.write(c, 10**9 + i * 10**7, ts.serialize_cdr(m, "sensor_msgs/msg/JointState"))
    with pytest.raises(Vla0Error, match="topic '/js': message has 2 position values, the first had 3"):
        read_all(bag, PipelineSpec(fps=100.0, state=VectorSpec("/js")))


def test_a_decompression_bomb_among_good_frames_is_dropped_and_counted(tmp_path):
    """Images whose header claims 60000x60000 pixels: each one frame dropped (decode_error), in
    reading, convert and export alike, exactly as truncated images are."""
    from vla0_data.convert.run import convert
    from vla0_data.export import ExportOptions, export

    bomb = write_ros2_bag(tmp_path / "bomb", replace(CFG, faults=("bomb_image:4",)))
    cut = write_ros2_bag(tmp_path / "cut", replace(CFG, faults=("corrupt_image:4",)))
    (ep,), (fr,) = read_all(bomb)
    bad = ep.drops.to_dict()["camera:front"]["decode_error"]
    assert bad > 0 and len(fr) + bad == ep.n_frames
    assert all(camera_index(f.images["front"]) % 4 != 3 for f in fr)
    assert read_all(cut)[0][0].drops.to_dict() == ep.drops.to_dict()  # counted as a cut image is

    spec = ROS_SPEC.with_overrides(task="pick")
    manifest = convert([bomb], spec, tmp_path / "shards", workers=1).manifest
    assert manifest.counts.dropped["camera:front"]["decode_error"] == bad
    exported = export([bomb], spec, tmp_path / "ds", ExportOptions(video="libx264"), workers=1)
    assert exported.dropped["camera:front"]["decode_error"] == bad


@pytest.mark.parametrize(
    ("encoder", "size", "problem"),
    [
        ("libsvtav1", (16, 8800), "more than 16384x8704"),
        ("libx264", (97, 72), "odd"),
        ("mpeg4", (8200, 16), "more than 8191x8191"),
    ],
)
def test_export_refuses_image_sizes_the_encoder_cannot_take(tmp_path, encoder, size, problem):
    from vla0_data.export import ExportOptions, export

    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, duration_s=0.5, image_size=size))
    with pytest.raises(Vla0Error) as e:
        export([bag], ROS_SPEC, tmp_path / "ds", ExportOptions(video=encoder), workers=1)
    msg = str(e.value)
    assert "camera 'front'" in msg and problem in msg and encoder in msg and "\n" not in msg, msg
    with pytest.raises(
        Vla0Error, match=r"--image-size: images of 20000x64 are more than 16384x8704 for the libsvtav1"
    ):
        export([bag], ROS_SPEC, tmp_path / "ds2", ExportOptions(video="libsvtav1", image_size=(20000, 64)))
    assert not (tmp_path / "ds2").exists()  # refused before anything was written
