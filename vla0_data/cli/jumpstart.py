"""``vla0-data jumpstart``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from vla0_data.cli._shared import writing
from vla0_data.cli._show import Table, out, say


def jumpstart(
    teacher: Annotated[
        str,
        typer.Option(
            "--teacher",
            help="'scripted' (IK with noise and lag) or a trained policy folder "
            "(then run beside PPO alone and the scripted teacher).",
        ),
    ] = "scripted",
    env: Annotated[str, typer.Option("--env", help="Environment: reach.")] = "reach",
    steps: Annotated[int, typer.Option("--steps", help="Environment steps per run.")] = 60_000,
    seeds: Annotated[
        int, typer.Option("--seeds", help="Seeds 0..K-1, each run with and without guidance.")
    ] = 3,
    target: Annotated[
        float, typer.Option("--target", help="Success rate whose step count is compared.")
    ] = 0.6,
    cap: Annotated[
        float, typer.Option("--cap", help="Largest share of rollout steps the teacher is asked on.")
    ] = 0.2,
    report: Annotated[Path | None, typer.Option("--report", help="Write the report JSON here.")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="Write the success curves (PNG) here.")] = None,
) -> None:
    """PPO alone vs PPO with a VLA-0 policy as a sparse, transient teacher (VLAJS)."""
    from vla0_data.cli.extras import require

    require("jumpstart", "torch", "gymnasium")
    from vla0_data.jumpstart.experiment import JumpstartConfig, compare, plot_curves
    from vla0_data.jumpstart.guidance import ScheduleConfig
    from vla0_data.jumpstart.teachers import teacher_factory

    factory, image_size = teacher_factory(teacher)
    cfg = JumpstartConfig(
        env=env,
        steps=steps,
        seeds=tuple(range(seeds)),
        target_success=target,
        image=image_size > 0,
        image_size=image_size or JumpstartConfig.image_size,
    )
    cfg = replace(cfg, schedule=replace(ScheduleConfig(), cap=cap))
    writing(report)
    progress = say
    if image_size:  # a trained policy: beside PPO alone and the scripted teacher, same seeds
        _three_arms(cfg, factory, teacher, report, plot, progress)
        return
    rep = compare(cfg, factory, teacher, progress=progress)
    t = Table(title=f"{env}: {steps} steps x {seeds} seeds, target success {target}")
    for col in ("", "reached target", "median steps to target", "final success", "max query share"):
        t.add_column(col, justify="right")
    for name, key in (("PPO alone", "ppo"), ("PPO + guidance", "ppo_guided")):
        r = rep[key]
        t.add_row(
            name,
            f"{r['reached_target']}/{r['runs']}",
            f"{r['steps_to_target_median']:.0f}",
            f"{r['final_success_mean']:.2f}",
            f"{r['query_share_max']:.3f}",
        )
    out.print(t)
    out.print(f"steps to target, guided / alone: {rep['steps_ratio_guided_over_alone']:.2f}")
    _write(rep, report, plot, plot_curves)


def _three_arms(cfg, factory, teacher: str, report: Path | None, plot: Path | None, progress) -> None:
    from vla0_data.io.schemas import validate
    from vla0_data.jumpstart.chain import ARMS, plot_arms, three_arms
    from vla0_data.jumpstart.teachers import ScriptedReachTeacher

    rep = three_arms(cfg, lambda seed: ScriptedReachTeacher(seed=seed), factory, progress) | {
        "teacher": teacher
    }
    validate(rep, "teacher_jumpstart", "three-arm jump-start report")
    t = Table(title=f"{cfg.env}: {cfg.steps} steps x {len(cfg.seeds)} seeds, teacher {teacher}")
    for col in ("", "reached 60/80 %", "median steps to 60 %", "to 80 %", "final success", "queries",
                "failed", "teacher time share"):  # fmt: skip
        t.add_column(col, justify="right")
    for arm in ARMS:
        r = rep["arms"][arm]
        t.add_row(
            arm,
            f"{r['reached_target']}/{r['reached_80']}/{r['runs']}",
            f"{r['steps_to_target_median']:.0f}",
            f"{r['steps_to_80_median']:.0f}",
            f"{r['final_success_mean']:.2f}",
            str(r["teacher_queries"]),
            str(r["teacher_failures"]),
            f"{r['teacher_wall_share_mean']:.2f}",
        )
    out.print(t)
    ratio = rep["steps_ratio_over_alone"]
    out.print(f"steps to target / alone: scripted {ratio['scripted']:.2f}, policy {ratio['policy']:.2f}")
    _write(rep, report, plot, plot_arms)


def _write(rep: dict, report: Path | None, plot: Path | None, draw) -> None:
    from vla0_data.io.jsonfile import write_json_atomic

    if report is not None:
        write_json_atomic(report, rep)
        out.print(f"wrote {report}")
    if plot is not None:
        draw(rep, plot)
        out.print(f"wrote {plot}")
