"""The format registry: a format is one module and one registration. The test-only ``.npz``
format (``tests/sources/npz_format.py``), registered here and nowhere else, is detected,
inspected, suggested, resolved, measured, converted and exported like the built-in ones."""

from __future__ import annotations

import glob

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.sources import npz_format
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.errors import Vla0Error
from vla0_data.export import ExportOptions, export
from vla0_data.io.schemas import validate
from vla0_data.runner.checks import check_run
from vla0_data.shards.load import shard_paths
from vla0_data.shards.manifest import read_manifest
from vla0_data.sources import detect_format, open_recording, registry
from vla0_data.sources.inspect import inspect_recording
from vla0_data.sources.resolve import resolve_spec
from vla0_data.sources.suggest import suggest_spec
from vla0_data.stats.measure import stats_of_recordings

FRAMES = 30


@pytest.fixture
def npz(tmp_path):
    """The one registration of the test format, undone afterwards."""
    registry.register(npz_format.FORMAT)
    try:
        yield npz_format.write_npz(tmp_path / "arm.npz", FRAMES)
    finally:
        registry.unregister(npz_format.NAME)


def _spec(path) -> PipelineSpec:
    return resolve_spec([path]).with_overrides(image_width=32, image_height=24)


def test_a_registered_format_is_detected_inspected_and_suggested(npz):
    assert detect_format(npz) == npz_format.NAME
    info = inspect_recording(npz)
    assert info["format"] == npz_format.NAME
    assert info["episodes"] == 1 and info["fps"] == 10.0
    assert info["cameras"] == ["image.front"]
    assert info["joint_topics"] == ["state", "action"]
    s = suggest_spec(npz)
    assert s.notes == ("the npz format's own spec",)
    assert s.spec.format == npz_format.NAME and [c.topic for c in s.spec.cameras] == ["image.front"]
    # it carries its own spec (own_spec), so no --pipeline is needed
    assert resolve_spec([npz]) == s.spec


def test_a_registered_format_converts(npz, tmp_path):
    spec = _spec(npz)
    recorded = np.load(npz)["action"]
    r = convert([npz], spec, tmp_path / "shards", workers=1)
    m = read_manifest(r.out_dir)
    assert [s.format for s in m.sources] == [npz_format.NAME]
    assert sum(m.counts.frames.values()) == FRAMES
    rows = 0
    for split in m.splits:
        for f in shard_paths(r.out_dir, split):
            t = pq.read_table(f, columns=["frame", "actions"])
            first = np.array([chunk[0] for chunk in t["actions"].to_pylist()])
            np.testing.assert_allclose(first, recorded[t["frame"].to_numpy()], atol=1e-6)
            rows += t.num_rows
    assert rows == FRAMES


def test_a_registered_format_exports(npz, tmp_path):
    spec = _spec(npz)
    r = export([npz], spec, tmp_path / "dataset", ExportOptions(video="image"), workers=1)
    assert (r.episodes, r.frames) == (1, FRAMES)
    (data,) = glob.glob(str(tmp_path / "dataset" / "data" / "**" / "*.parquet"), recursive=True)
    action = np.array(pq.read_table(data, columns=["action"])["action"].to_pylist())
    np.testing.assert_allclose(action, np.load(npz)["action"], rtol=1e-6)


def test_a_registered_format_is_measured(npz):
    spec = _spec(npz).with_overrides(val_fraction=0.0)  # one episode: the stats cover it
    stats = stats_of_recordings([npz], spec).stats
    assert stats.count == FRAMES
    np.testing.assert_allclose(stats.max, np.load(npz)["action"].max(axis=0))


def test_the_pipeline_schema_accepts_every_registered_format_and_the_code_refuses_others(npz):
    for name in ["auto", *registry.names()]:
        validate(PipelineSpec(format=name).to_dict(), "pipeline", f"a spec of format {name}")
    assert npz_format.NAME in registry.names()
    with pytest.raises(Vla0Error, match=r"unknown recording format 'nope'; use auto, lerobot, rosbag, mcap"):
        check_run(PipelineSpec(format="nope"), 1)
    with pytest.raises(Vla0Error, match="unknown recording format 'nope'"):
        open_recording(npz, "nope")


def test_an_unregistered_format_is_not_read(tmp_path):
    path = npz_format.write_npz(tmp_path / "arm.npz", 5)
    assert npz_format.NAME not in registry.names()
    with pytest.raises(
        Vla0Error, match=r"unknown recording type \.npz; expected \.bag, \.db3, \.mcap or a folder"
    ):
        detect_format(path)


def test_a_format_name_is_registered_once():
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.get("rosbag"))
    with pytest.raises(ValueError, match="lower-case identifier"):
        registry.register(npz_format.FORMAT.__class__("Bad Name", "x", npz_format.FORMAT.open))
