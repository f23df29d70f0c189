"""The export target seam: a second target is one module implementing ``export.target``'s
Protocol. This one (test-only) writes each episode's actions and PNG cells as .npz files; the
same export then writes LeRobot v3.0 from the same reading."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.export import ExportOptions, export
from vla0_data.export.target import DatasetShape, ExportedEpisode, TargetReport
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)


class NpzWriter:
    def __init__(self, out: Path, shape: DatasetShape) -> None:
        self.out, self.shape, self.n, self.frames = out, shape, 0, 0

    def add_episode(self, episode: ExportedEpisode) -> None:
        cells = {
            f"image.{k}": np.array([c["bytes"] for c in a.to_pylist()])
            for (k, _, _), a in zip(self.shape.cameras, episode.images, strict=True)
        }
        np.savez(self.out / f"episode-{self.n:03d}.npz", action=episode.action, ticks=episode.ticks, **cells)
        self.n += 1
        self.frames += len(episode.ticks)

    def finish(self) -> TargetReport:
        shape = {"fps": self.shape.fps, "actions": list(self.shape.action_names)}
        (self.out / "shape.json").write_text(json.dumps(shape))
        return TargetReport(self.n, self.frames)


class NpzTarget:
    name = "npz_episodes"
    report_path = "export_report.json"

    def check(self, spec, options) -> None:
        if options.video != "image":
            raise Vla0Error("the npz target keeps images as PNG: pass video='image'")

    def video(self, options):
        return None

    def camera_key(self, camera: str) -> str:
        return camera

    def holds_dataset(self, out: Path) -> bool:
        return (out / "shape.json").exists()

    def owns(self, name: str) -> bool:
        return name in ("shape.json", "README.md", self.report_path) or name.startswith("episode-")

    def begin(self, out: Path, shape: DatasetShape, options) -> NpzWriter:
        return NpzWriter(out, shape)

    def card(self, out: Path, report) -> str:
        return f"# npz\n\n{report['episodes']} episode(s), {report['frames']} frames\n"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    root = tmp_path_factory.mktemp("bag")
    return str(write_ros2_bag(root / "a", SynthConfig(duration_s=2.0, image_size=(48, 32), seed=5)))


def test_a_second_target_is_one_module(bag, tmp_path):
    target = NpzTarget()
    with pytest.raises(Vla0Error, match="npz target keeps images as PNG"):
        export([bag], SPEC, tmp_path / "refused", target=target, workers=1)
    r = export([bag], SPEC, tmp_path / "npz", ExportOptions(video="image"), workers=1, target=target)
    (ep,) = sorted((tmp_path / "npz").glob("episode-*.npz"))
    z = np.load(ep)
    assert r.frames == len(z["action"]) > 0 and r.episodes == 1
    assert json.loads((tmp_path / "npz" / "shape.json").read_text())["fps"] == 15.0
    report = json.loads((tmp_path / "npz" / target.report_path).read_text())
    assert (report["episodes"], report["frames"]) == (1, r.frames)
    assert (tmp_path / "npz" / "README.md").read_text() == f"# npz\n\n1 episode(s), {r.frames} frames\n"
    # the same reading, written by the LeRobot target: the same actions
    lr = export([bag], SPEC, tmp_path / "lerobot", ExportOptions(video="image"), workers=1)
    (data,) = sorted((tmp_path / "lerobot" / "data").rglob("*.parquet"))
    action = np.array(pq.read_table(data, columns=["action"])["action"].to_pylist())
    np.testing.assert_array_equal(action, z["action"].astype(np.float32))
    assert lr.frames == r.frames
    with pytest.raises(Vla0Error, match="already holds a dataset"):
        export([bag], SPEC, tmp_path / "npz", ExportOptions(video="image"), workers=1, target=target)


def test_an_unknown_target_is_refused(bag, tmp_path):
    with pytest.raises(Vla0Error, match="unknown export target 'rlds'; use lerobot_v3"):
        export([bag], SPEC, tmp_path / "x", target="rlds", workers=1)
