"""A gymnasium reach task on the embedded arm, with a sparse success reward.

The learner sees the state (joint positions, end-effector and target positions, and the vector
from one to the other) and commands
joint increments in [-1, 1] (times ``action_scale`` radians per step) for the five arm joints and
the gripper. Reward is 1 on the step the end-effector comes within ``success_radius`` of the target,
which ends the episode; 0 otherwise. ``teacher_observation()`` adds a camera image and the
instruction, rendered only when a teacher asks; the target is drawn in it as a green ball.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from vla0_data.sim.robot import load_arm
from vla0_data.sim.scripted import ARM_JOINTS

JOINTS = (*ARM_JOINTS, "gripper")
INSTRUCTION = "move the gripper to the target"
TARGET_MARKER_RADIUS = 0.02  # m, the green ball drawn where the target is


class ReachEnv(gym.Env):
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        max_steps: int = 60,
        control_hz: float = 10.0,
        action_scale: float = 0.08,
        success_radius: float = 0.04,
        image_size: int = 64,
        render_mode: str | None = None,
    ) -> None:
        import mujoco

        self._mj = mujoco
        self.arm = load_arm("embedded")
        m = self.arm.model
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.substeps = max(1, round(1.0 / (control_hz * m.opt.timestep)))
        self.data = self.arm.data()
        self.acts = [self.arm.actuator(n) for n in JOINTS]
        self.lo = np.array([a.lo for a in self.acts])
        self.hi = np.array([a.hi for a in self.acts])
        self.max_steps = max_steps
        self.action_scale = np.full(len(JOINTS), action_scale)
        self.success_radius = success_radius
        self.image_size = image_size
        self.render_mode = render_mode
        self._renderer: Any = None
        self.action_space = gym.spaces.Box(-1.0, 1.0, (len(JOINTS),), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(JOINTS) + 9,), np.float32)
        self.q0 = np.array([0.0, -0.3, 0.6, 0.9, 0.0, 0.2])
        self.episode = -1

    # -- gymnasium -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mj = self._mj
        mj.mj_resetData(self.arm.model, self.data)
        r = self.np_random
        radius, angle, height = r.uniform(0.14, 0.24), r.uniform(-0.9, 0.9), r.uniform(0.04, 0.16)
        self.target = np.array([radius * np.cos(angle), radius * np.sin(angle), height])
        self.q_target = self.q0.copy()
        for a, v in zip(self.acts, self.q0, strict=True):
            self.data.qpos[a.qpos] = v
            self.data.ctrl[a.index] = v
        mj.mj_forward(self.arm.model, self.data)
        self.t = 0
        self.episode += 1
        return self._obs(), {"is_success": False}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.q_target = np.clip(self.q_target + a * self.action_scale, self.lo, self.hi)
        self.data.ctrl[[x.index for x in self.acts]] = self.q_target
        self._mj.mj_step(self.arm.model, self.data, nstep=self.substeps)
        self.t += 1
        dist = float(np.linalg.norm(self.ee() - self.target))
        success = dist < self.success_radius
        return (
            self._obs(),
            1.0 if success else 0.0,
            success,
            self.t >= self.max_steps and not success,
            {"is_success": success, "distance": dist},
        )

    def render(self):
        return self.camera_image()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- for teachers ------------------------------------------------------------------------------

    def ee(self) -> np.ndarray:
        return self.arm.ee_pose(self.data)[0]

    def joints(self) -> np.ndarray:
        return np.array([self.data.qpos[a.qpos] for a in self.acts])

    def camera_image(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = self._mj.Renderer(self.arm.model, self.image_size, self.image_size)
        self._renderer.update_scene(self.data, camera="front")
        self._draw_target(self._renderer.scene)
        return self._renderer.render()

    def _draw_target(self, scene) -> None:
        """The target as a green ball in the rendered scene (not in the physics model): what a
        teacher that sees only the camera needs to find it."""
        mj = self._mj
        if scene.ngeom >= scene.maxgeom:
            return
        mj.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mj.mjtGeom.mjGEOM_SPHERE,
            np.array([TARGET_MARKER_RADIUS, 0.0, 0.0]),
            self.target.astype(np.float64),
            np.eye(3).ravel(),
            np.array([0.1, 0.85, 0.1, 1.0], dtype=np.float32),
        )
        scene.ngeom += 1

    def teacher_observation(self, image: bool = True) -> dict[str, Any]:
        """What a teacher sees: the camera image and instruction (for a VLA), and the privileged
        state (for a scripted teacher)."""
        obs: dict[str, Any] = {
            "state": self._obs(),
            "joints": self.q_target.copy(),
            "ee": self.ee(),
            "target": self.target.copy(),
            "episode": self.episode,
            "instruction": INSTRUCTION,
        }
        if image:
            obs["image"] = self.camera_image()
        return obs

    def _obs(self) -> np.ndarray:
        ee = self.ee()
        return np.concatenate([self.joints(), ee, self.target, self.target - ee]).astype(np.float32)
