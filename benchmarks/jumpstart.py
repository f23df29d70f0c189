"""Jump-start RL: environment steps to a target success rate, PPO alone vs PPO + guidance.

A scripted, imperfect teacher (IK direction plus noise, answering from a stale observation) over
three seeds on the reach task. The ratio reported is alone / guided (above 1: guidance needs fewer
steps); the note gives guided / alone as the issue states it. Not a speed benchmark: a
sample-efficiency one, whose result is whatever the runs give.
"""

from __future__ import annotations

import os
from pathlib import Path

from benchmarks.timing import Row

TEACHER_RUN = Path(__file__).resolve().parents[1] / "build" / "teacher" / "run"  # make teacher-demo


def run() -> list[Row]:
    return scripted() + trained()


def scripted() -> list[Row]:
    from vla0_data.jumpstart.experiment import JumpstartConfig, compare
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher

    steps = int(os.environ.get("VLA0_BENCH_JUMPSTART_STEPS", "200000"))
    cfg = JumpstartConfig(steps=steps, seeds=(0, 1, 2))
    rep = compare(cfg, lambda seed: ScriptedReachTeacher(noise=0.3, lag=2, seed=seed))
    a, g = rep["ppo"], rep["ppo_guided"]
    per_seed = {
        label: [r["steps_to_target"] for r in rep["runs"] if r["guided"] == guided]
        for label, guided in (("alone", False), ("guided", True))
    }
    # When no run of either arm reached the target, both medians are the budget: not a measurement.
    measured = a["reached_target"] or g["reached_target"]
    return [
        Row(
            f"jump-start: env steps to {cfg.target_success:.0%} success (3 seeds, median)",
            a["steps_to_target_median"] if measured else float("nan"),
            g["steps_to_target_median"],
            "steps",
            1.0,
            ("" if measured else f"NOT MEASURED: no run reached the target in {steps} steps; ")
            + f"PPO alone / PPO + guidance; guided/alone = {rep['steps_ratio_guided_over_alone']:.2f}; "
            f"reached: alone {a['reached_target']}/3, guided {g['reached_target']}/3; "
            f"final success {a['final_success_mean']:.2f} vs {g['final_success_mean']:.2f}; "
            f"max query share {g['query_share_max']:.3f}; per seed: {per_seed}",
        )
    ]


def trained() -> list[Row]:
    """The VLA-0 policy ``make teacher-demo`` trained (or ``VLA0_BENCH_TEACHER_RUN``) as the
    teacher, beside the scripted one and PPO alone: same seeds, same budget."""
    from dataclasses import replace

    from vla0_data.jumpstart.chain import three_arms
    from vla0_data.jumpstart.experiment import JumpstartConfig
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher, teacher_factory

    run_dir = Path(os.environ.get("VLA0_BENCH_TEACHER_RUN", TEACHER_RUN))
    label = "jump-start with the trained VLA-0 teacher: env steps to 60% success (3 seeds, median)"
    if not run_dir.exists():
        return [Row(label, float("nan"), float("nan"), "steps", 1.0,
                    f"NOT MEASURED: no trained run at {run_dir} (make teacher-demo writes one)")]  # fmt: skip
    steps = int(os.environ.get("VLA0_BENCH_JUMPSTART_STEPS", "200000"))
    factory, size = teacher_factory(str(run_dir))
    cfg = replace(JumpstartConfig(steps=steps, seeds=(0, 1, 2)), image_size=size)
    rep = three_arms(cfg, lambda seed: ScriptedReachTeacher(seed=seed), factory)
    arms = rep["arms"]
    per_seed = {a: [r["steps_to_target"] for r in rep["runs"] if r["arm"] == a] for a in arms}
    a, p = arms["ppo"], arms["policy"]
    reached = ", ".join(f"{k} {v['reached_target']}/3" for k, v in arms.items())
    return [
        Row(
            label,
            a["steps_to_target_median"],
            p["steps_to_target_median"],
            "steps",
            1.0,
            f"PPO alone / PPO + trained VLA-0; policy/alone = {rep['steps_ratio_over_alone']['policy']:.2f}, "
            f"scripted/alone = {rep['steps_ratio_over_alone']['scripted']:.2f}; "
            f"reached: {reached}; "
            f"teacher queries {p['teacher_queries']}, failed {p['teacher_failures']}, "
            f"teacher time share {p['teacher_wall_share_mean']:.2f}; per seed: {per_seed}",
        )
    ]
