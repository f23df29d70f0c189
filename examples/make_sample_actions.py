"""Write ``examples/data/sample_actions.parquet``: three short SO-100-style joint trajectories.

Smooth reach-grasp-lift motions in LeRobot's SO-100 units (degrees, gripper 0..100) at 30 Hz,
stored like a LeRobot ``action`` column (a list of float32 per frame). Deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

NAMES = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]


def trajectory(seed: int, frames: int = 150) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)[:, None]
    start = np.array([0.0, -90.0, 90.0, 60.0, 0.0, 5.0])
    goal = start + rng.uniform([-40, 20, -50, -30, -45, 0], [40, 50, -20, 10, 45, 0])
    s = 3 * t**2 - 2 * t**3  # smoothstep
    q = start + (goal - start) * s
    q[:, 5] = np.where(t[:, 0] < 0.6, 60.0, 8.0)  # open, then close on the object
    return (q + rng.normal(0, 0.05, q.shape)).astype(np.float32)


def main(out: Path = Path(__file__).parent / "data" / "sample_actions.parquet") -> None:
    episodes = [trajectory(s) for s in range(3)]
    actions = np.concatenate(episodes)
    table = pa.table(
        {
            "episode_index": pa.array(np.repeat(np.arange(3), [len(e) for e in episodes]), pa.int64()),
            "frame_index": pa.array(np.concatenate([np.arange(len(e)) for e in episodes]), pa.int64()),
            "action": pa.FixedSizeListArray.from_arrays(pa.array(actions.ravel()), len(NAMES)),
        }
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, out)
    print(f"wrote {out} ({len(actions)} frames)")


if __name__ == "__main__":
    main()
