"""Replay an action sequence on a simulated arm, from a given initial state.

Actions become position-actuator targets: absolute joint positions, integrated joint deltas, or
end-effector delta poses solved by differential IK. The gripper dimension is absolute in every
mode. Contacts are off: the replay measures what the actions do to the arm, not what the arm
bumps into. Physics runs at a timestep that divides the control period exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from vla0_data.errors import Vla0Error
from vla0_data.sim.ik import rpy_matrix, solve_ik
from vla0_data.sim.robot import Actuator, Arm, _mujoco
from vla0_data.sim.units import LINEAR_UNITS, scale_offset, to_joint, to_joint_delta

ActionKind = Literal["absolute", "delta", "ee_delta"]
MAX_TIMESTEP = 0.002


@dataclass(frozen=True)
class Trajectory:
    joints: np.ndarray  # (T, J) positions of the driven joints after each control step
    ee_pos: np.ndarray  # (T, 3) metres
    ee_rot: np.ndarray  # (T, 3, 3)
    targets: np.ndarray  # (T, J) commanded positions
    lever: np.ndarray  # (J,) largest distance from each joint axis to the end-effector seen (m)


@dataclass(frozen=True)
class Drive:
    """How the dimensions of an action vector drive the arm."""

    kind: ActionKind
    joints: tuple[Actuator, ...]  # the arm joints driven (for ee_delta: every arm joint but the gripper)
    dims: tuple[int, ...]  # the action dimension driving each joint (absolute/delta)
    units: tuple[str, ...]  # per action dimension
    gripper: Actuator | None = None
    gripper_dim: int = -1
    gripper_invert: bool = False

    @property
    def all_joints(self) -> tuple[Actuator, ...]:
        return self.joints + ((self.gripper,) if self.gripper is not None else ())

    @property
    def inverts(self) -> np.ndarray:
        """Per joint of ``all_joints``: whether its dimension is flipped over the joint's range."""
        return np.array([False] * len(self.joints) + ([self.gripper_invert] if self.gripper else []))

    @property
    def joint_dims(self) -> tuple[int, ...]:
        """The action dimension driving each joint of ``all_joints`` (absolute/delta only)."""
        return self.dims + ((self.gripper_dim,) if self.gripper is not None else ())


def make_drive(
    arm: Arm,
    kind: ActionKind,
    mapped: list[Actuator] | None,
    units: tuple[str, ...],
    gripper_name: str = "gripper",
    gripper_invert: bool = False,
    names: tuple[str, ...] = (),
) -> Drive:
    """``mapped``: the actuator of each dimension (absolute/delta). For ``ee_delta`` the
    dimensions are dx dy dz [droll dpitch dyaw] [gripper]."""
    if kind in ("absolute", "delta"):
        assert mapped is not None
        g = [i for i, a in enumerate(mapped) if a.name == gripper_name or a.joint == gripper_name]
        gi = g[0] if g else -1
        arm_idx = tuple(i for i in range(len(mapped)) if i != gi)
        return Drive(
            kind,
            tuple(mapped[i] for i in arm_idx),
            arm_idx,
            units,
            mapped[gi] if gi >= 0 else None,
            gi,
            gripper_invert,
        )
    if kind != "ee_delta":
        raise Vla0Error(f"unknown action kind {kind!r}; use absolute, delta or ee_delta")
    d = len(units)
    gi = names.index(gripper_name) if gripper_name in names else (d - 1 if d in (4, 7) else -1)
    pose_dims = d - (1 if gi >= 0 else 0)
    if pose_dims not in (3, 6):
        raise Vla0Error(
            f"ee_delta actions need 3 or 6 pose dimensions (+ gripper), "
            f"got {d} dimensions ({', '.join(names)})"
        )
    try:
        hand = arm.actuator(gripper_name)
    except Vla0Error:
        hand = None
    gripper = hand if gi >= 0 else None
    joints = tuple(a for a in arm.actuators if a is not hand)  # IK never moves the gripper
    for k in range(pose_dims):
        u = units[k]
        ok = LINEAR_UNITS if k < 3 else ("rad", "deg")
        if u not in ok:
            raise Vla0Error(
                f"ee_delta dimension {k} ({names[k] if names else k}) has unit {u!r}; use {'/'.join(ok)}"
            )
    return Drive("ee_delta", joints, tuple(range(pose_dims)), units, gripper, gi, gripper_invert)


def control_substeps(arm: Arm, fps: float) -> int:
    """Set the model's timestep to divide 1/fps exactly; return the substeps per control step."""
    k = max(1, math.ceil(1.0 / (fps * MAX_TIMESTEP)))
    arm.model.opt.timestep = 1.0 / (fps * k)
    return k


def replay(arm: Arm, drive: Drive, actions: np.ndarray, q0: np.ndarray, fps: float) -> Trajectory:
    """Run ``actions`` (T, D) at ``fps`` from joint positions ``q0`` (of ``drive.all_joints``)."""
    mj = _mujoco()
    m = arm.model
    actions = np.asarray(actions, dtype=np.float64)
    sub = control_substeps(arm, fps)
    m.opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
    data = arm.data()
    joints = drive.all_joints
    qadr = [j.qpos for j in joints]
    data.qpos[qadr] = q0
    mj.mj_forward(m, data)
    for a in arm.actuators:  # actuators the actions do not drive hold their initial position
        data.ctrl[a.index] = data.qpos[a.qpos]
    targets = _targets(arm, drive, actions, np.asarray(q0, dtype=np.float64))
    t_len, n_j = len(actions), len(joints)
    out_q = np.zeros((t_len, n_j))
    out_p = np.zeros((t_len, 3))
    out_r = np.zeros((t_len, 3, 3))
    lever = arm.lever_arms(data, list(joints))
    ctrl_idx = [j.index for j in joints]
    lo = m.actuator_ctrlrange[ctrl_idx, 0]
    hi = m.actuator_ctrlrange[ctrl_idx, 1]
    limited = m.actuator_ctrllimited[ctrl_idx].astype(bool)
    for t in range(t_len):
        c = targets[t]
        data.ctrl[ctrl_idx] = np.where(limited, np.clip(c, lo, hi), c)
        mj.mj_step(m, data, nstep=sub)
        out_q[t] = data.qpos[qadr]
        out_p[t], out_r[t] = arm.ee_pose(data)
        lever = np.maximum(lever, arm.lever_arms(data, list(joints)))
    return Trajectory(out_q, out_p, out_r, targets, lever)


def _targets(arm: Arm, drive: Drive, actions: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """(T, J) joint targets of ``drive.all_joints`` for every control step."""
    joints = drive.all_joints
    lo = np.array([j.lo for j in joints])
    hi = np.array([j.hi for j in joints])
    n_arm = len(drive.joints)
    if drive.kind == "absolute":
        return absolute_targets(drive, actions)
    out = np.zeros((len(actions), len(joints)))
    if drive.gripper is not None:  # absolute in every mode
        g = drive.gripper
        out[:, -1] = to_joint(
            actions[:, [drive.gripper_dim]],
            (drive.units[drive.gripper_dim],),
            np.array([g.lo]),
            np.array([g.hi]),
            np.array([drive.gripper_invert]),
        )[:, 0]
    dims = list(drive.dims)
    units = tuple(drive.units[d] for d in dims)
    if drive.kind == "delta":
        steps = to_joint_delta(actions[:, dims], units, lo[:n_arm], hi[:n_arm])
        out[:, :n_arm] = q0[:n_arm] + np.cumsum(steps, axis=0)
    else:
        out[:, :n_arm] = _ee_targets(arm, drive, actions, q0[:n_arm])
    return out


def absolute_targets(drive: Drive, actions: np.ndarray) -> np.ndarray:
    """(T, J) targets of ``drive.all_joints`` from absolute actions (T, D)."""
    joints = drive.all_joints
    dims = list(drive.joint_dims)
    return to_joint(
        actions[:, dims],
        tuple(drive.units[d] for d in dims),
        np.array([j.lo for j in joints]),
        np.array([j.hi for j in joints]),
        drive.inverts,
    )


def _ee_targets(arm: Arm, drive: Drive, actions: np.ndarray, q0: np.ndarray) -> np.ndarray:
    mj = _mujoco()
    scratch: Any = arm.data()
    joints = list(drive.joints)
    scratch.qpos[[j.qpos for j in joints]] = q0
    mj.mj_kinematics(arm.model, scratch)
    pos, rot = arm.ee_pose(scratch)
    scale = np.array([scale_offset(drive.units[k], 0.0, 1.0)[0] for k in drive.dims])
    q = q0.copy()
    out = np.zeros((len(actions), len(joints)))
    six = len(drive.dims) == 6
    for t, a in enumerate(actions):
        delta = a[list(drive.dims)] * scale
        pos = pos + delta[:3]
        if six:
            rot = rpy_matrix(delta[3:6]) @ rot
        q = solve_ik(arm, scratch, joints, q, pos, rot if six else None)
        out[t] = q
    return out
