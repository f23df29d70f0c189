"""Teachers: observation -> (H, D) chunk of absolute joint targets.

``ScriptedReachTeacher`` solves IK to the target (privileged state) and is made imperfect on
purpose: its direction is perturbed by noise and it answers from a stale observation (lag).
``PolicyTeacher`` asks a trained VLA-0 policy with the camera image and the instruction.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from vla0_data.sim.ik import solve_ik
from vla0_data.sim.robot import Arm, load_arm
from vla0_data.sim.scripted import ARM_JOINTS


def teacher_factory(name: str) -> tuple[Callable[[int], Any], int]:
    """``(seed -> teacher, the camera side it needs in pixels, 0 for none)`` for ``scripted`` or
    a folder written by ``vla0-data train`` (one policy shared by every seed), whose action space
    must be the reach environment's."""
    if name == "scripted":
        return (lambda seed: ScriptedReachTeacher(seed=seed)), 0
    from pathlib import Path

    from vla0_data.errors import Vla0Error
    from vla0_data.shards.manifest import RUN_MANIFEST

    if not (Path(name) / RUN_MANIFEST).exists():
        raise Vla0Error(f"{name}: not 'scripted' and not a folder written by vla0-data train")
    check_action_space(name)
    teacher = PolicyTeacher(name)
    return (lambda seed: teacher), teacher.policy.tile[0]


def check_action_space(run: str | os.PathLike[str]) -> None:
    """Refuse a run folder whose actions are not the reach environment's: absolute targets, in
    radians, for its joints in its order."""
    from pathlib import Path

    from vla0_data.errors import Vla0Error
    from vla0_data.jumpstart.env import JOINTS
    from vla0_data.shards.manifest import RUN_MANIFEST, read_manifest_file

    manifest = read_manifest_file(Path(run) / RUN_MANIFEST)
    names = tuple(manifest.action.names)
    robot = manifest.spec(str(Path(run) / RUN_MANIFEST)).robot
    units = tuple(robot.units) if len(robot.units) != 1 else robot.units * len(names)
    want = f"{len(JOINTS)} absolute joint targets in rad {list(JOINTS)}"
    problem = ""
    if len(names) != len(JOINTS):
        problem = f"{len(names)} dimensions {list(names)}"
    elif names != JOINTS:
        problem = f"joints {list(names)}"
    elif robot.action != "absolute":
        problem = f"{robot.action} actions"
    elif any(u != "rad" for u in units):
        problem = f"units {list(units)}"
    if problem:
        raise Vla0Error(
            f"{run}: the policy's action space ({problem}) does not match the reach environment's ({want})"
        )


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
        # Per environment: (its episode, the observations it showed this episode, newest last).
        self._past: dict[int, tuple[int, deque[Mapping[str, Any]]]] = {}

    def __call__(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The move the teacher would have advised ``lag`` queries ago in this episode (the right
        direction then, not now), plus noise, as a chunk from the current joints."""
        env, episode = int(obs.get("env", 0)), int(obs.get("episode", 0))
        if env not in self._past or self._past[env][0] != episode:
            self._past[env] = (episode, deque(maxlen=self.lag + 1))
        history = self._past[env][1]
        history.append(obs)
        seen = history[0]
        q = np.asarray(obs["joints"], dtype=np.float64)
        q_seen = np.asarray(seen["joints"], dtype=np.float64)[:5]
        goal = solve_ik(self.arm, self.scratch, self.joints, q_seen, np.asarray(seen["target"]), iters=30)
        direction = goal - q_seen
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
        return self.batch([obs])[0]

    def batch(self, observations: list[Mapping[str, Any]]) -> list[np.ndarray]:
        """One model call for several environments' observations."""
        preds = self.policy.predict_batch(
            [{self.camera: o["image"]} for o in observations], [str(o["instruction"]) for o in observations]
        )
        return [p.actions for p in preds]
