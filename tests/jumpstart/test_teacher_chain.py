"""The two seeds joined, at a small budget: reach demonstrations as ROS 2 bags -> shards -> a
tiny VLA-0 trained by `vla0-data train` -> measured alone and used as the jump-start teacher
beside the scripted one and PPO alone. The plumbing, not the skill (benchmarks/jumpstart.py)."""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.convert.run import convert
from vla0_data.io.schemas import validate as check_schema
from vla0_data.testing.reach_demos import DemoConfig, demo_spec, write_demos

SMALL = DemoConfig(episodes=3, image_size=56)


def _spec():
    return demo_spec().with_overrides(horizon=2, image_width=56, image_height=56)


def _cli(*args, timeout=600):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    return write_demos(root / "bags", SMALL), root


@pytest.fixture(scope="module")
def run_dir(demos):
    """A tiny Qwen2.5-VL trained for two steps on the demonstrations' shards by `vla0-data train`."""
    summary, root = demos
    shards = convert(summary["bags"], _spec(), root / "shards").out_dir
    tiny = root / "tiny"
    r = procs.run([sys.executable, "-m", "vla0_data.models.tiny", tiny], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = root / "run"
    small = ("--max-steps", "2", "--per-device-batch-size", "4", "--batch-size", "4")
    config = ROOT / "examples/train/teacher-cpu.toml"
    t = _cli("train", shards, "--out", run, "--config", config, "--model", tiny, *small)
    assert t.returncode == 0, t.stderr
    return run


def test_demos_reach_the_target_and_rewrite_byte_identically(demos, tmp_path):
    summary, _ = demos
    assert summary["episodes"] == 3 and summary["successes"] == 3
    frames = summary["frames"]
    assert all(4 <= n <= SMALL.max_steps + 1 for n in frames)
    again = write_demos(tmp_path / "bags", SMALL)
    for a, b in zip(map(Path, summary["bags"]), map(Path, again["bags"]), strict=True):
        files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
        assert files, a
        for f in files:
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
    # another seed draws other targets: other bytes
    other = Path(write_demos(tmp_path / "other", replace(SMALL, episodes=1, seed=1))["bags"][0])
    first = Path(summary["bags"][0])
    assert sorted(p.read_bytes() for p in other.rglob("*.mcap")) != sorted(
        p.read_bytes() for p in first.rglob("*.mcap")
    )


def test_demos_inspect_and_convert_with_one_row_per_step(demos, tmp_path):
    summary, _ = demos
    r = _cli("inspect", summary["bags"][0])
    assert r.returncode == 0, r.stderr
    for topic in ("/camera/front/image/compressed", "/joint_states", "/joint_commands"):
        assert topic in r.stdout
    a = convert(summary["bags"], _spec(), tmp_path / "a").manifest
    b = convert(summary["bags"], _spec(), tmp_path / "b").manifest
    assert a.counts.frames["train"] == sum(summary["frames"])
    assert [s.sha256 for s in a.splits["train"].shards] == [s.sha256 for s in b.splits["train"].shards]
    assert a.action.names == (
        "shoulder_pan",
        "shoulder_lift",
        "elbow_flex",
        "wrist_flex",
        "wrist_roll",
        "gripper",
    )


def test_a_camera_of_no_pixels_is_refused_in_one_line(tmp_path):
    r = procs.run(
        [sys.executable, "-m", "vla0_data.testing.reach_demos", tmp_path / "d", "--image-size", "0"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "--image-size: the camera's side must be at least 1 px, got 0" in r.stderr.splitlines()[-1]
    assert not (tmp_path / "d").exists()


def test_the_target_is_visible_in_the_teachers_image():
    from vla0_data.jumpstart.env import ReachEnv

    env = ReachEnv(image_size=56)
    env.reset(seed=0)
    seen = env.camera_image().astype(int)
    env.target = env.target + np.array([0.0, 0.12, 0.0])  # the ball moves: the image changes
    moved = env.camera_image().astype(int)
    env.close()
    green = lambda im: (im[..., 1] > 150) & (im[..., 0] < 90) & (im[..., 2] < 90)  # noqa: E731
    assert green(seen).sum() > 3 and green(moved).sum() > 3
    assert (green(seen) != green(moved)).sum() > 3


def test_trained_run_is_measured_alone_and_teaches_beside_the_other_arms(run_dir, tmp_path):
    from vla0_data.jumpstart.chain import evaluate_run

    ev = evaluate_run(run_dir, episodes=3, parallel=2, max_steps=4)
    check_schema(ev, "policy_eval", "evaluation")
    assert {ev[k]["episodes"] for k in ("ensembling", "no_ensembling", "random")} == {3}
    assert all(0 < ev[k]["mean_steps"] <= 4 for k in ("ensembling", "no_ensembling", "random"))
    report, plot = tmp_path / "r.json", tmp_path / "c.png"
    r = _cli("jumpstart", "--teacher", run_dir, "--steps", "512", "--seeds", "1",
             "--report", report, "--plot", plot)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads(report.read_text())
    check_schema(rep, "teacher_jumpstart", "report")
    assert set(rep["arms"]) == {"ppo", "scripted", "policy"}
    assert [x["arm"] for x in rep["runs"]] == ["ppo", "scripted", "policy"]
    arms = rep["arms"]
    assert arms["ppo"]["teacher_queries"] == 0
    assert arms["scripted"]["teacher_queries"] > 0 and arms["policy"]["teacher_queries"] > 0
    assert 0 < arms["policy"]["teacher_wall_share_mean"] < 1
    assert plot.stat().st_size > 1000


def _run_with_manifest(tmp_path, spec, bag):
    """A run folder holding only the manifest of ``bag`` converted with ``spec``: what the
    action-space check reads before any model is loaded."""
    shards = convert([bag], spec, tmp_path / "shards").out_dir
    run = tmp_path / "run"
    run.mkdir()
    shutil.copyfile(shards / "manifest.json", run / "vla0_manifest.json")
    return run


@pytest.mark.parametrize(
    "change,named",
    [
        ("units", "units ['deg'"),
        ("dims", "5 dimensions"),
    ],
)
def test_a_run_whose_action_space_differs_is_refused_naming_both(demos, tmp_path, change, named):
    summary, _ = demos
    spec = _spec()
    if change == "units":
        spec = replace(spec, robot=replace(spec.robot, units=("deg",)))
    else:
        five = replace(spec.action.vector, joints=spec.action.vector.joints[:5])
        spec = replace(spec, action=replace(spec.action, vector=five))
    run = _run_with_manifest(tmp_path, spec, summary["bags"][0])
    r = _cli("jumpstart", "--teacher", run, "--steps", "10")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert named in r.stderr and "reach environment's (6 absolute joint targets in rad" in r.stderr


def test_a_teacher_that_raises_or_answers_nan_is_counted_and_skipped():
    from vla0_data.jumpstart.experiment import JumpstartConfig, run_one

    calls = {"n": 0}

    def flaky(obs):
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            raise RuntimeError("model fell over")
        if calls["n"] % 3 == 1:
            return np.full((2, 6), np.nan)
        return np.tile(np.asarray(obs["joints"]), (2, 1))

    cfg = JumpstartConfig(steps=2 * 64 * 2, n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    r = run_one(cfg, 0, flaky)
    assert r["timesteps"] == 256 and r["teacher_queries"] == calls["n"] > 3
    fails = r["teacher_failures"]
    assert fails["raised RuntimeError"] == calls["n"] // 3
    assert fails["not finite"] == (calls["n"] + 2) // 3
    with pytest.raises(Vla0Error):  # the adapter itself still refuses a wrong shape loudly
        from vla0_data.jumpstart.guidance import TeacherAdapter

        TeacherAdapter(lambda o: np.zeros((2, 3)), np.ones(6)).delta({}, np.zeros(6))
