"""Every source kind, written by the real writers, for the storage tests: name -> (writer, spec)."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import ROOT
from tests.sources import test_sources as sources
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.testing.recordings import (
    SynthConfig,
    write_foxglove_mcap,
    write_ros1_bag,
    write_ros2_bag,
)

CFG = SynthConfig(duration_s=1.5, image_size=(96, 72))
# the source tests' specs, with small images and shards (several shards from a short recording)
SMALL = {"image_width": 64, "image_height": 48, "shard_size_mb": 0.02, "task": "pick up the cube"}
ROS_SPEC = sources.ROS_SPEC.with_overrides(**SMALL)
FOX_SPEC = sources.FOX_SPEC.with_overrides(**SMALL)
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
