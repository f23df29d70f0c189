"""Reach demonstrations on the embedded arm, written as ROS 2 bags (MCAP storage).

The scripted teacher (IK to the target, without the noise and lag it has as a jump-start teacher)
drives :class:`~vla0_data.jumpstart.env.ReachEnv` from its rest pose to a target drawn at random
for each episode. Every control step (10 Hz) records what a VLA teacher would see and do: the
camera image as the environment renders it for teachers (the target drawn in it), the joint
state, and the joint targets commanded, under the instruction as the bag's task. One bag per
episode, so ``convert`` with ``pipelines/reach_demos.toml`` reads them like any user's recording.
Deterministic: the same config writes byte-identical bags.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.jumpstart.env import INSTRUCTION, JOINTS, ReachEnv
from vla0_data.jumpstart.teachers import ScriptedReachTeacher
from vla0_data.testing.recordings import START_NS, compressed_image_msg, joint_state_msg, write_ros2_messages

CAMERA_TOPIC = "/camera/front/image/compressed"
STATE_TOPIC = "/joint_states"
COMMAND_TOPIC = "/joint_commands"
PIPELINE = Path(__file__).resolve().parents[2] / "pipelines" / "reach_demos.toml"


@dataclass(frozen=True)
class DemoConfig:
    episodes: int = 200
    image_size: int = 112  # the camera, square
    jpeg_quality: int = 90
    max_steps: int = 40  # per episode; the scripted teacher needs about 10
    seed: int = 0


@dataclass(frozen=True)
class Demo:
    joints: np.ndarray  # (N, 6) joint positions at each step
    commands: np.ndarray  # (N, 6) joint targets commanded at that step (the last one held)
    jpegs: list[bytes]  # N camera images
    target: np.ndarray  # (3,) where the target was
    success: bool


def record_demo(cfg: DemoConfig, index: int, env: ReachEnv | None = None) -> Demo:
    """One episode: steps until the hand reaches the target (or ``max_steps``), then one last
    frame at the goal whose command holds the pose."""
    env = env or ReachEnv(image_size=cfg.image_size, max_steps=cfg.max_steps)
    env.reset(seed=int(np.random.SeedSequence([cfg.seed, index]).generate_state(1)[0]))
    teacher = ScriptedReachTeacher(noise=0.0, lag=0)
    joints, commands, jpegs = [], [], []
    done = success = False
    while True:
        obs = env.teacher_observation(image=True)
        joints.append(env.joints())
        buf = io.BytesIO()
        Image.fromarray(obs["image"]).save(buf, format="JPEG", quality=cfg.jpeg_quality)
        jpegs.append(buf.getvalue())
        if done:
            commands.append(env.q_target.copy())
            break
        chunk = teacher(obs)
        env.step(np.clip((chunk[0] - env.q_target) / env.action_scale, -1.0, 1.0))
        commands.append(env.q_target.copy())
        success = float(np.linalg.norm(env.ee() - env.target)) < env.success_radius
        done = success or env.t >= cfg.max_steps
    return Demo(np.array(joints), np.array(commands), jpegs, env.target.copy(), success)


def _messages(demo: Demo, offset_s: float, hz: float):
    def messages(ts):
        out = []
        for k, (q, cmd, jpeg) in enumerate(zip(demo.joints, demo.commands, demo.jpegs, strict=True)):
            t = offset_s + k / hz
            log = START_NS + round(t * 1e9)
            out.append((CAMERA_TOPIC, "sensor_msgs/msg/CompressedImage", log,
                        compressed_image_msg(ts, t, "front", jpeg, "jpeg", False)))  # fmt: skip
            out.append((STATE_TOPIC, "sensor_msgs/msg/JointState", log,
                        joint_state_msg(ts, t, JOINTS, q, False)))  # fmt: skip
            out.append((COMMAND_TOPIC, "sensor_msgs/msg/JointState", log,
                        joint_state_msg(ts, t, JOINTS, cmd, False)))  # fmt: skip
        return out

    return messages


def demo_spec() -> PipelineSpec:
    """How the demonstrations are read: ``pipelines/reach_demos.toml``."""
    return PipelineSpec.load(PIPELINE)


def write_demos(out: str | os.PathLike[str], cfg: DemoConfig = DemoConfig()) -> dict[str, object]:
    """Write ``out/episode_KKK`` (one ROS 2 bag each); returns a summary (episodes, frames,
    successes, the bags)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = ReachEnv(image_size=cfg.image_size, max_steps=cfg.max_steps)
    hz = 1.0 / (env.substeps * env.arm.model.opt.timestep)
    bags, frames, successes = [], [], 0
    try:
        for i in range(cfg.episodes):
            demo = record_demo(cfg, i, env)
            path = out / f"episode_{i:03d}"
            write_ros2_messages(path, _messages(demo, i * 100.0, hz))
            bags.append(str(path))
            frames.append(len(demo.joints))
            successes += demo.success
    finally:
        env.close()
    return {"episodes": cfg.episodes, "frames": frames, "successes": successes, "bags": bags,
            "instruction": INSTRUCTION}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    """``python -m vla0_data.testing.reach_demos OUT [--episodes N] [--seed S] [--image-size PX]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m vla0_data.testing.reach_demos", description=__doc__)
    ap.add_argument("out")
    ap.add_argument("--episodes", type=int, default=DemoConfig.episodes)
    ap.add_argument("--seed", type=int, default=DemoConfig.seed)
    ap.add_argument("--image-size", type=int, default=DemoConfig.image_size, help="the camera's side, px")
    args = ap.parse_args(argv)
    if args.image_size < 1:
        ap.error(f"argument --image-size: the camera's side must be at least 1 px, got {args.image_size}")
    s = write_demos(args.out, DemoConfig(episodes=args.episodes, seed=args.seed, image_size=args.image_size))
    frames = s["frames"]
    assert isinstance(frames, list)
    print(
        f"wrote {s['episodes']} demonstrations ({sum(frames)} frames, {s['successes']} reached) to {args.out}"
    )


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
