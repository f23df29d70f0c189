"""Consistency checks that point at the cause when a validation fails. Pure numpy.

Three mistakes cost more than any quantisation: stats from another dataset (values clipped),
action dimensions in another order than the robot's actuators, and the wrong unit. Each check
returns findings with a level (``error`` fails the validation), a code and a message that names
the dimension and says what to change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vla0_data.core.stats import ActionStats
from vla0_data.sim.units import fits, plausible_units, scale_offset


@dataclass(frozen=True)
class Finding:
    level: str  # error | warning
    code: str
    message: str

    def to_dict(self) -> dict[str, str]:
        return {"level": self.level, "code": self.code, "message": self.message}


def check_stats(actions: np.ndarray, names: list[str], stats: ActionStats) -> list[Finding]:
    """Values outside the stats' range are clipped by the codec: the stats do not fit."""
    out = []
    if list(stats.names) != list(names):
        out.append(
            Finding(
                "error",
                "stats_names",
                f"the stats name dimensions {list(stats.names)}, the actions {list(names)}: "
                "the stats belong to another dataset or another dimension order",
            )
        )
    lo, hi = stats.min, stats.max
    tol = 1e-9 * np.maximum(1.0, np.abs(hi - lo))
    outside = ((actions < lo - tol) | (actions > hi + tol)).mean(axis=0)
    bad = [i for i in range(len(names)) if outside[i] > 0.001]
    if bad:
        detail = ", ".join(
            f"{names[i]} {100 * outside[i]:.1f}% "
            f"(values {actions[:, i].min():.4g}..{actions[:, i].max():.4g}, "
            f"stats {lo[i]:.4g}..{hi[i]:.4g})"
            for i in bad
        )
        out.append(
            Finding(
                "error",
                "out_of_stats_range",
                f"action values lie outside the stats range and are clipped when encoded: {detail}. "
                "The stats do not describe these actions: recompute them with `vla0-data stats` "
                "over the training recordings",
            )
        )
    span = actions.max(axis=0) - actions.min(axis=0)
    wide = [
        i for i in range(len(names)) if stats.range[i] > 0 and span[i] < 0.05 * stats.range[i] and span[i] > 0
    ]
    if wide:
        out.append(
            Finding(
                "warning",
                "stats_too_wide",
                "these episodes use under 5% of the stats range in "
                + ", ".join(names[i] for i in wide)
                + ": quantisation is coarser than it needs to be (stats from another dataset?)",
            )
        )
    return out


def check_units(
    actions: np.ndarray,
    names: list[str],
    units: tuple[str, ...],
    ranges: list[tuple[str, float, float]],
    dims: list[int],
    invert: list[bool],
) -> list[Finding]:
    """Absolute joint values must lie inside their joint's range in the declared unit."""
    out = []
    small = []
    for d, (joint, lo, hi), inv in zip(dims, ranges, invert, strict=True):
        v = actions[:, d]
        a, b = scale_offset(units[d], lo, hi, inv)
        share = fits(v * a + b, lo, hi)
        if share >= 0.99:
            span = float(np.ptp(v * a + b)) if len(v) else 0.0
            alt = [u for u in plausible_units(v, lo, hi) if u != units[d]]
            if np.ptp(v) > 1e-9 * max(1.0, float(np.abs(v).max())):  # a still joint says nothing about units
                small.append((names[d], span < 0.02 * (hi - lo), alt))
            continue
        alt = [u for u in plausible_units(v, lo, hi) if u != units[d]]
        hint = (
            f"the values fit the joint's range in {' or '.join(repr(u) for u in alt)}: set robot.units"
            if alt
            else "check the dimension order (robot.actuators) and the unit (robot.units)"
        )
        out.append(
            Finding(
                "error",
                "unit_mismatch" if alt else "out_of_joint_range",
                f"dimension {names[d]!r} (unit {units[d]!r}, driving {joint!r}): "
                f"{100 * (1 - share):.0f}% of its values ({v.min():.4g}..{v.max():.4g}) fall outside "
                f"the joint range [{lo:.3g}, {hi:.3g}] rad; {hint}",
            )
        )
    # The reverse mistake (radians declared as degrees) keeps every value in range but makes
    # every joint barely move, while another unit would make them move.
    if small and not out and all(tiny and alt for _, tiny, alt in small):
        alts = sorted(set.intersection(*(set(alt) for _, _, alt in small))) or sorted(
            {u for *_, a in small for u in a}
        )
        out.append(
            Finding(
                "error",
                "unit_mismatch",
                f"in the declared unit(s) {sorted(set(units))} no joint moves more than 2% of its range; the "
                f"values look like {' or '.join(repr(u) for u in alts)}: set robot.units",
            )
        )
    return out


def check_order(
    actions: np.ndarray,
    names: list[str],
    dims: list[int],
    joints: list[str],
    states: np.ndarray,
    state_cols: list[int],
) -> list[Finding]:
    """An absolute joint command follows its own joint's measured state more closely than any
    other joint's: if it follows another one better, the dimensions are in the wrong order.

    ``state_cols[k]`` is the state column of ``joints[k]`` (-1: not recorded)."""
    cols = [c for c in state_cols if c >= 0]
    if len(cols) < 2:
        return []
    s = states[:, cols]
    a = actions[:, dims]
    corr = _corr(a, s)  # (J, len(cols))
    col_of = {c: k for k, c in enumerate(cols)}
    wrong = []
    for k, d in enumerate(dims):
        own = col_of.get(state_cols[k])
        if own is None or not np.isfinite(corr[k]).any():
            continue
        best = int(np.nanargmax(corr[k]))
        if (
            best != own
            and corr[k, best] > 0.8
            and corr[k, best] - np.nan_to_num(corr[k, own], nan=-1.0) > 0.2
        ):
            other = joints[state_cols.index(cols[best])]
            wrong.append(
                f"{names[d]!r} drives {joints[k]!r} but follows the recorded state of {other!r} "
                f"(r = {corr[k, best]:.2f}, its own r = {np.nan_to_num(corr[k, own]):.2f})"
            )
    if not wrong:
        return []
    return [
        Finding(
            "error",
            "dimension_order",
            "the action dimensions look out of order: "
            + "; ".join(wrong)
            + ". Map dimensions to actuators with robot.actuators (or fix the names in the recording)",
        )
    ]


def _corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    na = np.linalg.norm(a, axis=0)
    nb = np.linalg.norm(b, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (a.T @ b) / np.outer(na, nb)
