"""The dataset card a conversion writes beside its shards: the hub's YAML header and what a person
needs, read back by the ``datasets`` library itself."""

import re
from dataclasses import replace

import datasets
import pytest
import yaml

from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.shards.card import size_category
from vla0_data.shards.manifest import read_manifest

SAMPLE = [ROOT / "examples" / "data" / "sim" / "ros2" / f"episode_{i}" for i in range(3)]


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    spec = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml").with_overrides(
        image_width=32, image_height=32, val_fraction=0.34, fps=5.0
    )
    out = tmp_path_factory.mktemp("card") / "shards"
    convert(SAMPLE, spec, out)
    return out


def test_card_header_is_hub_yaml(shards):
    text = (shards / "README.md").read_text()
    m = re.match(r"^---\n(.*?)\n---\n", text, re.S)
    assert m, text[:200]
    meta = yaml.safe_load(m.group(1))
    manifest = read_manifest(shards)
    rows = sum(manifest.counts.frames.values())
    assert meta["task_categories"] == ["robotics"]
    assert meta["size_categories"] == [size_category(rows)]
    assert meta["license"] == "other"
    files = {f["split"]: f["path"] for f in meta["configs"][0]["data_files"]}
    assert files == {"train": "data/train-*.parquet", "validation": "data/val-*.parquet"}
    for split, info in manifest.splits.items():
        assert f"| {split} | {manifest.counts.episodes[split]} | {manifest.counts.frames[split]} |" in text
        assert len(info.shards) > 0
    for name, lo in zip(manifest.action.names, manifest.stats["min"], strict=True):
        assert f"| {name} | {lo:.6g} |" in text
    for s in manifest.sources:
        assert f"| {s.name} | rosbag |" in text
    assert 'topic = "/camera/front/image/compressed"' in text


def test_datasets_reads_the_folder_by_its_card(shards):
    ds = datasets.load_dataset(str(shards))
    manifest = read_manifest(shards)
    assert ds["train"].num_rows == manifest.counts.frames["train"]
    assert ds["validation"].num_rows == manifest.counts.frames["val"]


@pytest.mark.parametrize(
    ("rows", "label"), [(0, "n<1K"), (999, "n<1K"), (1000, "1K<n<10K"), (10**8, "n>100M")]
)
def test_size_categories(rows, label):
    assert size_category(rows) == label


def test_time_is_stored_the_same_way_for_every_source(tmp_path):
    """``timestamp`` counts seconds from the episode's first tick whatever the source;
    ``log_time_ns`` is the recording's own clock where it has one (a bag), null where not."""
    import numpy as np
    import pyarrow.parquet as pq

    from vla0_data.sources import open_recording

    def rows(out):
        t = pq.read_table(out / "data", columns=["episode", "frame", "timestamp", "log_time_ns"])
        return sorted(t.to_pylist(), key=lambda r: (r["episode"], r["frame"]))

    bag = SAMPLE[0]
    spec = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml").with_overrides(
        image_width=16, image_height=16, val_fraction=0.0
    )
    convert([bag], spec, tmp_path / "bag")
    lerobot = ROOT / "examples" / "data" / "sim" / "lerobot"
    convert(
        [lerobot],
        open_recording(lerobot)
        .default_spec()
        .with_overrides(image_width=16, image_height=16, val_fraction=0.0),
        tmp_path / "lerobot",
    )
    from_bag, from_lerobot = rows(tmp_path / "bag"), rows(tmp_path / "lerobot")
    (ep,) = open_recording(bag).episodes(spec)
    want_log = [f.timestamp_ns for f in ep.frames()]
    ticks = [f.tick for f in ep.frames()]
    assert [r["log_time_ns"] for r in from_bag] == want_log and want_log[0] > 10**18
    assert np.allclose([r["timestamp"] for r in from_bag], np.asarray(ticks) / spec.fps)
    assert from_bag[0]["timestamp"] == 0.0
    assert all(r["log_time_ns"] is None for r in from_lerobot)
    first = [r for r in from_lerobot if r["frame"] == 0]
    assert first and all(r["timestamp"] == 0.0 for r in first)


def test_an_exported_dataset_has_a_card(tmp_path):
    import json

    from vla0_data.export import ExportOptions, export

    spec = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml")
    out = tmp_path / "lerobot"
    export(SAMPLE[:2], spec, out, ExportOptions(video="image", robot_type="so100_follower"), workers=1)
    text = (out / "README.md").read_text()
    meta = yaml.safe_load(re.match(r"^---\n(.*?)\n---\n", text, re.S).group(1))
    info = json.loads((out / "meta" / "info.json").read_text())
    report = json.loads((out / "meta" / "vla0_export.json").read_text())
    assert (
        meta["task_categories"] == ["robotics"]
        and "LeRobot" in meta["tags"]
        and "so100_follower" in meta["tags"]
    )
    assert meta["size_categories"] == [size_category(info["total_frames"])]
    assert meta["configs"][0]["data_files"] == [{"split": "train", "path": "data/*/*.parquet"}]
    for key, feature in info["features"].items():
        assert f"| {key} | {feature['dtype']} |" in text
    stats = json.loads((out / "meta" / "stats.json").read_text())
    for name, lo in zip(info["features"]["action"]["names"], stats["action"]["min"], strict=True):
        assert f"| action | {name} | {lo:.6g} |" in text
    for s in report["sources"]:
        assert f"| {s['name']} |" in text
    assert json.dumps(info, indent=2) in text


def test_inspect_and_the_card_say_what_the_action_claims_rest_on(shards, tmp_path):
    import json
    import sys

    from tests import procs

    text = (shards / "README.md").read_text()
    assert "action kind absolute (assumed: the defaults); units rad (assumed: the defaults)" in text
    cli = [sys.executable, "-m", "vla0_data", "inspect", shards]
    doc = json.loads(procs.run([*cli, "--json"], capture_output=True, text=True).stdout)
    assert doc["claims"]["kind"] == {"value": "absolute", "basis": "assumed"}
    assert "(assumed: the defaults)" in procs.run(cli, capture_output=True, text=True).stdout
    # a spec that states them
    spec = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml")
    stated = replace(spec, robot=replace(spec.robot, units=("deg",), action="delta"))
    out = tmp_path / "stated"
    convert(SAMPLE[:1], stated.with_overrides(image_width=16, image_height=16), out)
    assert (
        "action kind delta (the pipeline spec); units deg (the pipeline spec)"
        in (out / "README.md").read_text()
    )
