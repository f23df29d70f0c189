"""``load_shards`` streams each row's images decoded once, with the features and rows that
datasets' own decoding gives."""

from __future__ import annotations

from pathlib import Path

import datasets
import numpy as np
import pytest
from PIL import Image

from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.shards import load_shards
from vla0_data.shards.load import shard_paths
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.0)


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    cfg = SynthConfig(duration_s=2.0, image_size=(64, 48))
    bag = write_ros2_bag(tmp_path_factory.mktemp("rec") / "ep0", cfg)
    return convert([str(bag)], SPEC, tmp_path_factory.mktemp("conv") / "out").out_dir


@pytest.mark.parametrize("masking", ["default", None])
def test_each_image_is_decoded_once(shards, image_opens, masking):
    kwargs = {} if masking == "default" else {"masking": None}
    rows = [np.asarray(row["images"][0]) for row in load_shards(shards, **kwargs)]
    assert rows
    assert image_opens[0] == len(rows)


def test_rows_and_features_are_datasets_own(shards):
    ours = load_shards(shards, masking=None)
    plain = datasets.load_dataset("parquet", data_files=shard_paths(shards), split="train", streaming=True)
    assert ours.features == plain.features
    n = 0
    for a, b in zip(ours, plain, strict=True):
        assert isinstance(a["images"][0], Image.Image)
        assert np.array_equal(np.asarray(a["images"][0]), np.asarray(b["images"][0]))
        assert {k: v for k, v in a.items() if k != "images"} == {k: v for k, v in b.items() if k != "images"}
        n += 1
    assert n > 0
