"""Jump-start RL: environment steps to a target success rate, PPO alone vs PPO + guidance.

A scripted, imperfect teacher (IK direction plus noise, answering from a stale observation) over
three seeds on the reach task. The ratio reported is alone / guided (above 1: guidance needs fewer
steps); the note gives guided / alone as the issue states it. Not a speed benchmark: a
sample-efficiency one, whose result is whatever the runs give.
"""

from __future__ import annotations

import os

from benchmarks.timing import Row


def run() -> list[Row]:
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
