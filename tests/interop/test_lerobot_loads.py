"""Exported datasets as the real lerobot loads them: LeRobotDataset and StreamingLeRobotDataset
give the recordings' tasks, frame counts, timestamps and actions exactly, and their images
within codec error, through lerobot's own timestamp-tolerance checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset

CASES = ("sample_av1", "multirate_h264")
CAMERA = "observation.images.front"


def _load(exported, name):
    root = exported / name
    return root, np.load(root / "reference.npz"), json.loads((root / "expected.json").read_text())


@pytest.mark.parametrize("name", CASES)
def test_lerobot_dataset_gives_the_recording(exported, name):
    root, ref, expected = _load(exported, name)
    ds = LeRobotDataset(f"local/{name}", root=root)
    assert len(ds) == len(ref["action"]) == expected["frames"] == ds.meta.total_frames
    errors = []
    for i in range(0, len(ds), 3):  # every third frame: each lerobot item decodes from a keyframe
        item = ds[i]
        assert item["task"] == ref["task"][i]
        assert torch.equal(item["action"], torch.from_numpy(ref["action"][i]))
        assert float(item["timestamp"]) == float(ref["timestamp"][i])
        image = (item[CAMERA].permute(1, 2, 0).numpy() * 255).astype(np.float64)
        errors.append(np.abs(image - ref["image"][i]).mean())
    assert max(errors) < 6.0, max(errors)  # mean absolute error in 0..255 levels, per frame


@pytest.mark.parametrize("name", CASES)
def test_history_windows_pass_the_tolerance_checks(exported, name):
    """delta_timestamps make lerobot decode neighbouring frames by timestamp, checked against
    tolerance_s (1e-4 s); across a dropped tick the previous row is the previous kept frame."""
    root, ref, _ = _load(exported, name)
    fps = LeRobotDataset(f"local/{name}", root=root).meta.fps
    ds = LeRobotDataset(
        f"local/{name}",
        root=root,
        delta_timestamps={CAMERA: [-1 / fps, 0.0], "action": [0.0, 1 / fps, 2 / fps]},
    )
    for i in range(0, len(ds), 11):
        item = ds[i]
        assert item[CAMERA].shape[0] == 2
        assert torch.equal(item["action"][0], torch.from_numpy(ref["action"][i]))


@pytest.mark.parametrize("name", CASES)
def test_streaming_dataset_gives_every_frame(exported, name):
    root, ref, _ = _load(exported, name)
    ds = StreamingLeRobotDataset(f"local/{name}", root=root, shuffle=False)
    seen = {}
    for item in ds:
        seen[int(item["index"])] = item
    assert sorted(seen) == list(range(len(ref["action"])))
    for i, item in seen.items():
        assert item["task"] == ref["task"][i]
        assert torch.equal(item["action"], torch.from_numpy(ref["action"][i]))
