"""Action units to simulator joint units (radians or metres), and back. Pure numpy.

``rad``/``deg`` are absolute; ``m100``, ``pct`` and ``unit`` are LeRobot-style normalised
positions over a joint's range (-100..100, 0..100, 0..1).
"""

from __future__ import annotations

import numpy as np

from vla0_data.errors import Vla0Error

JOINT_UNITS = ("rad", "deg", "m100", "pct", "unit")
LINEAR_UNITS = ("m", "mm")
_NORMALISED = {"m100": (-100.0, 100.0), "pct": (0.0, 100.0), "unit": (0.0, 1.0)}


def per_dim_units(units: tuple[str, ...], dims: int) -> tuple[str, ...]:
    if len(units) == 1:
        return units * dims
    if len(units) != dims:
        raise Vla0Error(
            f"robot.units has {len(units)} entries for {dims} action dimensions: give 1 or {dims}"
        )
    return tuple(units)


def scale_offset(unit: str, lo: float, hi: float, invert: bool = False) -> tuple[float, float]:
    """(a, b) with joint = a * value + b."""
    if unit == "rad" or unit == "m":
        a, b = 1.0, 0.0
    elif unit == "deg":
        a, b = np.pi / 180.0, 0.0
    elif unit == "mm":
        a, b = 1e-3, 0.0
    elif unit in _NORMALISED:
        u0, u1 = _NORMALISED[unit]
        a = (hi - lo) / (u1 - u0)
        b = lo - a * u0
    else:
        raise Vla0Error(f"unknown unit {unit!r}; use one of {', '.join(JOINT_UNITS + LINEAR_UNITS)}")
    if invert:  # mirror over the joint range: lo <-> hi
        a, b = -a, lo + hi - b
    return a, b


def to_joint(
    values: np.ndarray,
    units: tuple[str, ...],
    lo: np.ndarray,
    hi: np.ndarray,
    invert: np.ndarray | None = None,
) -> np.ndarray:
    """(T, D) action values -> joint positions, one unit per dimension."""
    a, b = _affine(units, lo, hi, invert)
    return np.asarray(values, dtype=np.float64) * a + b


def to_joint_delta(values: np.ndarray, units: tuple[str, ...], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Deltas scale but do not shift."""
    a, _ = _affine(units, lo, hi, None)
    return np.asarray(values, dtype=np.float64) * a


def _affine(units, lo, hi, invert) -> tuple[np.ndarray, np.ndarray]:
    inv = np.zeros(len(units), bool) if invert is None else invert
    ab = np.array([scale_offset(u, lo[i], hi[i], bool(inv[i])) for i, u in enumerate(units)])
    return ab[:, 0], ab[:, 1]


def fits(values_joint: np.ndarray, lo: float, hi: float, margin: float = 0.05) -> float:
    """Share of values inside the joint range widened by ``margin`` of its width."""
    w = (hi - lo) * margin
    v = np.asarray(values_joint)
    return float(np.mean((v >= lo - w) & (v <= hi + w))) if v.size else 1.0


def plausible_units(values: np.ndarray, lo: float, hi: float) -> list[str]:
    """Joint units under which a dimension's values lie in the joint range and move a visible
    part of it: how a unit mismatch is told apart from a bad recording."""
    out = []
    v = np.asarray(values, dtype=np.float64)
    for unit in JOINT_UNITS:
        u0u1 = _NORMALISED.get(unit)
        if u0u1 is not None and (v.min() < u0u1[0] - 1e-6 or v.max() > u0u1[1] + 1e-6):
            continue
        a, b = scale_offset(unit, lo, hi)
        j = v * a + b
        span = float(j.max() - j.min()) if j.size else 0.0
        if fits(j, lo, hi) >= 0.99 and span >= 0.02 * (hi - lo):
            out.append(unit)
    return out
