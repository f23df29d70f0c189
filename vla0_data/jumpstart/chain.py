"""The two seeds joined: a VLA-0 policy trained on reach demonstrations, measured alone in the
reach environment, then used as the jump-start teacher beside the scripted one and PPO alone.

:func:`evaluate_policy` runs a policy closed loop (many environments in lockstep, one batched
model call per step), with temporal ensembling or executing the newest chunk's first action.
:func:`three_arms` runs PPO alone, PPO + the scripted teacher and PPO + the trained policy with
the same seeds and budget, and summarises each arm as ``compare`` does.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from vla0_data.jumpstart.experiment import JumpstartConfig, _config_dict, run_one, summarize
from vla0_data.jumpstart.guidance import Teacher

ARMS = ("ppo", "scripted", "policy")


def evaluate_policy(
    act: Callable[[list[dict[str, Any]]], list[np.ndarray]],
    episodes: int = 100,
    parallel: int = 20,
    seed: int = 10_000,
    image_size: int = 64,
    max_steps: int = 60,
) -> dict[str, Any]:
    """Success rate of ``act`` (teacher observations of the live environments -> one absolute
    joint-target vector each) over ``episodes`` episodes, ``parallel`` at a time."""
    from vla0_data.jumpstart.env import ReachEnv

    envs = [ReachEnv(image_size=image_size, max_steps=max_steps) for _ in range(min(parallel, episodes))]
    results: list[tuple[bool, int]] = []
    started = 0
    live: dict[int, int] = {}  # env index -> episode number
    for i, env in enumerate(envs):
        env.reset(seed=seed + started)
        live[i] = started
        started += 1
    while live:
        idx = sorted(live)
        targets = act([envs[i].teacher_observation() | {"env": live[i]} for i in idx])
        for i, target in zip(idx, targets, strict=True):
            env = envs[i]
            a = np.clip((np.asarray(target, dtype=np.float64) - env.q_target) / env.action_scale, -1, 1)
            if not np.isfinite(a).all():
                a = np.zeros_like(env.q_target)  # an undecodable answer: hold still
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                results.append((bool(term), env.t))
                if started < episodes:
                    env.reset(seed=seed + started)
                    live[i] = started
                    started += 1
                else:
                    del live[i]
    for env in envs:
        env.close()
    ok = [s for s, _ in results]
    return {
        "episodes": len(results),
        "success_rate": float(np.mean(ok)),
        "mean_steps": float(np.mean([t for _, t in results])),
    }


def policy_actor(
    run: str | os.PathLike[str], ensemble: bool
) -> Callable[[list[dict[str, Any]]], list[np.ndarray]]:
    """A trained run folder as an actor: one batched query per step; with ``ensemble`` each
    episode's chunks are averaged by the official temporal ensembling, else the newest chunk's
    first action is executed."""
    from vla0_data.core.ensemble import TemporalEnsembler
    from vla0_data.train.policy import Vla0Policy

    policy = Vla0Policy.from_pretrained(run)
    camera = policy.cameras[0]
    ensemblers: dict[int, TemporalEnsembler] = {}

    def act(observations: list[dict[str, Any]]) -> list[np.ndarray]:
        preds = policy.predict_batch(
            [{camera: o["image"]} for o in observations], [str(o["instruction"]) for o in observations]
        )
        out = []
        for o, p in zip(observations, preds, strict=True):
            chunk = np.asarray(p.actions, dtype=np.float64)
            if not ensemble:
                out.append(chunk[0])
                continue
            e = ensemblers.setdefault(
                int(o["env"]), TemporalEnsembler(policy.codec.horizon, policy.codec.dims, "official")
            )
            out.append(e.step(chunk) if np.isfinite(chunk).all() else np.full(chunk.shape[1], np.nan))
        return out

    return act


def random_actor(seed: int = 0) -> Callable[[list[dict[str, Any]]], list[np.ndarray]]:
    """Uniform random joint increments (the reference a policy must beat)."""
    rng = np.random.default_rng(seed)
    from vla0_data.jumpstart.env import ReachEnv

    scale = ReachEnv().action_scale

    def act(observations: list[dict[str, Any]]) -> list[np.ndarray]:
        return [np.asarray(o["joints"]) + rng.uniform(-1, 1, len(scale)) * scale for o in observations]

    return act


def three_arms(
    cfg: JumpstartConfig,
    scripted: Callable[[int], Teacher],
    policy: Callable[[int], Teacher],
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """PPO alone, with the scripted teacher, with the trained policy: same seeds, same budget."""
    runs = []
    for seed in cfg.seeds:
        for arm, factory, image in (
            ("ppo", None, False),
            ("scripted", scripted, False),
            ("policy", policy, True),
        ):
            if progress:
                progress(f"seed {seed}: {arm}")
            r = run_one(replace(cfg, image=image), seed, factory(seed) if factory else None)
            runs.append(r | {"arm": arm})
    arms = {a: summarize([r for r in runs if r["arm"] == a], cfg.steps) for a in ARMS}
    base = arms["ppo"]["steps_to_target_median"]
    return {
        "version": 1,
        "config": _config_dict(cfg),
        "arms": arms,
        "steps_ratio_over_alone": {a: arms[a]["steps_to_target_median"] / base for a in ARMS[1:]},
        "runs": runs,
    }


def plot_arms(report: dict[str, Any], path: str | os.PathLike[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"ppo": "tab:blue", "scripted": "tab:green", "policy": "tab:orange"}
    labels = {"ppo": "PPO alone", "scripted": "PPO + scripted teacher", "policy": "PPO + trained VLA-0"}
    fig, ax = plt.subplots(figsize=(7, 4))
    for arm in ARMS:
        for k, r in enumerate(x for x in report["runs"] if x["arm"] == arm):
            ax.plot(r["curve"]["timesteps"], r["curve"]["success"], color=colours[arm], lw=1.2,
                    alpha=0.8, label=labels[arm] if k == 0 else None)  # fmt: skip
    ax.axhline(report["config"]["target_success"], color="grey", ls="--", lw=0.8, label="target")
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"success rate (last {report['config']['success_window']} episodes)")
    ratio = report["steps_ratio_over_alone"]
    ax.set_title(
        f"reach: steps to target / alone: scripted {ratio['scripted']:.2f}, VLA-0 {ratio['policy']:.2f}"
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    from vla0_data.io.durable import written

    try:
        with written(path) as tmp:
            fig.savefig(tmp, dpi=80, format="png")
    finally:
        plt.close(fig)


def evaluate_run(
    run: str | os.PathLike[str], episodes: int = 100, parallel: int = 20, max_steps: int = 60
) -> dict[str, Any]:
    """A trained run folder alone in the reach environment, with and without temporal
    ensembling, beside a random policy on the same episodes (``schemas/policy_eval.schema.json``)."""
    import time

    from vla0_data.jumpstart.teachers import check_action_space
    from vla0_data.shards.manifest import RUN_MANIFEST, read_manifest_file

    check_action_space(run)
    size = read_manifest_file(os.path.join(run, RUN_MANIFEST)).tile[0]
    t0 = time.perf_counter()
    kw = dict(episodes=episodes, parallel=parallel, image_size=size, max_steps=max_steps)
    doc = {
        "version": 1,
        "run": str(run),
        "episodes": episodes,
        "ensembling": evaluate_policy(policy_actor(run, ensemble=True), **kw),
        "no_ensembling": evaluate_policy(policy_actor(run, ensemble=False), **kw),
        "random": evaluate_policy(random_actor(), **kw),
        "seconds": time.perf_counter() - t0,
    }
    from vla0_data.io.schemas import validate

    validate(doc, "policy_eval", "policy evaluation")
    return doc


def main(argv: list[str] | None = None) -> None:
    """``python -m vla0_data.jumpstart.chain RUN [--episodes N] [--report FILE]``."""
    import argparse
    import sys

    from vla0_data.errors import Vla0Error
    from vla0_data.io.jsonfile import write_json_atomic

    ap = argparse.ArgumentParser(prog="python -m vla0_data.jumpstart.chain", description=evaluate_run.__doc__)
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--report")
    args = ap.parse_args(argv)
    try:
        doc = evaluate_run(args.run, args.episodes)
    except Vla0Error as e:
        print(f"vla0-data: error: {e}", file=sys.stderr)
        sys.exit(2)
    for k in ("ensembling", "no_ensembling", "random"):
        r = doc[k]
        print(
            f"{k:>14}: success {r['success_rate']:.2f} over {r['episodes']} episodes, "
            f"mean {r['mean_steps']:.1f} steps"
        )
    if args.report:
        write_json_atomic(args.report, doc)
        print(f"wrote {args.report}")


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
