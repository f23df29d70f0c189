"""PPO alone against PPO + sparse teacher guidance, same seeds and budget: success against steps.

Both arms run the same PPO update (``GuidedPPO``); "PPO alone" has a query cap of 0, so the only
difference is the guidance.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error
from vla0_data.jumpstart.guidance import GuidanceSchedule, ScheduleConfig, Teacher, TeacherAdapter

ENVS = ("reach",)


@dataclass(frozen=True)
class JumpstartConfig:
    env: str = "reach"
    steps: int = 60_000  # environment steps per run
    seeds: tuple[int, ...] = (0, 1, 2)
    n_envs: int = 8
    n_steps: int = 64  # per environment per rollout
    batch_size: int = 128
    n_epochs: int = 5
    learning_rate: float = 3e-4
    target_success: float = 0.6
    success_window: int = 50  # episodes in the moving success rate
    image: bool = False  # render the camera for the teacher (a VLA needs it; the script does not)
    image_size: int = 64  # the camera's side in pixels (a trained policy's: its shards')
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)

    def __post_init__(self) -> None:
        if self.env not in ENVS:
            raise Vla0Error(f"unknown environment {self.env!r}; available: {', '.join(ENVS)}")
        if self.steps < 1 or not self.seeds:
            raise Vla0Error(
                f"need at least one seed and one step, got {len(self.seeds)} seeds, {self.steps} steps"
            )


def make_env(cfg: JumpstartConfig, seed: int) -> Any:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from vla0_data.jumpstart.env import ReachEnv

    venv = DummyVecEnv([partial(ReachEnv, image_size=cfg.image_size) for _ in range(cfg.n_envs)])
    venv.seed(seed)
    return venv


def success_curve(successes: list[tuple[int, bool]], window: int) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps, moving success rate over the last ``window`` episodes) at each episode's end."""
    if not successes:
        return np.zeros(0, int), np.zeros(0)
    t = np.array([s[0] for s in successes])
    ok = np.array([s[1] for s in successes], dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(ok)])
    idx = np.arange(1, len(ok) + 1)
    lo = np.maximum(idx - window, 0)
    return t, (c[idx] - c[lo]) / (idx - lo)


def steps_to(t: np.ndarray, rate: np.ndarray, target: float, min_episodes: int) -> int | None:
    hit = np.nonzero((rate >= target) & (np.arange(len(rate)) + 1 >= min_episodes))[0]
    return int(t[hit[0]]) if len(hit) else None


def run_one(cfg: JumpstartConfig, seed: int, teacher: Teacher | None) -> dict[str, Any]:
    """One PPO run; ``teacher=None`` is PPO alone."""
    import time

    import torch

    from vla0_data.jumpstart.ppo import GuidedPPO, TeacherCallback

    start = time.perf_counter()
    torch.manual_seed(seed)
    sched_cfg = cfg.schedule if teacher is not None else replace(cfg.schedule, cap=0.0, coef=0.0)
    schedule = GuidanceSchedule(sched_cfg)
    env = make_env(cfg, seed)
    scale = env.get_attr("action_scale", indices=[0])[0]
    adapter = TeacherAdapter(teacher or (lambda obs: np.zeros((1, len(scale)))), scale)
    model = GuidedPPO(
        "MlpPolicy",
        env,
        schedule=schedule,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    cb = TeacherCallback(adapter, schedule, image=cfg.image)
    model.learn(total_timesteps=cfg.steps, callback=cb)
    env.close()
    wall = time.perf_counter() - start
    t, rate = success_curve(cb.successes, cfg.success_window)
    return {
        "seed": seed,
        "guided": teacher is not None,
        "timesteps": int(model.num_timesteps),
        "episodes": len(cb.successes),
        "final_success": float(rate[-1]) if len(rate) else 0.0,
        "steps_to_target": steps_to(t, rate, cfg.target_success, min(cfg.success_window, 20)),
        "steps_to_80": steps_to(t, rate, 0.8, min(cfg.success_window, 20)),
        "teacher_queries": cb.total_queries,
        "query_share": cb.total_queries / cb.total_steps if cb.total_steps else 0.0,
        "teacher_failures": dict(sorted(cb.failures.items())),
        "wall_seconds": wall,
        "teacher_seconds": cb.teacher_seconds,
        "teacher_wall_share": cb.teacher_seconds / wall if wall > 0 else 0.0,
        "curve": {"timesteps": t.tolist(), "success": rate.tolist()},
        "schedule_log": schedule.log,
        "directional": [{"update": u, "coef": c, "loss": v} for u, c, v in model.aux_history],
    }


def compare(
    cfg: JumpstartConfig,
    teacher_factory: Callable[[int], Teacher],
    teacher_name: str = "scripted",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    runs = []
    for seed in cfg.seeds:
        for guided in (False, True):
            if progress:
                progress(f"seed {seed}: {'PPO + guidance' if guided else 'PPO alone'}")
            runs.append(run_one(cfg, seed, teacher_factory(seed) if guided else None))

    alone = summarize([r for r in runs if not r["guided"]], cfg.steps)
    guided = summarize([r for r in runs if r["guided"]], cfg.steps)
    report = {
        "version": 1,
        "teacher": teacher_name,
        "config": _config_dict(cfg),
        "ppo": alone,
        "ppo_guided": guided,
        "steps_ratio_guided_over_alone": guided["steps_to_target_median"] / alone["steps_to_target_median"],
        "runs": runs,
    }
    from vla0_data.io.schemas import validate

    validate(report, "jumpstart", "jumpstart report")
    return report


def summarize(runs: list[dict[str, Any]], budget: int) -> dict[str, Any]:
    """One arm's runs: how many reached the target, the median and mean steps to it (a run that
    never reaches it counts as the whole budget: a lower bound on its need), the same for 80 %,
    final success, and how much the teacher was asked, failed and cost."""
    reached = [r["steps_to_target"] for r in runs if r["steps_to_target"] is not None]
    censored = [r["steps_to_target"] if r["steps_to_target"] is not None else budget for r in runs]
    censored80 = [r["steps_to_80"] if r["steps_to_80"] is not None else budget for r in runs]
    return {
        "runs": len(runs),
        "reached_target": len(reached),
        "steps_to_target_median": float(np.median(censored)),
        "steps_to_target_mean": float(np.mean(censored)),
        "reached_80": sum(r["steps_to_80"] is not None for r in runs),
        "steps_to_80_median": float(np.median(censored80)),
        "final_success_mean": float(np.mean([r["final_success"] for r in runs])),
        "query_share_max": max(r["query_share"] for r in runs),
        "teacher_queries": sum(r["teacher_queries"] for r in runs),
        "teacher_failures": sum(sum(r["teacher_failures"].values()) for r in runs),
        "teacher_wall_share_mean": float(np.mean([r["teacher_wall_share"] for r in runs])),
    }


def _config_dict(cfg: JumpstartConfig) -> dict[str, Any]:
    d = asdict(cfg)
    d["seeds"] = list(cfg.seeds)
    return d


def plot_curves(report: dict[str, Any], path: str | os.PathLike[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for guided, colour, label in ((False, "tab:blue", "PPO alone"), (True, "tab:orange", "PPO + guidance")):
        for k, r in enumerate(x for x in report["runs"] if x["guided"] == guided):
            ax.plot(
                r["curve"]["timesteps"],
                r["curve"]["success"],
                color=colour,
                lw=1.2,
                alpha=0.8,
                label=label if k == 0 else None,
            )
    ax.axhline(report["config"]["target_success"], color="grey", ls="--", lw=0.8, label="target")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"success rate (last {report['config']['success_window']} episodes)")
    ax.set_title(
        f"reach: teacher {report['teacher']}, "
        f"steps to target guided/alone {report['steps_ratio_guided_over_alone']:.2f}"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    from vla0_data.io.durable import written

    try:
        with written(path) as tmp:
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
