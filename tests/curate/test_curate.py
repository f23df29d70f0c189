"""Curation on recordings written by the real writers, with every defect placed at known frames:
doctor finds each with its exact frame count; convert's filter drops exactly those frames, no
action chunk reaches across a removed span, and the stats are those of the kept frames."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import (
    ActionSpec,
    AlignSpec,
    CameraSpec,
    FilterSpec,
    IdleSpec,
    PipelineSpec,
    VectorSpec,
)
from vla0_data.convert.run import convert
from vla0_data.curate.doctor import doctor
from vla0_data.testing.recordings import Scripted, write_scripted_bag

CLI = [sys.executable, "-m", "vla0_data"]
T = 150
IDLE = [(40, 70), (100, 125)]  # action held still
FROZEN = (80, 90)  # the camera repeats frame 79's picture
DRIFT_MS = -25.0  # camera header stamps run 25 ms behind its log time by the end
BACKWARDS = (30, 60, 90)  # state header stamps jump back
HORIZON = 8


def _script() -> Scripted:
    i = np.arange(T, dtype=np.float64)
    triangle = np.abs((i % 20) - 10) / 10  # moves 0.1 a frame, never still, range 1
    action = np.stack([(d + 1) * triangle for d in range(4)], axis=1)
    for a, b in IDLE:
        action[a:b] = action[a]
    flat = np.full((T, 1), 0.5)
    action = np.concatenate([action, flat], axis=1)  # dimension j4 is flat
    counter = i[:, None]
    state = np.concatenate([0.5 * action[:, :4] + 0.1, counter], axis=1)  # j4: a frame counter
    images = list(range(T))
    images[FROZEN[0] : FROZEN[1]] = [FROZEN[0] - 1] * (FROZEN[1] - FROZEN[0])
    return Scripted(state, action, tuple(images), camera_drift_ms=DRIFT_MS, state_backwards=BACKWARDS)


SPEC = PipelineSpec(
    name="scripted",
    fps=30.0,
    task="stack the blocks",
    cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=20.0)),),
    state=VectorSpec("/follower/joint_states", kind="joint_state", align=AlignSpec("hold", max_age_ms=20.0)),
    action=ActionSpec(
        "topic",
        VectorSpec("/leader/joint_states", kind="joint_state", align=AlignSpec("hold", max_age_ms=20.0)),
    ),
).with_overrides(horizon=HORIZON, image_width=32, image_height=24, val_fraction=0.0)
FILTER = FilterSpec(idle=IdleSpec(window=5), frozen_camera="drop")


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return write_scripted_bag(tmp_path_factory.mktemp("cur") / "bag", _script())


def _mask(spans: list[tuple[int, int]]) -> np.ndarray:
    m = np.zeros(T, dtype=bool)
    for a, b in spans:
        m[a:b] = True
    return m


def test_doctor_finds_every_defect_with_its_exact_frames(bag):
    r = doctor([bag], replace(SPEC, filter=FILTER))
    (ep,) = r.to_dict()["episodes"]
    assert ep["frames"] == T
    assert ep["idle_action"] == {"frames": 55, "spans": [list(s) for s in IDLE]}
    assert ep["idle_state"]["frames"] == 0  # the counter moves every frame
    assert ep["frozen"] == {"front": {"frames": 10, "spans": [list(FROZEN)]}}
    assert ep["would_drop"] == {"idle": 55, "frozen_camera": 10}
    assert ep["task_problem"] is None
    streams = {s["topic"]: s for s in r.to_dict()["streams"]}
    cam = streams["/camera/front/image/compressed"]
    assert cam["drift_ms"] == pytest.approx(DRIFT_MS, abs=0.5)
    assert cam["messages"] == T and cam["backwards"] == 0 and cam["gaps"] == 0
    st = streams["/follower/joint_states"]
    assert st["backwards"] == len(BACKWARDS)
    assert abs(streams["/leader/joint_states"]["drift_ms"]) < 0.5
    (action, state) = r.to_dict()["dims"]
    assert action["flat"] == ["j4"] and action["counters"] == []
    assert state["counters"] == ["j4"] and state["flat"] == []


def test_convert_drops_exactly_those_frames_and_chunks_stop_at_the_holes(bag, tmp_path):
    script = _script()
    keep = ~_mask([*IDLE, FROZEN])
    results = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        m = convert([bag], replace(SPEC, filter=FILTER), out, workers=workers).manifest
        results.append(out)
        assert m.counts.frames["train"] == int(keep.sum()) == 85
        assert m.counts.dropped == {"filter": {"frozen_camera": 10, "idle": 55}}
        # the stats are those of the kept frames, computed here independently
        kept = script.action[keep]
        assert m.decoding.stats["count"] == len(kept)
        np.testing.assert_array_equal(m.decoding.stats["min"], kept.min(axis=0))
        np.testing.assert_array_equal(m.decoding.stats["max"], kept.max(axis=0))
    a, b = (sorted((p / "data").rglob("*.parquet")) for p in results)
    assert [x.read_bytes() for x in a] == [y.read_bytes() for y in b]  # any worker count
    rows = (
        pq.read_table(a).to_pylist() if len(a) == 1 else [r for f in a for r in pq.read_table(f).to_pylist()]
    )
    t0 = rows[0]["timestamp"]
    ticks = [round((r["timestamp"] - t0) * 30.0) for r in rows]
    assert ticks == np.flatnonzero(keep).tolist()
    runs = [(s, e) for s, e in _runs(keep)]
    for r, j in zip(rows, ticks, strict=True):
        (_, e) = next(run for run in runs if run[0] <= j < run[1])
        want = [script.action[min(j + h, e - 1)].tolist() for h in range(HORIZON)]
        assert r["actions"] == want, j
        assert r["action_pad"] == [j + h >= e for h in range(HORIZON)]


def test_stats_command_takes_the_stats_of_the_kept_frames_too(bag):
    from vla0_data.stats.measure import stats_of_recordings

    keep = ~_mask([*IDLE, FROZEN])
    r = stats_of_recordings([bag], replace(SPEC, filter=FILTER), workers=1)
    kept = _script().action[keep]
    assert r.stats.count == len(kept)
    np.testing.assert_array_equal(r.stats.min, kept.min(axis=0))
    np.testing.assert_array_equal(r.stats.max, kept.max(axis=0))
    assert r.dropped.to_dict()["filter"] == {"frozen_camera": 10, "idle": 55}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, v in enumerate([*mask.tolist(), False]):
        if v and start is None:
            start = i
        if not v and start is not None:
            out.append((start, i))
            start = None
    return out


def test_without_a_filter_the_shards_are_those_of_a_plain_conversion(bag, tmp_path):
    plain = convert([bag], SPEC, tmp_path / "a").manifest
    kept_all = convert([bag], replace(SPEC, filter=FilterSpec()), tmp_path / "b").manifest
    assert plain.counts.frames == kept_all.counts.frames == {"train": T, "val": 0}
    a = sorted((tmp_path / "a/data").rglob("*.parquet"))
    b = sorted((tmp_path / "b/data").rglob("*.parquet"))
    assert [x.read_bytes() for x in a] == [y.read_bytes() for y in b]


def test_keep_ranges_max_seconds_and_short_episodes(bag, tmp_path):
    f = FilterSpec(keep={"ep0": ((10, 50), (60, 100))}, max_episode_seconds=3.0)
    m = convert([bag], replace(SPEC, filter=f), tmp_path / "k").manifest
    # frames 90..99 lie past 3 s (frame 90 = 3.0 s): removed for max_episode_seconds
    assert m.counts.dropped == {"filter": {"keep": 70, "max_episode_seconds": 10}}
    assert m.counts.frames["train"] == 70
    with pytest.raises(Exception, match="no episode of at least 200"):
        convert([bag], replace(SPEC, filter=FilterSpec(min_episode_frames=200)), tmp_path / "s")
    assert not (tmp_path / "s").exists()


def cli(*args) -> tuple[int, str, str]:
    r = procs.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    return r.returncode, r.stdout, r.stderr


def _spec_file(tmp_path: Path, spec: PipelineSpec) -> Path:
    return spec.save(tmp_path / "spec.toml")


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (["--idle-threshold", "-1"], "threshold"),
        (["--idle-threshold", "nan"], "not a finite number"),
        (["--idle-window", "500"], "idle window of 500 frames is longer than the episode (150 frames)"),
        (["--task-map", "MAP"], "'ep7' does not exist"),
    ],
)
def test_bad_curation_input_is_one_line_exit_2_and_nothing_written(bag, tmp_path, extra, fragment):
    spec = _spec_file(tmp_path, SPEC)
    (tmp_path / "map.json").write_text(json.dumps({"ep7": "open the drawer"}))
    extra = [str(tmp_path / "map.json") if e == "MAP" else e for e in extra]
    out = tmp_path / "out"
    code, _, err = cli("convert", bag, "--pipeline", spec, "--out", out, "--workers", "1", *extra)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and fragment in lines[0], err
    assert not out.exists()


def test_keep_range_outside_the_episode_is_refused(bag, tmp_path):
    spec = _spec_file(tmp_path, replace(SPEC, filter=FilterSpec(keep={"ep0": ((100, 151),)})))
    code, _, err = cli("convert", bag, "--pipeline", spec, "--out", tmp_path / "o", "--workers", "1")
    assert code == 2 and "keep range [100, 151] lies outside the episode's 150 frames" in err, err
    assert not (tmp_path / "o").exists()


def test_task_map_relabels_and_an_empty_instruction_is_refused_unless_asked(bag, tmp_path):
    spec = _spec_file(tmp_path, replace(SPEC, task=""))
    code, _, err = cli("convert", bag, "--pipeline", spec, "--out", tmp_path / "e", "-w", "1")
    assert code == 2 and "no instruction" in err and '--task ""' in err, err
    assert not (tmp_path / "e").exists()
    code, _, err = cli("convert", bag, "--pipeline", spec, "--out", tmp_path / "ok", "-w", "1", "--task", "")
    assert code == 0, err
    (tmp_path / "map.csv").write_text("episode,task\nep0,put the cup on the shelf\n")
    out = tmp_path / "mapped"
    code, _, err = cli(
        "convert", bag, "--pipeline", spec, "--out", out, "-w", "1", "--task-map", tmp_path / "map.csv"
    )
    assert code == 0, err
    tasks = {
        r["task"]
        for f in (out / "data").rglob("*.parquet")
        for r in pq.read_table(f, columns=["task"]).to_pylist()
    }
    assert tasks == {"put the cup on the shelf"}
    code, stdout, err = cli("doctor", bag, "--pipeline", spec, "--json")
    assert code == 0, err
    assert json.loads(stdout)["episodes"][0]["task_problem"] == "empty"
    code, stdout, err = cli("doctor", bag, "--pipeline", spec, "--json", "--task-map", tmp_path / "map.csv")
    assert json.loads(stdout)["episodes"][0]["task_problem"] is None


def test_doctor_reads_a_recording_once(bag, monkeypatch):
    """The streams' clocks and the cameras' thumbnails are gathered by the plan's own pass over
    the recording, with the same findings as the other doctor tests check."""
    from vla0_data.sources import open_recording

    rec = open_recording(bag)
    backend = type(rec.backend)
    rec.close()
    passes: list[tuple[str, ...]] = []
    read = backend.iter_raw

    def counted(self, topics, *args, **kwargs):
        passes.append(tuple(sorted(topics)))
        return read(self, topics, *args, **kwargs)

    monkeypatch.setattr(backend, "iter_raw", counted)
    r = doctor([bag], replace(SPEC, filter=FILTER))
    cam = "/camera/front/image/compressed"
    numeric = ("/follower/joint_states", "/leader/joint_states")
    assert passes == [tuple(sorted((cam, *numeric)))]
    streams = {s["topic"]: s for s in r.to_dict()["streams"]}
    assert streams[cam]["messages"] == T and streams[cam]["drift_ms"] == pytest.approx(DRIFT_MS, abs=0.5)
    assert streams["/follower/joint_states"]["backwards"] == len(BACKWARDS)
    (ep,) = r.to_dict()["episodes"]
    assert ep["frozen"] == {"front": {"frames": 10, "spans": [list(FROZEN)]}}


def test_the_plans_pass_shows_every_message_it_reads_to_its_observer(bag):
    from vla0_data.sources import open_recording
    from vla0_data.sources.messages.planning import read_streams

    rec = open_recording(bag)
    try:
        seen: list[tuple[str, int]] = []
        streams = read_streams(rec, SPEC, observe=lambda topic, t_log, raw: seen.append((topic, t_log)))
        every = [(topic, t) for topic, t, _ in rec.backend.iter_raw(sorted({topic for topic, _ in seen}))]
    finally:
        rec.close()
    assert seen == every
    cams = [t for topic, t in seen if topic == "/camera/front/image/compressed"]
    assert cams == list(streams.cams["front"].log)


def test_doctor_cli_table_json_and_plot(bag, tmp_path):
    spec = _spec_file(tmp_path, SPEC)
    png = tmp_path / "d.png"
    code, stdout, err = cli("doctor", bag, "--pipeline", spec, "--idle-window", "5", "--plot", png)
    assert code == 0, err
    assert "summary: 1 episode(s), 150 frames; idle 55 (action)" in stdout.replace("\n", " ")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, stdout, err = cli("doctor", bag, "--pipeline", spec, "--idle-window", "5", "--json")
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["summary"]["frozen_frames"] == 10 and doc["summary"]["would_drop"] == {"idle": 55}


def _unstamped_joints(ts):
    """A 100 Hz JointState stream whose publisher never fills the header: every stamp is 0."""
    T = ts.types
    for i in range(200):
        h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
        msg = T["sensor_msgs/msg/JointState"](
            header=h,
            name=["a", "b"],
            position=np.array([i, -i], float),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        yield "/joints", "sensor_msgs/msg/JointState", 10**18 + i * 10**7, msg


def test_unset_header_stamps_are_a_clock_problem_and_refused_as_a_timeline(tmp_path):
    from vla0_data.errors import Vla0Error
    from vla0_data.sources import open_recording
    from vla0_data.testing.recordings import write_ros2_messages

    bag = write_ros2_messages(tmp_path / "bag", _unstamped_joints)
    spec = PipelineSpec(fps=10.0, task="hold", state=VectorSpec("/joints"))
    report = doctor([bag], spec)
    (stream,) = report.streams
    assert stream.clock.unset and stream.to_dict()["unset_stamps"] is True
    assert report.summary()["clock_problems"] == 1
    with pytest.raises(
        Vla0Error, match=r"topic '/joints': all 200 header stamps are 0\.0+ s.*timeline = \"log\""
    ):
        doctor([bag], replace(spec, timeline="header"))
    # On log times the same stream is read whole.
    (ep,) = open_recording(bag).episodes(spec)
    assert ep.n_frames >= 19 and ep.states()[:, 0].tolist() == sorted(ep.states()[:, 0].tolist())


def test_flat_dimensions_are_the_ones_the_codec_writes_as_zero():
    """A joint held at 0 by IK reads 1e-17 now and then: flat for doctor as for the codec."""
    from vla0_data.core.stats import flat_dims as codec_flat
    from vla0_data.curate.dims import flat_dims

    rng = np.random.default_rng(0)
    v = np.stack(
        [rng.normal(size=200), np.where(rng.random(200) < 0.1, 2e-15, 0.0), np.full(200, 3.0)], axis=1
    )
    v[:3, 0] = 0.5  # a moving joint
    flat, near = flat_dims(v)
    assert flat == [1, 2] and near == []
    assert np.flatnonzero(codec_flat(v.min(axis=0), v.max(axis=0))).tolist() == flat
