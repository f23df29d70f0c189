"""The dataset card a conversion writes beside its shards: the hub's YAML header and what a person
needs, read back by the ``datasets`` library itself."""

import re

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


@pytest.mark.parametrize(("rows", "label"), [(0, "n<1K"), (999, "n<1K"), (1000, "1K<n<10K"), (10**8, "n>100M")])
def test_size_categories(rows, label):
    assert size_category(rows) == label
