"""Run with the project's own environment (``.venv``): export the datasets the interop tests
load with the real lerobot, and write what they must load as, read from the source recordings
by this project's readers, to ``reference.npz`` beside each dataset.

    python tests/interop/make_reference.py OUT
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.export import ExportOptions, export
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

ROOT = Path(__file__).resolve().parents[2]
SO100 = ROOT / "pipelines/so100_ros2.toml"


def _reference(sources: list[str], spec: PipelineSpec, ds: Path) -> None:
    actions, ts, tasks, images = [], [], [], []
    for src in sources:
        for ep in open_recording(src, spec.format).episodes(spec):
            frames = list(ep.frames())
            ticks = np.array([f.tick for f in frames])
            actions.append(np.stack([f.action for f in frames]).astype(np.float32))
            ts.append(((ticks - ticks[0]) / spec.fps).astype(np.float32))
            tasks += [ep.task] * len(frames)
            images.append(np.stack([f.images["front"] for f in frames]))
    np.savez_compressed(
        ds / "reference.npz",
        action=np.concatenate(actions),
        timestamp=np.concatenate(ts),
        image=np.concatenate(images),
        task=np.array(tasks),
    )


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    cases = {}
    sample = sorted(str(p) for p in (ROOT / "examples/data/sim/ros2").iterdir())
    cases["sample_av1"] = (sample, PipelineSpec.load(SO100), ExportOptions(robot_type="so100_follower"))
    # Multi-rate (200 Hz joints, 30 Hz camera, exported at 15 Hz) with corrupt images: dropped
    # ticks leave gaps; two files roll over by size; H.264.
    bags = out / "bags"
    cfg = SynthConfig(duration_s=4.0, image_size=(96, 64), seed=3, faults=("corrupt_image:11",))
    multi = [
        str(write_ros2_bag(bags / "a", cfg)),
        str(write_ros1_bag(bags / "b.bag", SynthConfig(duration_s=2.0, image_size=(96, 64), seed=4))),
    ]
    spec = PipelineSpec.load(SO100).with_overrides(fps=15.0)
    opts = ExportOptions(video="libx264", data_files_size_in_mb=0.001, video_files_size_in_mb=0.001)
    cases["multirate_h264"] = (multi, spec, opts)
    for name, (sources, spec, opts) in cases.items():
        r = export(sources, spec, out / name, opts, workers=2)
        _reference(sources, spec, out / name)
        (out / name / "expected.json").write_text(json.dumps({"frames": r.frames, "dropped": r.dropped}))
        print(f"{name}: {r.episodes} episodes, {r.frames} frames, dropped {r.dropped}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
