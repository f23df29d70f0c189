"""`inspect` and `preview` on a shards folder: what a conversion holds, and rows as the model sees them."""

from __future__ import annotations

import io
import json
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.shards.manifest import read_manifest
from vla0_data.shards.preview import masked_text, pick_rows, preview_grid

SAMPLE = [str(ROOT / f"examples/data/sim/ros2/episode_{i}") for i in range(3)]


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(val_fraction=0.34)
    return convert(SAMPLE, spec, tmp_path_factory.mktemp("s") / "shards").out_dir


def cli(*args):
    return procs.run([sys.executable, "-m", "vla0_data", *map(str, args)], capture_output=True, text=True)


def test_inspect_summarises_a_shards_folder(shards, tmp_path):
    r = cli("inspect", shards, "--json")
    assert r.returncode == 0, r.stderr
    got, m = json.loads(r.stdout), read_manifest(shards).to_dict()
    assert got["format"] == "shards"
    assert (got["horizon"], got["dims"], got["bins"]) == (8, 6, 1000)
    assert set(got["splits"]) == {"train", "val"}
    for split, info in got["splits"].items():
        assert info["episodes"] == len(m["splits"][split]["episodes"])
        assert info["frames"] == m["counts"]["frames"][split] > 0
        assert info["shards"] == len(m["splits"][split]["shards"])
    dims = got["stats"]["dimensions"]
    assert [d["name"] for d in dims] == m["action"]["names"]
    assert [d["min"] for d in dims] == m["stats"]["min"]
    assert [s["name"] for s in got["sources"]] == ["episode_0", "episode_1", "episode_2"]
    table = cli("inspect", shards)
    assert table.returncode == 0 and "shoulder_pan" in table.stdout and "episode_2" in table.stdout
    assert "not a LeRobot dataset" not in table.stdout + table.stderr
    refused = cli("inspect", shards, "--suggest-pipeline", tmp_path / "p.toml")
    assert refused.returncode == 2 and "manifest's 'config'" in refused.stderr
    (tmp_path / "half" / ".work").mkdir(parents=True)
    half = cli("inspect", tmp_path / "half")
    assert half.returncode == 2 and "conversion not finished" in half.stderr


def test_preview_draws_rows_spread_over_the_split(shards, tmp_path):
    m = read_manifest(shards).to_dict()
    total = m["counts"]["frames"]["train"]
    rows = pick_rows(shards, 5, "train")
    assert len(rows) == 5
    first = pq.read_table(shards / m["splits"]["train"]["shards"][0]["path"]).slice(0, 1).to_pylist()[0]
    assert (rows[0]["episode"], rows[0]["frame"]) == (first["episode"], first["frame"])
    assert len(pick_rows(shards, 10 * total, "train")) == total  # never more rows than there are
    out = preview_grid(shards, tmp_path / "grid.png", n=5)
    sheet = Image.open(out)
    tile = Image.open(io.BytesIO(rows[0]["images"][0]["bytes"])).convert("RGB")
    w, h = tile.size
    assert sheet.size[0] == 3 * w and sheet.size[1] > 2 * h  # 3 columns, 2 rows of tiles + captions
    assert np.array_equal(np.asarray(sheet)[:h, :w], np.asarray(tile))  # the row's own image
    masked = preview_grid(shards, tmp_path / "masked.png", n=5, masked=True)
    assert Image.open(masked).size[1] > sheet.size[1]  # the masked input text is drawn too
    texts = [masked_text(r) for r in pick_rows(shards, total, "train")]
    assert any("?" in t for t in texts) and all(
        len(t) == len(r["action_text"]) for t, r in zip(texts, pick_rows(shards, total, "train"), strict=True)
    )
    r = cli("preview", shards, "--out", tmp_path / "cli.png", "--n", "4", "--split", "val", "--masked")
    assert r.returncode == 0 and (tmp_path / "cli.png").is_file(), r.stderr
    bad = cli("preview", shards, "--out", tmp_path / "x.png", "--split", "test")
    assert bad.returncode == 2 and "no split 'test'" in bad.stderr
