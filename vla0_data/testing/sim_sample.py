"""The embedded sample recording: a scripted pick-and-place simulated in MuJoCo and rendered offscreen,
written as a ROS 2 bag (MCAP storage), a ROS 1 bag and a LeRobot v3.0 dataset.

Rates as a real rig records them: joint states 200 Hz, camera 30 Hz, both with capture jitter, log
time = capture time + transport latency. The leader arm (the command) is the script; the follower
(the state) is the simulated arm tracking it. The LeRobot dataset is the ROS 2 bags exported
(``vla0-data export``), so every format converts to the same actions.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from PIL import Image

from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.sim.robot import load_arm
from vla0_data.sim.scripted import ARM_JOINTS, pick_and_place
from vla0_data.testing.recordings import (
    START_NS,
    compressed_image_msg,
    joint_state_msg,
    write_ros1_messages,
    write_ros2_messages,
)

JOINTS = (*ARM_JOINTS, "gripper")
TASK = "pick up the cube and place it in the bowl"
CAMERA_TOPIC = "/camera/front/image/compressed"


@dataclass(frozen=True)
class SampleConfig:
    episodes: int = 3
    image_size: tuple[int, int] = (224, 224)  # (width, height)
    jpeg_quality: int = 70
    camera_hz: float = 30.0
    joint_hz: float = 200.0
    jitter_ms: float = 2.0
    latency_ms: float = 4.0
    physics_dt: float = 0.001
    speed: float = 1.0  # > 1 plays the script faster (shorter episodes, for tests)
    seed: int = 0


@dataclass(frozen=True)
class SimEpisode:
    joint_t: np.ndarray  # (N,) capture times (s from the episode's start)
    joint_log: np.ndarray  # (N,) log times (ns)
    follower: np.ndarray  # (N, 6)
    leader: np.ndarray  # (N, 6)
    cam_t: np.ndarray
    cam_log: np.ndarray
    jpegs: list[bytes]
    cube_xy: tuple[float, float]
    cube_end: tuple[float, float, float]  # where the cube lay when the episode ended


def _times(hz: float, duration: float, jitter_ms: float, rng: np.random.Generator) -> np.ndarray:
    n = int(duration * hz) + 1
    t = np.arange(n) / hz + rng.uniform(-jitter_ms, jitter_ms, n) / 1e3
    return np.sort(np.clip(t, 0.0, duration))


def simulate_episode(cfg: SampleConfig, index: int, offset_s: float) -> SimEpisode:
    import mujoco

    rng = np.random.default_rng([cfg.seed, index])
    arm = load_arm("embedded")
    m = arm.model
    m.opt.timestep = cfg.physics_dt
    d = arm.data()
    cube_xy = (float(rng.uniform(0.19, 0.25)), float(rng.uniform(-0.13, -0.05)))
    script = pick_and_place(arm, cube_xy, speed=cfg.speed)
    cube = m.joint("cube")
    yaw = float(np.arctan2(cube_xy[1], cube_xy[0]))  # faces square to the closing jaws
    d.qpos[cube.qposadr[0] : cube.qposadr[0] + 7] = [*cube_xy, 0.015, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    acts = [arm.actuator(n) for n in JOINTS]
    q0 = script.at(np.zeros(1))[0]
    for a, v in zip(acts, q0, strict=True):
        d.qpos[a.qpos] = v
        d.ctrl[a.index] = v
    mujoco.mj_forward(m, d)
    dur = script.duration
    joint_t = _times(cfg.joint_hz, dur, cfg.jitter_ms, rng)
    cam_t = _times(cfg.camera_hz, dur, cfg.jitter_ms, rng)
    steps = round(dur / cfg.physics_dt) + 1
    qadr = [a.qpos for a in acts]
    q_hist = np.zeros((steps, len(acts)))
    w, h = cfg.image_size
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, w)
    m.vis.global_.offheight = max(m.vis.global_.offheight, h)
    renderer = mujoco.Renderer(m, h, w)
    cam_step = np.round(cam_t / cfg.physics_dt).astype(int)
    jpegs: list[bytes] = []
    ci = 0
    ctrl = script.at(np.arange(steps) * cfg.physics_dt)  # the leader arm at every physics step
    ctrl_idx = [a.index for a in acts]
    for k in range(steps):
        d.ctrl[ctrl_idx] = ctrl[k]
        q_hist[k] = d.qpos[qadr]
        while ci < len(cam_step) and cam_step[ci] <= k:
            renderer.update_scene(d, camera="front")
            buf = io.BytesIO()
            Image.fromarray(renderer.render()).save(buf, format="JPEG", quality=cfg.jpeg_quality)
            jpegs.append(buf.getvalue())
            ci += 1
        mujoco.mj_step(m, d)
    renderer.close()
    cube_end = tuple(float(v) for v in d.qpos[cube.qposadr[0] : cube.qposadr[0] + 3])
    follower = q_hist[np.clip(np.round(joint_t / cfg.physics_dt).astype(int), 0, steps - 1)]
    leader = script.at(joint_t)

    def log_of(t: np.ndarray) -> np.ndarray:
        lat = cfg.latency_ms + rng.uniform(0, cfg.jitter_ms, len(t))
        return START_NS + np.round((offset_s + t + lat / 1e3) * 1e9).astype(np.int64)

    return SimEpisode(
        joint_t + offset_s,
        log_of(joint_t),
        follower,
        leader,
        cam_t + offset_s,
        log_of(cam_t),
        jpegs,
        cube_xy,
        cube_end,
    )


def _messages(ep: SimEpisode, typestore, ros1: bool) -> list:
    out = []
    for t, log, f, ld in zip(ep.joint_t, ep.joint_log, ep.follower, ep.leader, strict=True):
        out.append(
            (
                "/follower/joint_states",
                "sensor_msgs/msg/JointState",
                int(log),
                joint_state_msg(typestore, t, JOINTS, f, ros1),
            )
        )
        out.append(
            (
                "/leader/joint_states",
                "sensor_msgs/msg/JointState",
                int(log),
                joint_state_msg(typestore, t, JOINTS, ld, ros1),
            )
        )
    for t, log, data in zip(ep.cam_t, ep.cam_log, ep.jpegs, strict=True):
        out.append(
            (
                CAMERA_TOPIC,
                "sensor_msgs/msg/CompressedImage",
                int(log),
                compressed_image_msg(typestore, t, "front", data, "jpeg", ros1),
            )
        )
    out.sort(key=lambda m: m[2])
    return out


def sample_spec() -> PipelineSpec:
    """How the sample's bags are read: ``pipelines/so100_ros2.toml``, which tests hold to this."""
    joints = VectorSpec("", "joint_state", JOINTS, "position", align=AlignSpec("hold", max_age_ms=20.0))
    return PipelineSpec(
        name="so100-ros2",
        format="rosbag",
        fps=30.0,
        task=TASK,
        cameras=(CameraSpec("front", CAMERA_TOPIC, AlignSpec("hold", max_age_ms=70.0)),),
        state=replace(joints, topic="/follower/joint_states"),
        action=ActionSpec("topic", replace(joints, topic="/leader/joint_states")),
    )


def write_sample(
    out: str | os.PathLike[str], cfg: SampleConfig = SampleConfig(), fps: float = 30.0
) -> dict[str, Path]:
    """Write ``ros2/episode_K`` (MCAP storage), ``ros1/episode_K.bag`` and ``lerobot/`` under ``out``:
    the LeRobot copy is ``vla0-data export`` of the ROS 2 bags."""
    from vla0_data.export import ExportOptions, export

    out = Path(out)
    (out / "ros2").mkdir(parents=True, exist_ok=True)
    (out / "ros1").mkdir(parents=True, exist_ok=True)
    eps = [simulate_episode(cfg, i, offset_s=i * 100.0) for i in range(cfg.episodes)]
    for i, ep in enumerate(eps):
        write_ros2_messages(out / "ros2" / f"episode_{i}", lambda ts, ep=ep: _messages(ep, ts, False))
        write_ros1_messages(out / "ros1" / f"episode_{i}.bag", lambda ts, ep=ep: _messages(ep, ts, True))
    bags = [str(out / "ros2" / f"episode_{i}") for i in range(cfg.episodes)]
    export(
        bags, replace(sample_spec(), fps=fps), out / "lerobot", ExportOptions(robot_type="so100_follower"), 1
    )
    return {"ros2": out / "ros2", "ros1": out / "ros1", "lerobot": out / "lerobot"}
