"""A scripted pick-and-place on the embedded arm: Cartesian waypoints solved by IK, joined by
minimum-jerk joint trajectories. The leader-arm command of the embedded sample recording."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vla0_data.sim.ik import solve_ik
from vla0_data.sim.robot import Arm

ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll")
OPEN, CLOSED = 0.75, -0.1  # gripper joint (rad): open wide; closed past contact, so it squeezes
PLACE_XY = (0.2, 0.14)  # the target pad of the embedded scene


def down_rotation(yaw: float) -> np.ndarray:
    """Hand frame pointing straight down (its x axis along -z), turned by ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    return rz @ ry


def min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@dataclass(frozen=True)
class Script:
    """Joint-space keyframes (K, 6: five arm joints + gripper) and their times (K,) in seconds."""

    times: np.ndarray
    keys: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """(N, 6) commanded joint positions at times ``t`` (held after the last keyframe)."""
        t = np.clip(np.asarray(t, dtype=np.float64), self.times[0], self.times[-1])
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        span = self.times[k + 1] - self.times[k]
        s = min_jerk(np.clip((t - self.times[k]) / np.where(span > 0, span, 1.0), 0.0, 1.0))[:, None]
        return self.keys[k] * (1 - s) + self.keys[k + 1] * s

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def pick_and_place(
    arm: Arm, cube_xy: tuple[float, float], cube_half: float = 0.015, speed: float = 1.0
) -> Script:
    """Keyframes: rest, above the cube, down, grasp, lift, above the pad, down, release, up."""
    joints = [arm.actuator(n) for n in ARM_JOINTS]
    scratch = arm.data()
    q = np.array([0.0, -0.3, 0.6, 0.9, 0.0])
    cx, cy = cube_xy
    px, py = PLACE_XY
    grasp_z = cube_half + 0.005
    plan = [  # (x, y, z, gripper, seconds to get there)
        (cx, cy, 0.09, OPEN, 1.0),
        (cx, cy, grasp_z, OPEN, 0.8),
        (cx, cy, grasp_z, CLOSED, 0.5),
        (cx, cy, 0.11, CLOSED, 0.8),
        (px, py, 0.11, CLOSED, 1.2),
        (px, py, grasp_z + 0.01, CLOSED, 0.7),
        (px, py, grasp_z + 0.01, OPEN, 0.4),
        (px, py, 0.12, OPEN, 0.7),
    ]
    keys = [np.append(q, CLOSED)]
    times = [0.0]
    for x, y, z, g, dt in plan:
        yaw = float(np.arctan2(y, x))
        q = solve_ik(
            arm, scratch, joints, q, np.array([x, y, z]), down_rotation(yaw), iters=200, rot_weight=0.5
        )
        keys.append(np.append(q, g))
        times.append(times[-1] + dt / speed)
    keys.append(keys[-1])
    times.append(times[-1] + 0.4)
    return Script(np.array(times), np.array(keys))
