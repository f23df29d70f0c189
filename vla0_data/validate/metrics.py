"""What two replays of the same episode differ by, and how much they may. Pure numpy."""

from __future__ import annotations

from typing import Any

import numpy as np

from vla0_data.validate.replay import Trajectory

# Position servos can overshoot a changed target a little: the arm's response to a target
# difference of d may transiently exceed d. Measured on the embedded and SO-101 arms at B = 250..4000
# as at most ~1.2x; 1.5x leaves a margin without hiding a real problem (a wrong stats file or unit
# costs 10x and more).
DYNAMICS_FACTOR = 1.5


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T,) angle between rotation matrices (T, 3, 3), degrees."""
    r = np.einsum("tji,tjk->tik", a, b)
    c = (np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def compare(
    ref: Trajectory, other: Trajectory, joint_names: list[str], gripper: bool
) -> tuple[dict[str, Any], np.ndarray]:
    """Per-joint, end-effector and gripper error of ``other`` against ``ref``, and the (T,)
    end-effector error in mm over time.

    ``joint_names`` names the columns of ``joints``; with ``gripper`` the last one is the gripper,
    reported on its own and left out of ``joint_max``/``joint_mean``."""
    err = np.abs(ref.joints - other.joints)
    n_arm = err.shape[1] - (1 if gripper else 0)
    ee = np.linalg.norm(ref.ee_pos - other.ee_pos, axis=1) * 1000.0
    ori = rotation_angle_deg(ref.ee_rot, other.ee_rot)
    arm = err[:, :n_arm]
    out: dict[str, Any] = {
        "ee_max_mm": float(ee.max()) if len(ee) else 0.0,
        "ee_mean_mm": float(ee.mean()) if len(ee) else 0.0,
        "ori_max_deg": float(ori.max()) if len(ori) else 0.0,
        "ori_mean_deg": float(ori.mean()) if len(ori) else 0.0,
        "joint_max": float(arm.max()) if arm.size else 0.0,
        "joint_mean": float(arm.mean()) if arm.size else 0.0,
        "joints": {
            n: {"max": float(err[:, i].max()), "mean": float(err[:, i].mean())}
            for i, n in enumerate(joint_names[:n_arm])
        },
    }
    if gripper:
        out["gripper_max"] = float(err[:, -1].max())
        out["gripper_mean"] = float(err[:, -1].mean())
    return out, ee


def ee_bound_mm(joint_step: np.ndarray, lever: np.ndarray, steps: int = 1) -> float:
    """Largest end-effector error that quantisation alone can cause.

    A joint error of ``dq`` moves the end-effector by at most ``dq`` times the distance from the
    joint's axis to it (``lever``); errors add up over joints (and, for integrated deltas, over
    ``steps``). ``DYNAMICS_FACTOR`` allows for the servos' overshoot."""
    return float(1000.0 * DYNAMICS_FACTOR * steps * np.sum(np.abs(joint_step) * lever))
