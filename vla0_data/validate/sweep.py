"""The bins sweep: each episode's actions encoded with the stats, H and each B, decoded back,
ensembled as at run time and replayed beside the original actions; one report row per B with
its errors, the codec's round-trip error and the threshold the row is held to."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import ActionCodec
from vla0_data.core.ensemble import TemporalEnsembler
from vla0_data.sim.robot import Arm, map_dims, norm_name
from vla0_data.sim.units import per_dim_units, scale_offset
from vla0_data.validate.inputs import EpisodeActions, ValidationInput
from vla0_data.validate.metrics import DYNAMICS_FACTOR, compare, ee_bound_mm
from vla0_data.validate.replay import Drive, Trajectory, absolute_targets, make_drive, replay


def decode_round_trip(codec: ActionCodec, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a model that reproduced every chunk exactly would execute: encode every frame's chunk,
    decode it, ensemble the overlapping chunks. Returns the (T, D) actions and clipped counts."""
    chunks, _ = chunk_actions(actions, codec.horizon)
    q = codec.quantize(chunks)
    decoded, _ = codec.decode_array(codec.text_from_values(q.values))
    return ensemble(decoded), q.clipped


def ensemble(chunks: np.ndarray) -> np.ndarray:
    ens = TemporalEnsembler(chunks.shape[1], chunks.shape[2], weighting="official")
    return np.stack([ens.step(c) for c in chunks])


@dataclass
class Setup:
    arm: Arm
    drive: Drive
    joint_names: list[str]


def make_setup(inp: ValidationInput, arm: Arm) -> Setup:
    r = inp.robot
    units = per_dim_units(r.units, len(inp.names))
    mapped = map_dims(inp.names, arm, r.actuators) if r.action != "ee_delta" else None
    drive = make_drive(arm, r.action, mapped, units, r.gripper, r.gripper_invert, inp.names)
    return Setup(arm, drive, [j.name for j in drive.all_joints])


def initial_state(s: Setup, inp: ValidationInput, ep: EpisodeActions) -> np.ndarray:
    """The recorded state of the driven joints at the first frame when it is recorded; else the
    first absolute command; else the model's rest pose."""
    joints = s.drive.all_joints
    q0 = np.array([s.arm.model.qpos0[j.qpos] for j in joints], dtype=np.float64)
    cols = state_cols(s, inp)
    unit_of = _joint_units(s)
    if ep.states is not None and len(ep.states):
        for k, c in enumerate(cols):
            if c >= 0 and unit_of[k] is not None:
                a, b = scale_offset(unit_of[k], joints[k].lo, joints[k].hi, bool(s.drive.inverts[k]))
                q0[k] = ep.states[0, c] * a + b
        if all(c >= 0 for c in cols):
            return q0
    if s.drive.kind == "absolute":
        first = absolute_targets(s.drive, ep.actions[:1])[0]
        missing = [k for k, c in enumerate(cols) if c < 0 or ep.states is None]
        q0[missing] = first[missing]
    return q0


def _joint_units(s: Setup) -> list[str | None]:
    """The unit of the action dimension driving each joint (None for ee_delta arm joints)."""
    d = s.drive
    if d.kind != "ee_delta":
        return [d.units[i] for i in d.joint_dims]
    return [None] * len(d.joints) + ([d.units[d.gripper_dim]] if d.gripper is not None else [])


def state_cols(s: Setup, inp: ValidationInput) -> list[int]:
    """Column of the recorded state for each driven joint, by name (-1 when not recorded)."""
    by = {norm_name(n): i for i, n in enumerate(inp.state_names)}
    out = []
    for j in s.drive.all_joints:
        out.append(by.get(norm_name(j.name), by.get(norm_name(j.joint), -1)))
    return out


def _joint_steps(s: Setup, codec: ActionCodec) -> np.ndarray:
    """Quantisation step (bound) of each arm joint in joint units."""
    d = s.drive
    return np.array(
        [
            codec.bound[i] * abs(scale_offset(d.units[i], j.lo, j.hi)[0])
            for i, j in zip(d.dims, d.joints, strict=True)
        ]
    )


def row_threshold(s: Setup, codec: ActionCodec, traj: Trajectory, steps: int) -> float:
    d = s.drive
    if d.kind == "ee_delta":
        scale = np.array([scale_offset(d.units[k], 0.0, 1.0)[0] for k in d.dims[:3]])
        return float(1000.0 * DYNAMICS_FACTOR * steps * np.linalg.norm(codec.bound[list(d.dims[:3])] * scale))
    lever = traj.lever[: len(d.joints)]
    return ee_bound_mm(_joint_steps(s, codec), lever, steps if d.kind == "delta" else 1)


@dataclass
class Sweep:
    """Every episode's rows per B, gathered as the episodes are replayed."""

    bins: list[int]
    parts: dict[int, list[tuple[dict[str, Any], float, np.ndarray, np.ndarray, np.ndarray]]] = field(
        default_factory=dict
    )

    def add(
        self,
        s: Setup,
        inp: ValidationInput,
        ep: EpisodeActions,
        ref: Trajectory,
        q0: np.ndarray,
        plot: dict[str, Any] | None,
    ) -> None:
        """Replay ``ep`` decoded at every B beside ``ref``; ``plot`` (the plotted episode's, or
        None) gets each B's trajectory."""
        grip = s.drive.gripper is not None
        for b in self.bins:
            codec = ActionCodec(inp.stats, inp.horizon, b)
            dec, clipped = decode_round_trip(codec, ep.actions)
            traj = replay(s.arm, s.drive, dec, q0, inp.fps)
            metrics, ee = compare(ref, traj, s.joint_names, grip)
            thr = row_threshold(s, codec, ref, len(ep.actions))
            self.parts.setdefault(b, []).append(
                (metrics, thr, np.abs(dec - ep.actions).max(axis=0), clipped, codec.bound)
            )
            if plot is not None:
                plot["decoded"][b] = traj
                plot["ee"][b] = ee

    def rows(self, names: tuple[str, ...], override: float | None) -> list[dict[str, Any]]:
        return [bins_row(b, self.parts[b], names, override) for b in self.bins]


def aggregate(ms: list[dict[str, Any]], weights: list[int]) -> dict[str, Any]:
    w = np.asarray(weights, dtype=np.float64)
    out: dict[str, Any] = {}
    for k in ms[0]:
        if k == "joints":
            out[k] = {
                j: {
                    "max": max(m[k][j]["max"] for m in ms),
                    "mean": float(np.average([m[k][j]["mean"] for m in ms], weights=w)),
                }
                for j in ms[0][k]
            }
        elif "_max" in k:
            out[k] = max(m[k] for m in ms)
        else:
            out[k] = float(np.average([m[k] for m in ms], weights=w))
    return out


def bins_row(bins: int, parts: list, names: tuple[str, ...], override: float | None) -> dict[str, Any]:
    ms = [p[0] for p in parts]
    agg = aggregate(ms, [1] * len(ms))
    thr = override if override is not None else min(p[1] for p in parts)
    codec_err = np.max([p[2] for p in parts], axis=0)
    clipped = np.sum([p[3] for p in parts], axis=0)
    bound = parts[0][4]
    return {
        "bins": bins,
        **agg,
        "codec_max_error": dict(zip(names, codec_err.tolist(), strict=True)),
        "codec_bound": dict(zip(names, bound.tolist(), strict=True)),
        "codec_within_bound": bool(np.all(codec_err <= bound * (1 + 1e-9) + 1e-12)),
        "clipped": clipped.astype(int).tolist(),
        "threshold_mm": float(thr),
        "pass": bool(agg["ee_max_mm"] <= thr),
    }


def blame(row: dict[str, Any], names: tuple[str, ...]) -> str:
    clipped = {n: c for n, c in zip(names, row["clipped"], strict=True) if c}
    if clipped:
        dims = ", ".join(clipped)
        return f"; values were clipped to the stats range in {dims}: the stats do not fit the actions"
    return ""
