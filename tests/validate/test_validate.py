"""MuJoCo replay validation and the embedded sample recording."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import replace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from tests import procs
from tests.conftest import ROOT
from vla0_data import ActionStats, Vla0Error, save_stats
from vla0_data.config.pipeline import PipelineSpec, RobotSpec
from vla0_data.convert.run import convert
from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import ActionCodec
from vla0_data.io.schemas import validate as check_schema
from vla0_data.shards.load import shard_paths
from vla0_data.shards.manifest import read_manifest
from vla0_data.sim.robot import EMBEDDED, load_arm, map_dims
from vla0_data.sim.units import plausible_units, to_joint
from vla0_data.sources.resolve import resolve_spec
from vla0_data.testing.sim_sample import SampleConfig, write_sample
from vla0_data.validate.inputs import from_recordings, from_shards, read_predictions
from vla0_data.validate.replay import make_drive, replay
from vla0_data.validate.report import validate

SAMPLE = ROOT / "examples" / "data" / "sim"
SPEC = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml")
CLI = [sys.executable, "-m", "vla0_data"]


def cli(*args: str) -> subprocess.CompletedProcess:
    return procs.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="module")
def sample_shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "shards"
    convert(sorted(str(p) for p in (SAMPLE / "ros2").iterdir()), SPEC, out)
    return out


def _rows(shards) -> dict[str, list]:
    tables = [pq.read_table(f) for s in read_manifest(shards).splits for f in shard_paths(shards, s)]
    return pa.concat_tables(tables).to_pydict()


# -- the embedded sample ---------------------------------------------------------------------------


def test_sample_regenerates_and_every_format_converts_to_the_same_shards(tmp_path):
    paths = write_sample(tmp_path / "s", SampleConfig(episodes=2, image_size=(96, 96), speed=2.0))
    outs = {}
    for fmt in ("ros2", "ros1"):
        outs[fmt] = convert(sorted(str(p) for p in paths[fmt].iterdir()), SPEC, tmp_path / fmt).out_dir
    lerobot_spec = resolve_spec([paths["lerobot"]], task=SPEC.task)  # the defaults from info.json
    outs["lerobot"] = convert([str(paths["lerobot"])], lerobot_spec, tmp_path / "lerobot").out_dir
    rows = {k: _rows(v) for k, v in outs.items()}
    ros2, ros1, lr = rows["ros2"], rows["ros1"], rows["lerobot"]
    assert len(ros2["action_text"]) > 100
    # Both bag formats hold the same messages: identical action strings and images.
    assert ros2["action_text"] == ros1["action_text"]
    assert [i[0]["bytes"] for i in ros2["images"]] == [i[0]["bytes"] for i in ros1["images"]]
    # LeRobot stores float32 and AV1 video: same frames, actions within the quantisation bound.
    assert (ros2["episode"], ros2["frame"]) == (lr["episode"], lr["frame"])
    bound = ActionCodec(read_manifest(outs["ros2"]).action_stats(), 8).bound
    err = np.abs(np.array(ros2["actions"]) - np.array(lr["actions"]))
    assert (err <= bound + 1e-6).all()
    ints = lambda texts: np.array([[int(v) for v in t.split()] for t in texts])  # noqa: E731
    assert np.abs(ints(ros2["action_text"]) - ints(lr["action_text"])).max() <= 1
    px = lambda r: np.asarray(Image.open(__import__("io").BytesIO(r[0]["bytes"])), np.float64)  # noqa: E731
    pairs = zip(ros2["images"][::25], lr["images"][::25], strict=True)
    diff = np.mean([np.abs(px(a) - px(b)).mean() for a, b in pairs])
    assert diff < 6.0, diff


def test_shipped_sample_is_small_and_has_realistic_rates():
    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size < 10e6
    from vla0_data.sources.inspect import inspect_recording

    info = inspect_recording(SAMPLE / "ros2" / "episode_0")
    rates = {s["name"]: s["rate_hz"] for s in info["streams"]}
    assert 190 < rates["/follower/joint_states"] < 210
    assert 28 < rates["/camera/front/image/compressed"] < 32


@pytest.mark.parametrize("index", [0, 1, 2])
def test_sample_pick_and_place_puts_the_cube_on_the_pad(index):
    from vla0_data.sim.scripted import PLACE_XY
    from vla0_data.testing.sim_sample import simulate_episode

    ep = simulate_episode(SampleConfig(image_size=(32, 32)), index, 0.0)
    assert len(ep.jpegs) > 150 and len(ep.joint_t) > 1000
    assert np.hypot(ep.cube_xy[0] - PLACE_XY[0], ep.cube_xy[1] - PLACE_XY[1]) > 0.15  # it starts far away
    assert np.hypot(ep.cube_end[0] - PLACE_XY[0], ep.cube_end[1] - PLACE_XY[1]) < 0.04  # and ends on the pad
    assert ep.cube_end[2] < 0.03  # resting on the table
    tracking = np.abs(ep.leader - ep.follower)[:, :5].max()
    assert tracking < 0.35  # the follower tracks the leader arm


# -- validate: the checks that can fail --------------------------------------------------------------


def _link_reach(joint: str) -> float:
    """Upper bound on the distance from a joint's axis to the end-effector: the sum of the body
    offsets from the joint's body down to the ee site, read from the MJCF itself."""
    root = ET.parse(EMBEDDED).getroot()
    parents = {c: p for p in root.iter() for c in p}
    node = next(b for b in root.iter("body") if any(j.get("name") == joint for j in b.findall("joint")))
    site = next(s for s in root.iter("site") if s.get("name") == "ee")
    total, cur = np.linalg.norm(np.array(site.get("pos").split(), float)), parents[site]
    while cur is not node:
        total += np.linalg.norm(np.array(cur.get("pos", "0 0 0").split(), float))
        cur = parents[cur]
    return float(total)


def test_b1000_on_the_sample_stays_under_a_bound_from_stats_and_geometry(sample_shards, tmp_path):
    rep = validate(from_shards(sample_shards), bins_sweep=(250, 1000), plot=tmp_path / "p.png")
    check_schema(rep, "validation", "report")
    assert rep["passed"], rep["failures"]
    rows = {r["bins"]: r for r in rep["rows"]}
    stats = read_manifest(sample_shards).action_stats()
    arm_joints = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"]
    steps = {n: stats.range[list(stats.names).index(n)] / (2 * 1000) for n in arm_joints}
    bound_mm = 1000 * 1.5 * sum(steps[n] * _link_reach(n) for n in arm_joints)
    assert 0 < rows[1000]["ee_max_mm"] < bound_mm
    assert rows[250]["ee_max_mm"] > 2 * rows[1000]["ee_max_mm"]
    assert rows[250]["joint_max"] > rows[1000]["joint_max"]
    for r in rows.values():
        assert r["codec_within_bound"] and not any(r["clipped"])
        for n, e in r["codec_max_error"].items():
            assert e <= r["codec_bound"][n] * (1 + 1e-9)
    assert Image.open(tmp_path / "p.png").size[0] > 400


def test_wrong_stats_fail_with_a_message_naming_the_stats(sample_shards, tmp_path):
    stats = read_manifest(sample_shards).action_stats()
    mid = (stats.min + stats.max) / 2
    narrow = np.stack([mid - stats.range / 4, mid + stats.range / 4])
    save_stats(ActionStats.from_array(narrow, list(stats.names)), tmp_path / "wrong.json", ["test"])
    r = cli("validate", sample_shards, "--stats", tmp_path / "wrong.json", "--report", tmp_path / "r.json")
    assert r.returncode == 1, r.stderr
    assert "outside the stats range" in r.stderr and "recompute them" in r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    assert not rep["passed"] and any(c["code"] == "out_of_stats_range" for c in rep["checks"])
    assert sum(rep["rows"][0]["clipped"]) > 0 and not rep["rows"][0]["pass"]


def test_stats_of_another_dimension_count_are_refused_naming_both(sample_shards, tmp_path):
    stats = read_manifest(sample_shards).action_stats()
    three = np.stack([stats.min[:3], stats.max[:3]])
    save_stats(ActionStats.from_array(three, list(stats.names[:3])), tmp_path / "three.json", ["test"])
    r = cli("validate", sample_shards, "--stats", tmp_path / "three.json")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"three.json: the stats have 3 dimensions, the actions of {sample_shards} 6" in r.stderr


def test_swapped_dimensions_fail_with_a_message_naming_them(sample_shards):
    r = cli(
        "validate",
        sample_shards,
        "--actuators",
        "shoulder_pan,elbow_flex,shoulder_lift,wrist_flex,wrist_roll,gripper",
    )
    assert r.returncode == 1
    assert "out of order" in r.stderr
    assert (
        "'shoulder_lift' drives 'elbow_flex'" in r.stderr
        and "'elbow_flex' drives 'shoulder_lift'" in r.stderr
    )


def test_unit_mismatch_fails_with_a_message_naming_the_unit(sample_shards):
    r = cli("validate", sample_shards, "--units", "deg")
    assert r.returncode == 1 and "look like 'rad'" in r.stderr


def test_threshold_option_and_exit_code(sample_shards):
    assert cli("validate", sample_shards, "--max-ee-error-mm", "0.001").returncode == 1
    assert cli("validate", sample_shards, "--max-ee-error-mm", "50").returncode == 0


def test_bad_input_is_one_line_errors(sample_shards, tmp_path):
    r = cli("validate", sample_shards, "--robot", tmp_path / "missing.xml")
    assert r.returncode == 2 and "no such MJCF file" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    r = cli("validate", sample_shards, "--robot", bad)
    assert r.returncode == 2 and "MuJoCo cannot load" in r.stderr
    spec = tmp_path / "my_robot.toml"  # a pipeline spec given for the arm
    spec.write_text('name = "x"\n')
    r = cli("validate", sample_shards, "--robot", spec)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "my_robot.toml: MuJoCo cannot load this model (an MJCF .xml file?)" in r.stderr
    r = cli("validate", sample_shards, "--episodes", "99")
    assert r.returncode == 2 and "no episode 99" in r.stderr


# -- predicted strings -----------------------------------------------------------------------------


def test_predicted_strings_replay_through_the_ensembler(sample_shards, tmp_path):
    inp = from_shards(sample_shards, episodes=[0])
    codec = ActionCodec(inp.stats, inp.horizon, inp.bins)
    ep = inp.episodes[0]
    chunks, _ = chunk_actions(ep.actions, inp.horizon)
    exact = codec.encode_batch(chunks)
    path = tmp_path / "pred.jsonl"
    path.write_text(
        "\n".join(
            json.dumps({"episode": 0, "frame": int(f), "text": t})
            for f, t in zip(ep.frames, exact, strict=True)
        )
    )
    rep = validate(inp, predictions=read_predictions(path, [0]))
    # Exact strings replay exactly like the round trip.
    assert rep["predicted"]["ee_max_mm"] == pytest.approx(rep["rows"][0]["ee_max_mm"])
    assert rep["predicted"]["statuses"] == {"ok": len(exact)}
    # A noisy model (off by up to 20 bins) and some garbage cost more, and are counted.
    rng = np.random.default_rng(0)
    q = codec.quantize(chunks).values
    noisy = codec.text_from_values(np.clip(q + rng.integers(-20, 21, q.shape), 0, inp.bins))
    noisy[5] = "garbage"
    rep2 = validate(inp, predictions={0: noisy})
    assert rep2["predicted"]["ee_max_mm"] > 3 * rep["predicted"]["ee_max_mm"]
    assert rep2["predicted"]["statuses"]["invalid"] == 1
    with pytest.raises(Vla0Error, match="strings for"):
        validate(inp, predictions={0: exact[:-1]})
    # Exact strings pass; one undecodable string of the noisy ones fails by default, and the
    # noisy model's error exceeds the derived threshold as well.
    assert rep["predicted"]["pass"] and rep["passed"]
    assert rep["predicted"]["threshold_mm"] == pytest.approx(rep["rows"][0]["threshold_mm"])
    assert not rep2["predicted"]["pass"] and not rep2["passed"]
    assert rep2["predicted"]["undecoded_share"] == pytest.approx(1 / len(noisy))
    assert any("did not decode ok" in f for f in rep2["failures"])
    lax = validate(inp, predictions={0: noisy}, max_predicted_ee_error_mm=1e6, max_undecoded_share=0.5)
    assert lax["predicted"]["pass"] and lax["passed"]


def test_predictions_that_do_not_decode_fail_the_command(sample_shards, tmp_path):
    """195 lines of 'hello' replay as fallbacks: never a pass (exit 1), whatever the error."""
    inp = from_shards(sample_shards, episodes=[0])
    hello = tmp_path / "hello.txt"
    hello.write_text("hello\n" * len(inp.episodes[0].actions))
    replay = ("validate", sample_shards, "--episodes", "0", "--predictions", hello)
    r = cli(*replay, "--max-predicted-ee-error-mm", "1e9")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "did not decode ok" in r.stderr and "invalid" in r.stdout
    ok = cli(*replay, "--max-predicted-ee-error-mm", "1e9", "--max-undecoded-share", "1")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    other = tmp_path / "other.jsonl"
    other.write_text(json.dumps({"episode": 7, "frame": 0, "text": "1 2"}) + "\n")
    r = cli("validate", sample_shards, "--episodes", "0", "--predictions", other)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "other.jsonl: no prediction of the validated episode(s) [0]; it holds episode(s) [7]" in r.stderr


def test_predictions_must_name_existing_frames_once(sample_shards, tmp_path):
    """Exact strings pass; the same strings with frames relabelled to frames that do not exist,
    or with one frame predicted twice, are counted and fail the verdict."""
    inp = from_shards(sample_shards, episodes=[0])
    codec = ActionCodec(inp.stats, inp.horizon, inp.bins)
    ep = inp.episodes[0]
    exact = codec.encode_batch(chunk_actions(ep.actions, inp.horizon)[0])
    records = [{"episode": 0, "frame": int(f), "text": t} for f, t in zip(ep.frames, exact, strict=True)]

    def run(name: str, recs: list[dict]) -> tuple[subprocess.CompletedProcess, dict]:
        path, report = tmp_path / f"{name}.jsonl", tmp_path / f"{name}.json"
        path.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
        r = cli("validate", sample_shards, "--episodes", "0", "--predictions", path, "--report", report)
        return r, json.loads(report.read_text())

    r, rep = run("exact", records)
    assert r.returncode == 0, r.stderr
    assert rep["prediction_frames"] == {"unknown": 0, "duplicated": 0, "missing": 0, "pass": True}
    relabelled = [dict(x, frame=x["frame"] + 100_000) if k < 3 else x for k, x in enumerate(records)]
    r, rep = run("relabelled", [*relabelled, dict(records[10], text=exact[11])])
    assert r.returncode == 1, r.stdout + r.stderr
    assert rep["prediction_frames"] == {"unknown": 3, "duplicated": 1, "missing": 3, "pass": False}
    assert not rep["passed"]
    assert f"episode 0 has no frame {int(ep.frames[0]) + 100_000}" in r.stderr
    assert "3 name a frame the validated episodes do not have and 1 repeat a frame" in r.stderr
    r, rep = run("unknown_episode", [*records, {"episode": 999, "frame": 0, "text": exact[0]}])
    assert r.returncode == 0, r.stderr  # --episodes 0: other episodes' records are not looked at
    whole = tmp_path / "whole.jsonl"
    whole.write_text(json.dumps({"episode": 999, "frame": 0, "text": exact[0]}) + "\n")
    r = cli("validate", sample_shards, "--predictions", whole)  # nothing to replay: refused
    assert r.returncode == 2 and "no prediction of the validated episode(s) [0, 1, 2]" in r.stderr, r.stderr
    assert "it holds episode(s) [999]" in r.stderr


# -- the pieces --------------------------------------------------------------------------------------


def test_units_and_mapping():
    lo, hi = np.array([-2.0, 0.0]), np.array([2.0, 1.0])
    assert np.allclose(
        to_joint(np.array([[-100.0, 0.0], [100.0, 100.0]]), ("m100", "pct"), lo, hi),
        [[-2.0, 0.0], [2.0, 1.0]],
    )
    assert np.allclose(to_joint(np.array([[90.0, 0.5]]), ("deg", "unit"), lo, hi), [[np.pi / 2, 0.5]])
    inv = to_joint(np.array([[0.0, 0.0]]), ("rad", "unit"), lo, hi, np.array([False, True]))
    assert np.allclose(inv, [[0.0, 1.0]])
    assert "deg" in plausible_units(np.linspace(-90, 90, 50), -2.0, 2.0)
    assert "rad" not in plausible_units(np.linspace(-90, 90, 50), -2.0, 2.0)
    arm = load_arm()
    by_name = map_dims(["gripper.pos", "shoulder_pan.pos"], arm)
    assert [a.name for a in by_name] == ["gripper", "shoulder_pan"]
    assert [a.name for a in map_dims(["a0", "a1"], arm)] == ["shoulder_pan", "shoulder_lift"]
    with pytest.raises(Vla0Error, match="match no actuator"):
        map_dims(["shoulder_pan", "nose"], arm)
    with pytest.raises(Vla0Error, match="both drive"):
        map_dims(["x", "y"], arm, ("gripper", "gripper"))


def test_delta_and_ee_delta_actions_replay_like_absolute_ones():
    arm = load_arm()
    mapped = map_dims(["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"], arm)
    t = np.linspace(0, 2, 60)[:, None]
    q = 0.3 * np.sin(2 * t + np.arange(5))
    q0 = q[0] - (q[1] - q[0])
    absolute = replay(arm, make_drive(arm, "absolute", mapped, ("rad",) * 5), q, q0, 30.0)
    delta = replay(
        arm, make_drive(arm, "delta", mapped, ("rad",) * 5), np.diff(np.vstack([q0, q]), axis=0), q0, 30.0
    )
    assert np.abs(absolute.joints - delta.joints).max() < 1e-9
    # End-effector deltas (mm) along the absolute replay's path: IK follows it within a millimetre.
    path = absolute.targets
    scratch = arm.data()
    import mujoco

    ee = []
    for qq in np.vstack([q0, path]):
        scratch.qpos[[a.qpos for a in mapped]] = qq
        mujoco.mj_kinematics(arm.model, scratch)
        ee.append(arm.ee_pose(scratch)[0])
    dxyz = np.diff(np.array(ee), axis=0) * 1000.0
    ee_drive = make_drive(arm, "ee_delta", None, ("mm", "mm", "mm"), names=("dx", "dy", "dz"))
    ik = replay(arm, ee_drive, dxyz, q0, 30.0)
    assert np.linalg.norm(ik.ee_pos - absolute.ee_pos, axis=1).max() < 1e-3


def test_robot_spec_round_trips_and_is_schema_checked():
    spec = replace(SPEC, robot=RobotSpec(model="so101", units=("m100",) * 5 + ("pct",), action="delta"))
    assert PipelineSpec.from_dict(spec.to_dict()) == spec
    doc = spec.to_dict()
    doc["robot"]["units"] = ["furlongs"]
    with pytest.raises(Vla0Error, match="units"):
        PipelineSpec.from_dict(doc)


def test_validate_straight_from_recordings():
    inp = from_recordings([str(SAMPLE / "ros1" / "episode_0.bag")], SPEC)
    rep = validate(inp)
    assert rep["passed"] and rep["frames"] == len(inp.episodes[0].actions) > 100
