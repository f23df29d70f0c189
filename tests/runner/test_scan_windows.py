"""A long recording's scan shared by several workers: the windows, joined, plan what one pass does."""

from array import array
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import SHARED_REAL
from tests.sources.test_sources import CFG, FOX_SPEC, ROS_SPEC, WRITERS
from vla0_data import Vla0Error
from vla0_data.config.pipeline import EpisodeSpec, PipelineSpec, VectorSpec
from vla0_data.convert import run as convert_run
from vla0_data.convert.run import convert
from vla0_data.runner import scan
from vla0_data.runner.scan import (
    WindowTask,
    scan_source,
    scan_window,
    scan_windows,
    window_bounds,
    windows_for,
)
from vla0_data.sources.messages.planning import Streams, _Numeric, merge_streams
from vla0_data.sources.model import Drops
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

VARIANTS = {
    "file": (CFG, {}),
    "gaps": (replace(CFG, episodes=3, episode_gap_s=1.0), {"episodes": EpisodeSpec(split="gap", gap_s=0.5)}),
    "header": (replace(CFG, faults=("backwards_stamp:9",)), {"timeline": "header"}),
    "faults": (replace(CFG, faults=("nan_joint:13", "corrupt_image:7")), {}),
}


def _same_plans(a, b):
    assert [info for info, _ in a] == [info for info, _ in b]
    for (_, x), (_, y) in zip(a, b, strict=True):
        assert x.drops.to_dict() == y.drops.to_dict() and x.reordered == y.reordered
        for field in x.plan.__dataclass_fields__:
            u, v = getattr(x.plan, field), getattr(y.plan, field)
            if isinstance(u, np.ndarray) or u is None:
                assert (u is None and v is None) or np.array_equal(u, v), field
            elif field == "cam_ordinals":
                assert u.keys() == v.keys() and all(np.array_equal(u[k], v[k]) for k in u), field
            elif field == "cam_log":
                assert u.keys() == v.keys()
                assert all(np.array_equal(p, q) for k in u for p, q in zip(u[k], v[k], strict=True)), field
            else:
                assert u == v, field


def _windowed(path, spec, fmt, n):
    return scan_windows(
        str(path), spec, [scan_window(WindowTask(str(path), spec, fmt, k, n)) for k in range(n)]
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("windows")
    return {
        (writer, variant): WRITERS[writer][0](root / f"{writer}-{variant}", cfg)
        for writer in WRITERS
        for variant, (cfg, _) in VARIANTS.items()
    }


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("writer", list(WRITERS))
def test_the_windows_plan_exactly_what_one_pass_plans(written, writer, variant):
    spec = replace(WRITERS[writer][1], **VARIANTS[variant][1])
    path = str(written[(writer, variant)])
    fmt = "mcap" if writer.startswith("foxglove") else "rosbag"
    whole = scan_source(path, spec)
    for n in (2, 3, 7):
        _same_plans(_windowed(path, spec, fmt, n), whole)


@pytest.mark.parametrize("writer", list(WRITERS))
def test_each_window_reads_its_own_share_of_the_messages(written, writer):
    """The recording's index gives the span the windows share: none reads everything."""
    spec = WRITERS[writer][1]
    path = str(written[(writer, "file")])
    fmt = "mcap" if writer.startswith("foxglove") else "rosbag"
    a, b = (scan_window(WindowTask(path, spec, fmt, k, 2)) for k in range(2))
    ta, tb = (np.frombuffer(w.streams.numeric["state"].times, dtype=np.int64) for w in (a, b))
    assert len(ta) > 100 and len(tb) > 100 and ta.max() < tb.min()


@pytest.mark.real
def test_real_ros1_bags_plan_the_same_in_windows(shared_real):
    for path, spec in (
        (
            "priban42__ObjectTrackingDataset/joint_states.bag",
            PipelineSpec(fps=30.0, state=VectorSpec("/joint_states")),
        ),
        (
            "careslab__scripts_folder/test.bag",
            PipelineSpec(fps=50.0, state=VectorSpec("/dvrk/MTMR/position_joint_current")),
        ),
    ):
        whole = scan_source(str(SHARED_REAL / path), spec)
        for n in (2, 5):
            _same_plans(_windowed(SHARED_REAL / path, spec, "rosbag", n), whole)


def _stream(times, names):
    n = _Numeric(VectorSpec("/joints"), names=list(names))
    n.times = array("q", times)
    n.values = array("d", [float(t) for t in times for _ in names])
    return Streams({"state": n}, {}, [], Drops())


def test_windows_that_name_a_stream_apart_are_not_joined():
    """Each window names a stream's dimensions from its own first message: where they differ,
    the recording is planned from one pass, which names them from the recording's first."""
    assert merge_streams([_stream([1, 2], ["a", "b"]), _stream([3], ["a", "c"])]) is None
    joined = merge_streams([_stream([1, 2], ["a", "b"]), _stream([], []), _stream([3], ["a", "b"])])
    assert list(joined.numeric["state"].times) == [1, 2, 3] and joined.numeric["state"].names == ["a", "b"]


def test_a_window_that_cannot_be_read_alone_leaves_the_recording_to_one_pass(written):
    path = str(written[("ros2-mcap", "file")])
    missing = replace(ROS_SPEC, state=replace(ROS_SPEC.state, topic="/nothing"))
    assert scan_window(WindowTask(path, missing, "rosbag", 0, 2)) is None
    assert scan_window(WindowTask(path, FOX_SPEC, "rosbag", 1, 2)) is None  # topics it lacks
    assert (
        scan_windows(path, ROS_SPEC, [scan_window(WindowTask(path, ROS_SPEC, "rosbag", 0, 2)), None]) is None
    )


@pytest.mark.parametrize(
    ("span", "n"),
    [((100, 200), 3), ((100, 200), 1), ((5, 6), 4), (None, 3)],
    ids=["3", "1", "narrow", "no-span"],
)
def test_the_windows_hold_every_log_time_once(span, n):
    bounds = [window_bounds(span, k, n) for k in range(n)]
    for t in (-(2**62), 0, 99, 100, 133, 134, 150, 199, 200, 2**62):
        holding = [k for k, (a, b) in enumerate(bounds) if (a is None or a <= t) and (b is None or t < b)]
        assert len(holding) == 1, (t, bounds)


def test_only_long_message_recordings_are_cut_into_windows(tmp_path, monkeypatch):
    bag = write_ros2_bag(tmp_path / "bag", SynthConfig(duration_s=2.0, image_size=(160, 120)))
    size = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file())
    monkeypatch.setattr(scan, "WINDOW_BYTES", size // 5)  # five windows' worth
    assert windows_for(str(bag), "rosbag", 64) == 5
    assert windows_for(str(bag), "rosbag", 2) == min(5, 2 * scan.WINDOWS_PER_WORKER)
    monkeypatch.setattr(scan, "WINDOW_BYTES", size // 100)
    assert windows_for(str(bag), "rosbag", 2) == 2 * scan.WINDOWS_PER_WORKER  # at most so many a worker
    assert windows_for(str(bag), "rosbag", 1) == 1
    assert windows_for(str(bag), "lerobot", 8) == 1
    assert windows_for("s3://bucket/bag", "rosbag", 8) == 1
    monkeypatch.setattr(scan, "WINDOW_BYTES", size * 2)
    assert windows_for(str(bag), "rosbag", 8) == 1


def test_a_conversion_scanning_in_windows_writes_the_same_shards(tmp_path, monkeypatch):
    cfg = SynthConfig(duration_s=4.0, image_size=(96, 64), seed=5, faults=("nan_joint:31", "corrupt_image:9"))
    bags = [str(write_ros2_bag(tmp_path / f"b{i}", replace(cfg, seed=i))) for i in range(2)]
    spec = replace(ROS_SPEC, fps=15.0, task="pick up the cube")
    one = convert(bags, spec, tmp_path / "one", workers=1).out_dir
    monkeypatch.setattr(scan, "WINDOW_BYTES", 64 << 10)
    assert windows_for(bags[0], "rosbag", 2) > 1
    monkeypatch.setattr(convert_run, "scan_source", lambda *a: pytest.fail(f"{a[0]} scanned in one pass"))
    two = convert(bags, spec, tmp_path / "two", workers=2).out_dir
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    for f in files:
        assert (one / f).read_bytes() == (two / f).read_bytes(), f


def test_a_refused_recording_reads_the_same_error_with_windows(tmp_path, monkeypatch):
    bag = str(write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=2.0, image_size=(96, 64))))
    missing = replace(ROS_SPEC, state=replace(ROS_SPEC.state, topic="/nothing"))
    with pytest.raises(Vla0Error) as one:
        convert([bag], missing, tmp_path / "one", workers=1)
    monkeypatch.setattr(scan, "WINDOW_BYTES", 64 << 10)
    with pytest.raises(Vla0Error) as two:
        convert([bag], missing, tmp_path / "two", workers=2)
    assert str(one.value) == str(two.value) and "/nothing" in str(one.value)
