"""Episodes read from recordings written by the real writers (rosbags, mcap, PyAV/libx264)."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, EpisodeSpec, PipelineSpec, VectorSpec
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import (
    START_NS,
    SynthConfig,
    camera_index,
    joint_positions,
    make_timeline,
    write_foxglove_mcap,
    write_ros1_bag,
    write_ros2_bag,
)

CFG = SynthConfig(duration_s=2.0, image_size=(160, 120))
ROS_SPEC = PipelineSpec(
    fps=10.0,
    cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=70)),),
    state=VectorSpec("/follower/joint_states", joints=CFG.joints, align=AlignSpec("hold", max_age_ms=20)),
    action=ActionSpec(
        "topic", VectorSpec("/leader/joint_states", joints=CFG.joints, align=AlignSpec("hold", max_age_ms=20))
    ),
)
FOX_SPEC = PipelineSpec(
    fps=10.0,
    cameras=(CameraSpec("front", "/camera/front", AlignSpec("hold", max_age_ms=70)),),
    state=VectorSpec("/joints", kind="fields", paths=("positions",), align=AlignSpec("hold", max_age_ms=20)),
    action=ActionSpec("next_state"),
)

WRITERS = {
    "ros2-mcap": (lambda p, c: write_ros2_bag(p, c, "mcap"), ROS_SPEC, ""),
    "ros2-sqlite3": (lambda p, c: write_ros2_bag(p, c, "sqlite3"), ROS_SPEC, ""),
    "ros1": (lambda p, c: write_ros1_bag(p.with_suffix(".bag"), c), ROS_SPEC, ".bag"),
    "foxglove-json": (lambda p, c: write_foxglove_mcap(p.with_suffix(".mcap"), c, "json"), FOX_SPEC, ".mcap"),
    "foxglove-protobuf": (
        lambda p, c: write_foxglove_mcap(p.with_suffix(".mcap"), c, "protobuf"),
        FOX_SPEC,
        ".mcap",
    ),
}


@pytest.fixture(scope="session")
def recordings(tmp_path_factory):
    root = tmp_path_factory.mktemp("recordings")
    out = {}
    for name, (write, _, _suffix) in WRITERS.items():
        out[name] = write(root / name, CFG)
        assert out[name].exists()
    return out


def expected_hold(ticks, log_times, max_age_ns):
    """Index of the last message at or before each tick, or -1 when none is fresh enough."""
    out = []
    for t in ticks:
        past = np.flatnonzero(log_times <= t)
        out.append(int(past[-1]) if len(past) and t - log_times[past[-1]] <= max_age_ns else -1)
    return out


@pytest.mark.parametrize("name", list(WRITERS))
def test_frames_are_aligned_hold_last(recordings, name):
    spec = WRITERS[name][1]
    rec = open_recording(recordings[name])
    (ep,) = rec.episodes(spec, decode_size=(64, 64))
    frames = list(ep.frames())
    assert len(frames) == ep.n_frames >= 15
    tl = make_timeline(CFG)
    ticks = np.array([f.timestamp_ns for f in frames])
    assert (np.diff(ticks) >= 99_999_999).all()  # 10 Hz timeline (gaps only where frames dropped)
    cam = expected_hold(ticks, tl.cam_log, 70_000_000)
    joint = expected_hold(ticks, tl.joint_log, 20_000_000)
    q = joint_positions(tl.joint_t, len(CFG.joints), CFG.seed)
    for f, ci, ji in zip(frames, cam, joint, strict=True):
        assert ci >= 0 and ji >= 0
        assert camera_index(f.images["front"]) == ci, "the image is the last one captured before the tick"
        assert f.images["front"].shape[:2] == (120, 160)
        assert np.allclose(f.state, q[ji])
    if spec.action.source == "topic":  # the leader runs command_lead_s ahead
        lead = joint_positions(tl.joint_t + CFG.command_lead_s, len(CFG.joints), CFG.seed)
        assert all(np.allclose(f.action, lead[j]) for f, j in zip(frames, joint, strict=True))
    else:  # next_state: the state at the next tick
        assert all(np.allclose(a.action, b.state) for a, b in itertools.pairwise(frames))
    assert ep.state_names == CFG.joints or len(ep.state_names) == len(CFG.joints)


@pytest.mark.parametrize("name", ["ros2-mcap", "ros1", "foxglove-protobuf"])
def test_frame_ranges_read_exactly_their_frames(recordings, name):
    (ep,) = open_recording(recordings[name]).episodes(WRITERS[name][1], decode_size=(64, 64))
    planned = ep.drops.to_dict()
    whole = list(ep.frames())
    ranges = ep.frame_ranges(7)
    assert ranges[0][0] == 0 and ranges[-1][1] == ep.n_frames and len(ranges) == -(-ep.n_frames // 7)
    assert all(a < b and b - a <= 7 for a, b in ranges)
    assert all(b == c for (_, b), (c, _) in itertools.pairwise(ranges))
    pieces = [f for a, b in ranges for f in ep.frames(a, b)]
    assert [f.index for f in pieces] == [f.index for f in whole]
    for f, g in zip(pieces, whole, strict=True):
        assert f.timestamp_ns == g.timestamp_ns and np.array_equal(f.state, g.state)
        assert np.array_equal(f.images["front"], g.images["front"])
    assert ep.drops.to_dict() == planned  # reading dropped nothing, in one go or in ranges


def test_a_video_episode_is_one_range(tmp_path):
    cfg = replace(CFG, image_encoding="h264")
    (ep,) = open_recording(write_foxglove_mcap(tmp_path / "video.mcap", cfg)).episodes(FOX_SPEC)
    assert ep.frame_ranges(7) == [(0, ep.n_frames)]  # decoding must start at the stream's start


def test_header_timeline_uses_capture_stamps(recordings):
    rec = open_recording(recordings["ros2-mcap"])
    (ep,) = rec.episodes(replace(ROS_SPEC, timeline="header"))
    frames = list(ep.frames())
    tl = make_timeline(CFG)
    cap = START_NS + np.round(tl.cam_t * 1e9).astype(np.int64)
    for f, ci in zip(frames, expected_hold([f.timestamp_ns for f in frames], cap, 70_000_000), strict=True):
        assert camera_index(f.images["front"]) == ci


def test_nearest_and_interp_policies(recordings):
    spec = replace(
        ROS_SPEC,
        cameras=(
            CameraSpec("front", "/camera/front/image/compressed", AlignSpec("nearest", tolerance_ms=20)),
        ),
        state=replace(ROS_SPEC.state, align=AlignSpec("interp", max_gap_ms=20)),
    )
    (ep,) = open_recording(recordings["ros1"]).episodes(spec)
    frames = list(ep.frames())
    tl = make_timeline(CFG)
    for f in frames:
        want = int(np.argmin(np.abs(tl.cam_log - f.timestamp_ns)))
        assert camera_index(f.images["front"]) == want
        j = np.searchsorted(tl.joint_log, f.timestamp_ns, side="right") - 1
        q = joint_positions(tl.joint_t[j : j + 2], len(CFG.joints), CFG.seed)
        w = (f.timestamp_ns - tl.joint_log[j]) / (tl.joint_log[j + 1] - tl.joint_log[j])
        assert np.allclose(f.state, q[0] * (1 - w) + q[1] * w)


def test_delta_action_and_stale_drops_are_counted(recordings):
    spec = replace(ROS_SPEC, action=ActionSpec("delta"), fps=30.0)
    (ep,) = open_recording(recordings["ros2-sqlite3"]).episodes(spec)
    s = ep.states()
    assert np.allclose(ep.actions()[:-1], s[1:] - s[:-1]) or ep.drops.total > 0
    assert ep.action_names[0] == "d_shoulder_pan"
    strict_cam = replace(
        spec,
        cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=5)),),
    )
    (ep2,) = open_recording(recordings["ros2-sqlite3"]).episodes(strict_cam)
    d = ep2.drops.to_dict()
    assert d["camera:front"]["stale"] > 0 and ep2.n_frames + ep2.drops.total >= ep.n_frames


def test_two_cameras_on_one_recording(tmp_path):
    cfg = replace(CFG, cameras=("front", "wrist"))
    path = write_ros2_bag(tmp_path / "two", cfg)
    spec = replace(
        ROS_SPEC,
        cameras=(
            *ROS_SPEC.cameras,
            CameraSpec("wrist", "/camera/wrist/image/compressed", AlignSpec(max_age_ms=70)),
        ),
    )
    (ep,) = open_recording(path).episodes(spec)
    frames = list(ep.frames())
    assert frames and all(set(f.images) == {"front", "wrist"} for f in frames)
    assert all(abs(camera_index(f.images["front"]) - camera_index(f.images["wrist"])) <= 1 for f in frames)


@pytest.mark.parametrize(
    "encoding",
    [
        "rgb8",
        "bgr8",
        "rgba8",
        "mono8",
        "mono16",
        "rgb16",
        "bayer_rggb8",
        "bayer_gbrg16",
        "yuv422",
        "yuv422_yuy2",
        "nv21",
    ],
)
def test_raw_image_topics(tmp_path, encoding):
    cfg = replace(CFG, image_encoding=encoding, duration_s=1.0)
    path = write_ros2_bag(tmp_path / encoding, cfg)
    spec = replace(
        ROS_SPEC, cameras=(CameraSpec("front", "/camera/front/image_raw", AlignSpec(max_age_ms=70)),)
    )
    frames = list(open_recording(path).episodes(spec)[0].frames())
    tl = make_timeline(cfg)
    want = expected_hold([f.timestamp_ns for f in frames], tl.cam_log, 70_000_000)
    assert [camera_index(f.images["front"]) for f in frames] == want


def test_h264_compressed_video(tmp_path):
    cfg = replace(CFG, image_encoding="h264")
    path = write_foxglove_mcap(tmp_path / "video.mcap", cfg)
    frames = list(open_recording(path).episodes(FOX_SPEC)[0].frames())
    tl = make_timeline(cfg)
    want = expected_hold([f.timestamp_ns for f in frames], tl.cam_log, 70_000_000)
    assert [camera_index(f.images["front"]) for f in frames] == want


@pytest.mark.parametrize("split", ["gap", "marker"])
def test_long_recording_splits_into_episodes(tmp_path, split):
    cfg = replace(CFG, episodes=3, duration_s=1.5)
    path = write_ros2_bag(tmp_path / "long", cfg)
    spec = replace(ROS_SPEC, episodes=EpisodeSpec(split=split, gap_s=1.0, marker_topic="/episode_start"))
    eps = open_recording(path).episodes(spec)
    assert len(eps) == 3
    tl = make_timeline(cfg)
    for ep, start in zip(eps, tl.episode_starts, strict=True):
        frames = list(ep.frames())
        t = np.array([f.timestamp_ns for f in frames])
        assert len(frames) >= 13
        assert (t >= START_NS + (start - 0.02) * 1e9).all() and (t <= START_NS + (start + 1.6) * 1e9).all()


def test_custom_message_from_msg_file(tmp_path):
    import sqlite3

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    definition = "float64[] fingers\nstring mode\n"
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(definition, "my_grip/msg/Grip"))
    bag = tmp_path / "grip"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/grip", "my_grip/msg/Grip", typestore=ts)
        for i in range(20):
            m = ts.types["my_grip/msg/Grip"](fingers=np.array([i * 0.1, 1.0]), mode="pinch")
            w.write(c, START_NS + i * 50_000_000, ts.serialize_cdr(m, "my_grip/msg/Grip"))
    con = sqlite3.connect(next(bag.glob("*.db3")))
    con.execute("delete from message_definitions")  # like older bags: no type definitions stored
    con.commit()
    con.close()
    spec = PipelineSpec(fps=20.0, state=VectorSpec("/grip", kind="fields", paths=("fingers",)))
    with pytest.raises(Vla0Error, match=r"add its \.msg file to msg_files"):
        open_recording(bag).episodes(spec)
    msg = tmp_path / "defs" / "my_grip" / "msg" / "Grip.msg"
    msg.parent.mkdir(parents=True)
    msg.write_text(definition)
    (ep,) = open_recording(bag, msg_files=[str(msg)]).episodes(spec)
    assert np.allclose(ep.states()[:, 0], np.arange(ep.n_frames) * 0.1)


def test_shipped_pipelines_read_matching_recordings(recordings):
    (ep,) = open_recording(recordings["ros2-mcap"]).episodes(
        PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml")
    )
    assert ep.n_frames > 40 and ep.task
    (ep,) = open_recording(recordings["foxglove-json"]).episodes(
        PipelineSpec.load(ROOT / "pipelines/foxglove_mcap.toml")
    )
    assert ep.state_names[0] == "shoulder_pan" and len(list(ep.frames())) == ep.n_frames


def test_frames_stream_lazily(recordings):
    """The generator yields the first frame before the camera topic is read to its end."""
    (ep,) = open_recording(recordings["ros2-mcap"]).episodes(ROS_SPEC)
    it = ep.frames()
    first = next(it)
    assert first.index == 0 and first.images
    assert sum(1 for _ in it) == ep.n_frames - 1


@pytest.mark.parametrize(
    ("encoding", "image"),
    [
        ("json", "rgb8"),
        ("protobuf", "bgr8"),
        ("protobuf", "mono8"),
        ("json", "uyvy"),
        ("protobuf", "bayer_bggr8"),
    ],
)
def test_foxglove_raw_images(tmp_path, encoding, image):
    cfg = replace(CFG, image_encoding=image, duration_s=1.0)
    path = write_foxglove_mcap(tmp_path / "raw.mcap", cfg, encoding)
    frames = list(open_recording(path).episodes(FOX_SPEC)[0].frames())
    tl = make_timeline(cfg)
    want = expected_hold([f.timestamp_ns for f in frames], tl.cam_log, 70_000_000)
    assert frames and [camera_index(f.images["front"]) for f in frames] == want


def test_a_reopened_recording_is_kept_while_its_file_is_unchanged(tmp_path):
    """Each part's task reopens its file; a worker keeps the last one, until the file changes."""
    import shutil

    from vla0_data.sources.reopen import reopen_recording

    bag = write_ros2_bag(tmp_path / "bag", replace(CFG, duration_s=1.0))
    first = reopen_recording(str(bag), "rosbag", ())
    assert reopen_recording(str(bag), "rosbag", ()) is first
    assert reopen_recording(str(bag), "auto", ()) is not first  # other arguments: opened anew
    longer = write_ros2_bag(tmp_path / "longer", replace(CFG, duration_s=2.0))
    shutil.rmtree(bag)
    shutil.copytree(longer, bag)  # the same path, rewritten
    again = reopen_recording(str(bag), "rosbag", ())
    assert again is not first
    topics = again.backend.topics()
    assert topics["/follower/joint_states"].count > first.backend.topics()["/follower/joint_states"].count


def test_the_ros2_humble_type_store_is_built_only_for_a_bag_without_definitions(tmp_path):
    """Most bags carry their message definitions; rosbag2's sqlite3 storage before Iron does not,
    and only such a bag pays for the default store (a tenth of a second to import)."""
    import sqlite3
    import sys

    from tests import procs

    with_defs = write_ros2_bag(tmp_path / "with", replace(CFG, duration_s=1.0), storage="sqlite3")
    without = write_ros2_bag(tmp_path / "without", replace(CFG, duration_s=1.0), storage="sqlite3")
    (db,) = without.glob("*.db3")
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")  # as a Humble recorder leaves it
    ROS_SPEC.save(tmp_path / "spec.toml")
    code = (
        "import sys\n"
        "from vla0_data.config.pipeline import PipelineSpec\n"
        "from vla0_data.sources import open_recording\n"
        "(ep,) = open_recording(sys.argv[1]).episodes(PipelineSpec.load(sys.argv[2]))\n"
        "print(ep.n_frames, 'rosbags.typesys.stores.ros2_humble' in sys.modules)\n"
    )
    runs = [
        procs.run(
            [sys.executable, "-c", code, str(p), str(tmp_path / "spec.toml")],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
        for p in (with_defs, without)
    ]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    (n_with, humble_with), (n_without, humble_without) = (r.stdout.split() for r in runs)
    assert (humble_with, humble_without) == ("False", "True")
    assert n_with == n_without and int(n_with) > 0  # read the same, from the default store's types
