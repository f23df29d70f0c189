"""Write the embedded sample: a scripted pick-and-place on the embedded MuJoCo arm, rendered offscreen.

Three episodes (the cube starts somewhere else each time), each written three ways under
examples/data/sim/: a ROS 2 bag with MCAP storage (ros2/episode_K), a ROS 1 bag
(ros1/episode_K.bag) and one LeRobot v3.0 dataset (lerobot/, AV1 video). Joint states at 200 Hz,
the camera at 30 Hz, with capture jitter and transport latency. Deterministic: rerunning it
reproduces the same episodes.

    MUJOCO_GL=egl python examples/make_sample.py
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from vla0_data.testing.sim_sample import SampleConfig, write_sample

OUT = Path(__file__).parent / "data" / "sim"


def main(out: Path = OUT) -> None:
    if out.exists():
        shutil.rmtree(out)
    for fmt, path in write_sample(out, SampleConfig()).items():
        size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        print(f"wrote {path} ({fmt}, {size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
