"""Every source kind, written by the real writers, for the storage tests: name -> (writer, spec)."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import ROOT
from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.testing.recordings import (
    SynthConfig,
    write_foxglove_mcap,
    write_ros1_bag,
    write_ros2_bag,
)

CFG = SynthConfig(duration_s=1.5, image_size=(96, 72))
ROS_SPEC = PipelineSpec(
    fps=10.0,
    cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=70)),),
    state=VectorSpec("/follower/joint_states", joints=CFG.joints, align=AlignSpec("hold", max_age_ms=20)),
    action=ActionSpec(
        "topic", VectorSpec("/leader/joint_states", joints=CFG.joints, align=AlignSpec("hold", max_age_ms=20))
    ),
).with_overrides(image_width=64, image_height=48, shard_size_mb=0.02)
FOX_SPEC = PipelineSpec(
    fps=10.0,
    cameras=(CameraSpec("front", "/camera/front", AlignSpec("hold", max_age_ms=70)),),
    state=VectorSpec("/joints", kind="fields", paths=("positions",), align=AlignSpec("hold", max_age_ms=20)),
    action=ActionSpec("next_state"),
).with_overrides(image_width=64, image_height=48, shard_size_mb=0.02)
LEROBOT = ROOT / "examples/data/sim/lerobot"  # LeRobot v3.0 with AV1/H.264 video, as export writes it


def write(kind: str, root: Path) -> Path:
    """One recording of ``kind`` under ``root`` (a folder or file named after the kind)."""
    if kind == "mcap":
        return write_foxglove_mcap(root / "run.mcap", CFG, "json")
    if kind == "ros1":
        return write_ros1_bag(root / "run.bag", CFG)
    if kind == "ros2-sqlite3":
        return write_ros2_bag(root / "run", CFG, "sqlite3")
    if kind == "ros2-mcap":
        return write_ros2_bag(root / "run", CFG, "mcap")
    raise ValueError(kind)


def spec_for(kind: str) -> PipelineSpec | None:
    """The spec to convert ``kind`` with (None: a LeRobot dataset's own)."""
    return {"mcap": FOX_SPEC, "lerobot": None}.get(kind, ROS_SPEC)


KINDS = ("mcap", "ros1", "ros2-sqlite3", "ros2-mcap", "lerobot")
