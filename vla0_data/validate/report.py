"""``vla0-data validate``'s report: what quantisation and decoding cost on a simulated arm.

For each episode, the actions are encoded with the shards' stats, H and B, decoded back,
temporally ensembled as at run time, and replayed in MuJoCo beside the original actions from the
same initial state (:mod:`~vla0_data.validate.sweep`), and so are a model's predictions when given
(:mod:`~vla0_data.validate.predicted`). The report (``schemas/validation.schema.json``) has one row
per B with joint, end-effector and gripper errors, the codec's own round-trip error and the
threshold the row is held to; consistency checks name the likely cause when stats, dimension
order or units are wrong.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vla0_data.sim.robot import load_arm
from vla0_data.validate import checks
from vla0_data.validate.inputs import ValidationInput
from vla0_data.validate.metrics import DYNAMICS_FACTOR
from vla0_data.validate.predicted import Predicted, predicted_row
from vla0_data.validate.replay import replay
from vla0_data.validate.sweep import Setup, Sweep, blame, initial_state, make_setup, state_cols

REPORT_VERSION = 1


def validate(
    inp: ValidationInput,
    bins_sweep: Sequence[int] = (),
    max_ee_error_mm: float | None = None,
    predictions: dict[int, list[str]] | None = None,
    plot: str | os.PathLike[str] | None = None,
    progress: Callable[[int], None] | None = None,
    max_predicted_ee_error_mm: float | None = None,
    max_undecoded_share: float = 0.0,
) -> dict[str, Any]:
    """The validation report (a dict following ``schemas/validation.schema.json``).

    Predictions get a verdict like the codec rows: they fail when their end-effector error
    exceeds ``max_predicted_ee_error_mm`` (by default the threshold derived for the shards' B,
    or ``max_ee_error_mm``) or when more than ``max_undecoded_share`` of them did not decode
    ``ok`` (a model that writes no valid string must not pass on a replay of fallbacks)."""
    arm = load_arm(inp.robot.model, inp.robot.ee_site)
    s = make_setup(inp, arm)
    sweep = Sweep(list(dict.fromkeys(int(b) for b in (bins_sweep or [inp.bins]))))
    all_actions = np.concatenate([e.actions for e in inp.episodes])
    findings = _findings(s, inp, all_actions)
    predicted = Predicted()
    first_plot: dict[str, Any] = {}
    for ep in inp.episodes:
        q0 = initial_state(s, inp, ep)
        ref = replay(arm, s.drive, ep.actions, q0, inp.fps)
        if not first_plot:
            first_plot = {"episode": ep.episode, "ref": ref, "decoded": {}, "ee": {}}
        plotted = first_plot if first_plot["episode"] == ep.episode else None
        sweep.add(s, inp, ep, ref, q0, plotted)
        if predictions is not None and ep.episode in predictions:
            predicted.add(s, inp, ep, predictions[ep.episode], ref, q0, plotted)
        if progress:
            progress(len(ep.actions))  # frames of this episode replayed
    rows = sweep.rows(inp.names, max_ee_error_mm)
    report: dict[str, Any] = {
        "version": REPORT_VERSION,
        "source": inp.source,
        "robot": {
            "model": inp.robot.model,
            "path": str(arm.path),
            "action": inp.robot.action,
            "end_effector": arm.ee_name,
            "mapping": _mapping(s, inp),
        },
        "fps": inp.fps,
        "horizon": inp.horizon,
        "episodes": [e.episode for e in inp.episodes],
        "frames": int(sum(len(e.actions) for e in inp.episodes)),
        "threshold": {
            "ee_max_mm": max_ee_error_mm,
            "source": "option" if max_ee_error_mm is not None else "derived",
            "rule": (
                "derived per row: sum over joints of the quantisation step (range/(2B), in joint units) "
                f"times the joint's largest distance to the end-effector, times {DYNAMICS_FACTOR} for the "
                "servos' overshoot (times the frame count for integrated deltas)"
            ),
        },
        "rows": rows,
        "checks": [f.to_dict() for f in findings],
    }
    pred_failures: list[str] = []
    pred_rows, statuses = predicted.rows, predicted.statuses
    if predictions is not None and not pred_rows:
        pred_failures.append(
            f"no predictions for the validated episode(s) {[e.episode for e in inp.episodes]}; "
            f"the predictions hold episode(s) {sorted(predictions)}"
        )
    if pred_rows:
        pred = predicted_row(
            pred_rows, statuses, max_predicted_ee_error_mm, max_ee_error_mm, max_undecoded_share
        )
        report["predicted"] = pred
        if pred["ee_max_mm"] > pred["threshold_mm"]:
            pred_failures.append(
                f"predictions: end-effector error {pred['ee_max_mm']:.3g} mm exceeds the threshold "
                f"{pred['threshold_mm']:.3g} mm"
            )
        if pred["undecoded_share"] > max_undecoded_share:
            bad = {k: v for k, v in statuses.items() if k != "ok"}
            pred_failures.append(
                f"predictions: {sum(bad.values())} of {sum(statuses.values())} did not decode ok ({bad}); "
                f"at most a share of {max_undecoded_share:g} may (--max-undecoded-share)"
            )
    failed_rows = [r["bins"] for r in rows if not r["pass"]]
    errors = [f for f in findings if f.level == "error"]
    report["passed"] = not failed_rows and not errors and not pred_failures
    report["failures"] = (
        [f.message for f in errors]
        + [
            f"B = {r['bins']}: end-effector error {r['ee_max_mm']:.3g} mm exceeds the threshold "
            f"{r['threshold_mm']:.3g} mm" + blame(r, inp.names)
            for r in rows
            if not r["pass"]
        ]
        + pred_failures
    )
    if plot is not None and first_plot:
        from vla0_data.validate.plot import plot_validation

        plot_validation(first_plot, s.joint_names, plot)
        report["plot"] = str(plot)
    from vla0_data.io.schemas import validate as check_schema

    check_schema(report, "validation", "validation report")
    return report


def _findings(s: Setup, inp: ValidationInput, actions: np.ndarray) -> list[checks.Finding]:
    out = checks.check_stats(actions, list(inp.names), inp.stats)
    d = s.drive
    if d.kind == "absolute":
        dims = list(d.joint_dims)
        ranges = [(j.name, j.lo, j.hi) for j in d.all_joints]
        out += checks.check_units(actions, list(inp.names), d.units, ranges, dims, list(d.inverts))
        states = [e.states for e in inp.episodes]
        if all(st is not None and len(st) for st in states):
            out += checks.check_order(
                actions,
                list(inp.names),
                dims,
                [j.name for j in d.all_joints],
                np.concatenate(states),
                state_cols(s, inp),
            )
    return out


def _mapping(s: Setup, inp: ValidationInput) -> list[dict[str, Any]]:
    d = s.drive
    if d.kind == "ee_delta":
        labels = ("x", "y", "z", "roll", "pitch", "yaw")
        out = [{"dim": inp.names[k], "target": f"ee.{labels[k]}", "unit": d.units[k]} for k in d.dims]
    else:
        out = [
            {"dim": inp.names[i], "target": j.name, "unit": d.units[i]}
            for i, j in zip(d.dims, d.joints, strict=True)
        ]
    if d.gripper is not None:
        out.append(
            {"dim": inp.names[d.gripper_dim], "target": d.gripper.name, "unit": d.units[d.gripper_dim]}
        )
    return out
