"""Teachers: observation -> (H, D) chunk of absolute joint targets.

``ScriptedReachTeacher`` solves IK to the target (privileged state) and is made imperfect on
purpose: its direction is perturbed by noise and it answers from a stale observation (lag).
``PolicyTeacher`` asks a trained VLA-0 policy with the camera image and the instruction.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from vla0_data.sim.ik import solve_ik
from vla0_data.sim.robot import Arm, load_arm
from vla0_data.sim.scripted import ARM_JOINTS


class ScriptedReachTeacher:
    def __init__(
        self, horizon: int = 8, noise: float = 0.3, lag: int = 2, seed: int = 0, arm: Arm | None = None
    ):
        self.arm = arm or load_arm("embedded")
        self.joints = [self.arm.actuator(n) for n in ARM_JOINTS]
        self.scratch = self.arm.data()
        self.horizon = horizon
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.lag = lag
        self._past: deque[Mapping[str, Any]] = deque(maxlen=lag + 1)

    def __call__(self, obs: Mapping[str, Any]) -> np.ndarray:
        self._past.append(obs)
        seen = self._past[0]  # the oldest kept: ``lag`` queries old
        q = np.asarray(obs["joints"], dtype=np.float64)
        goal = solve_ik(
            self.arm,
            self.scratch,
            self.joints,
            np.asarray(seen["joints"])[:5],
            np.asarray(seen["target"]),
            iters=30,
        )
        direction = goal - q[:5]
        n = np.linalg.norm(direction)
        if n > 0:
            direction = direction + self.noise * n * self.rng.standard_normal(5) / np.sqrt(5)
        steps = np.linspace(1.0 / self.horizon, 1.0, self.horizon)[:, None]
        arm = q[:5] + steps * direction
        grip = np.full((self.horizon, 1), q[5])
        return np.hstack([arm, grip])


class PolicyTeacher:
    """A ``vla0-data train`` folder as a teacher: its actions must be the arm's joint targets."""

    def __init__(self, path: str | os.PathLike[str]):
        from vla0_data.train.policy import Vla0Policy

        self.policy = Vla0Policy.from_pretrained(path)
        self.camera = self.policy.cameras[0] if self.policy.cameras else "front"

    def __call__(self, obs: Mapping[str, Any]) -> np.ndarray:
        p = self.policy.predict({self.camera: obs["image"]}, str(obs["instruction"]))
        return p.actions
