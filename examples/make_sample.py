"""Write the embedded sample: two short SO-100-style episodes as ROS 2 bags (MCAP storage).

Written with rosbags' own writer at realistic rates (camera 30 Hz JPEG, follower and leader
joint states 200 Hz, jittered timestamps), small enough to ship (about 1 MB). Deterministic:
rerunning it reproduces the same bags.

    python examples/make_sample.py            # writes examples/data/so100/episode_{0,1}
"""

from __future__ import annotations

import shutil
from pathlib import Path

from vla0_data.synth.recordings import SynthConfig, write_ros2_bag

OUT = Path(__file__).parent / "data" / "so100"


def main(out: Path = OUT) -> None:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for i in range(2):
        cfg = SynthConfig(duration_s=3.0, image_size=(320, 240), seed=i)
        bag = write_ros2_bag(out / f"episode_{i}", cfg)
        print(f"wrote {bag} ({sum(p.stat().st_size for p in bag.iterdir()) / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
