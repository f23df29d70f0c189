"""Jump-start RL: discretisation, schedule, directional loss, and a short PPO run's mechanics."""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.io.schemas import validate as check_schema
from vla0_data.jumpstart.guidance import GuidanceSchedule, ScheduleConfig, TeacherAdapter, discretize
from vla0_data.jumpstart.loss import directional_loss


def test_discretize_spreads_the_delta_over_the_window():
    d = np.array([0.5, -1.0, 0.0, 2.0])
    steps = discretize(d, 5)
    assert steps.shape == (5, 4)
    assert np.allclose(steps.sum(axis=0), d) and np.allclose(steps[0], steps[-1])
    with pytest.raises(Vla0Error, match="window"):
        discretize(d, 0)


def test_adapter_gives_a_delta_from_the_current_state_in_action_units():
    chunk = np.array([[0.1, 0.2], [0.3, 0.6]])
    a = TeacherAdapter(lambda obs: chunk, action_scale=np.array([0.1, 0.2]))
    assert np.allclose(a.delta({}, np.array([0.1, 0.2])), [2.0, 2.0])
    with pytest.raises(Vla0Error, match="expected"):
        a.delta({}, np.zeros(3))


def test_schedule_caps_queries_and_decays_as_returns_improve():
    s = GuidanceSchedule(ScheduleConfig(cap=0.2, switch_off_gain=10.0))
    assert s.budget(1000) == 200 and s.rate() == pytest.approx(0.2)
    s.update(0.5, 0, 1000, 200, 1000)
    assert s.rate() == pytest.approx(0.1) and s.budget(1000) == 100
    s.update(1.0, 1, 2000, 100, 1000)
    assert s.rate() < 0.1 and s.active  # rising, but not by more than the (huge) gain
    for cap in (0.0, 0.05, 0.2, 1.0):
        for n in (1, 7, 64, 1000):
            assert GuidanceSchedule(ScheduleConfig(cap=cap)).budget(n) <= cap * n


def test_switch_off_rule_needs_a_monotonic_rise_above_the_threshold():
    cfg = ScheduleConfig(history=3, switch_off_gain=0.2, coef=0.5)
    bumpy = GuidanceSchedule(cfg)
    for i, r in enumerate([0.0, 0.4, 0.3, 0.5]):  # rises overall by 0.5, but not monotonically
        bumpy.update(r, i, i * 100, 1, 100)
    assert bumpy.active and bumpy.coef == 0.5
    small = GuidanceSchedule(cfg)
    for i, r in enumerate([0.0, 0.05, 0.1]):  # monotonic, but only by 0.1
        small.update(r, i, i * 100, 1, 100)
    assert small.active
    s = GuidanceSchedule(cfg)
    for i, r in enumerate([0.0, 0.1, 0.3]):
        s.update(r, i, i * 100, 1, 100)
    assert not s.active and s.coef == 0.0 and s.rate() == 0.0 and s.budget(1000) == 0
    assert s.log[-1]["guidance"] == "switched_off" and "monotonically" in s.log[-1]["reason"]
    s.update(0.0, 3, 300, 0, 100)  # for good: a drop afterwards does not bring it back
    assert not s.active and s.log[-1]["guidance"] == "off"


def test_directional_loss_values():
    m = torch.tensor([[1.0, 0.0, 0.0, 0.3], [0.0, 2.0, 0.0, -5.0]])
    mask = torch.tensor([1.0, 1.0])
    assert float(directional_loss(m, 3 * m, mask)) == pytest.approx(0.0, abs=1e-6)  # aligned: 0
    assert float(directional_loss(m, -m, mask)) == pytest.approx(2.0, abs=1e-6)  # opposed: 2
    # Only the gripper (last dimension) disagrees: ignored.
    t = m.clone()
    t[:, -1] = -t[:, -1] * 10
    assert float(directional_loss(m, t, mask)) == pytest.approx(0.0, abs=1e-6)
    # With the gripper counted, it does matter.
    assert float(directional_loss(m, t, mask, gripper_dim=None)) > 0.1
    # Masked-out steps are ignored: the opposed second row does not count.
    t2 = torch.stack([m[0], -m[1]])
    assert float(directional_loss(m, t2, torch.tensor([1.0, 0.0]))) == pytest.approx(0.0, abs=1e-6)
    assert float(directional_loss(m, t2, torch.tensor([0.0, 1.0]))) == pytest.approx(2.0, abs=1e-6)
    # Nothing masked: zero, and still differentiable.
    x = m.clone().requires_grad_(True)
    z = directional_loss(x, t2, torch.zeros(2))
    z.backward()
    assert float(z.detach()) == 0.0 and x.grad is not None


def test_reach_env_rewards_success_and_renders_for_the_teacher():
    from vla0_data.jumpstart.env import ReachEnv

    env = ReachEnv(image_size=32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.step(np.zeros(6))[1] == 0.0
    env.target = env.ee().copy()  # put the target where the hand is
    _, r, term, trunc, info = env.step(np.zeros(6))
    assert r == 1.0 and term and not trunc and info["is_success"]
    t = env.teacher_observation()
    assert t["image"].shape == (32, 32, 3) and t["image"].std() > 0 and t["instruction"]
    env.close()


def test_scripted_teacher_points_towards_the_target():
    from vla0_data.jumpstart.env import ReachEnv
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher

    env = ReachEnv()
    env.reset(seed=3)
    teacher = ScriptedReachTeacher(noise=0.0, lag=0)
    d0 = np.linalg.norm(env.ee() - env.target)
    for _ in range(15):
        chunk = teacher(env.teacher_observation(image=False))
        env.step(np.clip((chunk[0] - env.q_target) / env.action_scale, -1, 1))
    assert np.linalg.norm(env.ee() - env.target) < 0.5 * d0


def test_scripted_teacher_lags_per_environment_and_episode():
    from vla0_data.jumpstart.env import ReachEnv
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher

    env = ReachEnv()
    env.reset(seed=1)
    lagged, fresh = ScriptedReachTeacher(noise=0.0, lag=1), ScriptedReachTeacher(noise=0.0, lag=0)
    first = env.teacher_observation(image=False)
    lagged(first)
    for _ in range(5):
        env.step(np.ones(6))
    now = env.teacher_observation(image=False)
    # The lagged teacher advises the move that was right one query ago, applied from now.
    move = lambda c, o: c[-1, :5] - o["joints"][:5]  # noqa: E731
    advised = move(lagged(now), now)  # (each call is a query: it enters the history)
    assert np.allclose(advised, move(fresh(first), first), atol=1e-6)
    assert not np.allclose(advised, move(fresh(now), now), atol=1e-3)
    # Another environment, or a new episode, starts without history.
    other = now | {"env": 1}
    assert np.allclose(lagged(other), fresh(other))
    env.reset(seed=2)
    new = env.teacher_observation(image=False)
    assert np.allclose(lagged(new), fresh(new))


def test_short_run_mechanics_cap_switch_off_and_loss():
    """A short CPU run: the teacher is asked on at most the cap of every rollout's steps, the
    directional term is in the loss while guidance is on, and gone once it is switched off."""
    from vla0_data.jumpstart.experiment import JumpstartConfig, run_one
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher

    # Off at the first rollout whose mean return is not below the one before.
    sched = ScheduleConfig(cap=0.2, history=2, switch_off_gain=-1.0)
    cfg = JumpstartConfig(steps=4 * 64 * 8, n_envs=4, n_steps=64, batch_size=64, n_epochs=2, schedule=sched)
    r = run_one(cfg, 0, ScriptedReachTeacher(seed=0))
    log = r["schedule_log"]
    assert len(log) == 8
    assert all(e["queries"] <= 0.2 * 256 for e in log) and r["query_share"] <= 0.2
    assert log[0]["queries"] > 0 and log[0]["guidance"] == "on"
    k = next(i for i, e in enumerate(log) if e["guidance"] == "switched_off")
    rets = [e["mean_return"] for e in log]
    assert all(rets[i] < rets[i - 1] for i in range(1, k)) and rets[k] >= rets[k - 1]
    assert all(e["queries"] > 0 for e in log[: k + 1])
    assert all(e["queries"] == 0 and e["guidance"] == "off" for e in log[k + 1 :])
    d = r["directional"]  # update i is trained on rollout i, after the schedule saw it
    assert all(x["coef"] == 0.5 and x["loss"] > 0 for x in d[:k])  # present ...
    assert all(x["coef"] == 0.0 and x["loss"] == 0.0 for x in d[k:])  # ... then gone
    alone = run_one(cfg, 0, None)
    assert alone["teacher_queries"] == 0 and all(d["coef"] == 0.0 for d in alone["directional"])


def test_jumpstart_cli_writes_a_report_and_a_plot(tmp_path):
    r = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "jumpstart",
            "--steps",
            "1024",
            "--seeds",
            "1",
            "--report",
            tmp_path / "r.json",
            "--plot",
            tmp_path / "c.png",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    check_schema(rep, "jumpstart", "report")
    assert {x["guided"] for x in rep["runs"]} == {False, True}
    assert (tmp_path / "c.png").stat().st_size > 1000
    bad = procs.run(
        [sys.executable, "-m", "vla0_data", "jumpstart", "--teacher", tmp_path, "--steps", "10"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert bad.returncode == 2 and "not a folder written by vla0-data train" in bad.stderr


def test_schedule_config_rejects_bad_values():
    with pytest.raises(Vla0Error, match="cap"):
        ScheduleConfig(cap=1.5)
    with pytest.raises(Vla0Error, match="history"):
        replace(ScheduleConfig(), history=1)
    from vla0_data.jumpstart.experiment import JumpstartConfig

    with pytest.raises(Vla0Error, match="unknown environment 'push'"):
        JumpstartConfig(env="push")
    with pytest.raises(Vla0Error, match="at least one seed"):
        JumpstartConfig(seeds=())
