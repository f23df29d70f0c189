"""Differential inverse kinematics: damped least squares on the end-effector pose.

Used to drive end-effector delta actions and to script the sample's pick-and-place. Runs on a
scratch ``MjData`` (kinematics only), so it never disturbs a simulation in progress.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vla0_data.sim.robot import Actuator, Arm


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) that turns ``current`` into ``target``."""
    r = target @ current.T
    angle = np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.linalg.norm(axis)
    if s < 1e-9:
        return np.zeros(3)
    return axis / s * angle


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation from roll, pitch, yaw (extrinsic x, y, z)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def solve_ik(
    arm: Arm,
    scratch: Any,
    joints: list[Actuator],
    q_init: np.ndarray,
    target_pos: np.ndarray,
    target_rot: np.ndarray | None = None,
    iters: int = 40,
    damping: float = 1e-3,
    rot_weight: float = 0.3,
    tol: float = 1e-5,
) -> np.ndarray:
    """Joint positions (of ``joints``) that put the end-effector at the target, from ``q_init``.

    With fewer than six joints the orientation is met in the least-squares sense, weighted by
    ``rot_weight`` (metres per radian). Results are clipped to the joint ranges.
    """
    import mujoco

    m = arm.model
    q = np.array(q_init, dtype=np.float64)
    lo = np.array([j.lo for j in joints])
    hi = np.array([j.hi for j in joints])
    qadr = [j.qpos for j in joints]
    dadr = [j.dof for j in joints]
    for _ in range(iters):
        scratch.qpos[qadr] = q
        mujoco.mj_kinematics(m, scratch)
        mujoco.mj_comPos(m, scratch)
        pos, rot = arm.ee_pose(scratch)
        err = target_pos - pos
        jac = arm.ee_jacobian(scratch)[:, dadr]
        if target_rot is not None:
            err = np.concatenate([err, rot_weight * rotation_error(rot, target_rot)])
            jac = np.vstack([jac[:3], rot_weight * jac[3:]])
        else:
            jac = jac[:3]
        if np.linalg.norm(err) < tol:
            break
        dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(len(err)), err)
        q = np.clip(q + dq, lo, hi)
    return q
