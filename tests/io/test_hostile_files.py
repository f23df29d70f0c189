"""Hostile JSON and TOML in every file the toolkit reads: one error naming the file, never a
RecursionError, ValueError or UnicodeDecodeError; a UTF-8 BOM is accepted."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.core.stats import ActionStats
from vla0_data.io.jsonfile import MAX_DEPTH, read_json, read_toml
from vla0_data.io.stats_file import load_stats, save_stats
from vla0_data.shards.manifest import read_manifest_file
from vla0_data.sources.lerobot import LeRobotRecording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import camera_image
from vla0_data.train.recipe import TrainConfig
from vla0_data.validate.run import read_predictions

DEEP = 100_000
# each a whole document that breaks a parser in its own way (as a value of key "a")
HOSTILE_JSON = {
    "nested 100 000 deep": ('{"a": ' + "[" * DEEP + "]" * DEEP + "}").encode(),
    "integer of 5 000 digits": ('{"a": ' + "7" * 5000 + "}").encode(),
    "arrays nested 600 deep": ('{"a": ' + "[" * 600 + "]" * 600 + "}").encode(),
    "a 0xff byte": b'{"a": "\xff"}',
}
HOSTILE_TOML = {
    "nested 100 000 deep": ("a = " + "[" * DEEP + "]" * DEEP + "\n").encode(),
    "integer of 5 000 digits": ("a = " + "7" * 5000 + "\n").encode(),
    "integer of 4 000 digits": ("a = " + "7" * 4000 + "\n").encode(),  # int() takes it; we do not
    "arrays nested 600 deep": ("a = " + "[" * 600 + "]" * 600 + "\n").encode(),
    "a 0xff byte": b'a = "\xff"\n',
}
EXPECTED = {
    "nested 100 000 deep": f"nested deeper than {MAX_DEPTH} levels",
    "arrays nested 600 deep": f"nested deeper than {MAX_DEPTH} levels",
    "integer of 5 000 digits": "digits",
    "integer of 4 000 digits": "digits",
    "a 0xff byte": "byte 0xff",
}


@pytest.fixture(scope="module")
def lerobot_root(tmp_path_factory):
    imgs = {"observation.images.front": np.stack([camera_image(i, (32, 24)) for i in range(4)])}
    data = EpisodeData(np.zeros((4, 2)), np.zeros((4, 2)), imgs, "pick")
    return write_lerobot_v3(tmp_path_factory.mktemp("lr") / "ds", [data], image_mode="image")


def _stats_reader(tmp_path, data):
    p = tmp_path / "stats.json"
    p.write_bytes(data)
    return p, lambda: load_stats(p)


def _manifest_reader(tmp_path, data):
    p = tmp_path / "manifest.json"
    p.write_bytes(data)
    return p, lambda: read_manifest_file(p)


def _predictions_reader(tmp_path, data):
    p = tmp_path / "pred.jsonl"
    p.write_bytes(data)
    return p, lambda: read_predictions(p, [0])


def _info_reader(tmp_path, data, root):
    ds = tmp_path / "ds"
    shutil.copytree(root, ds)
    (ds / "meta" / "info.json").write_bytes(data)
    return ds / "meta" / "info.json", lambda: LeRobotRecording(ds)


JSON_READERS = ["stats", "manifest", "predictions", "info.json"]


@pytest.mark.parametrize("reader", JSON_READERS)
@pytest.mark.parametrize("case", list(HOSTILE_JSON))
def test_hostile_json_is_one_error_naming_the_file(tmp_path, lerobot_root, reader, case):
    data = HOSTILE_JSON[case]
    path, read = (
        _info_reader(tmp_path, data, lerobot_root)
        if reader == "info.json"
        else {"stats": _stats_reader, "manifest": _manifest_reader, "predictions": _predictions_reader}[
            reader
        ](tmp_path, data)
    )
    with pytest.raises(Vla0Error) as e:
        read()
    msg = str(e.value)
    assert str(path) in msg and EXPECTED[case] in msg and "\n" not in msg, msg


@pytest.mark.parametrize("reader", ["pipeline spec", "train config"])
@pytest.mark.parametrize("case", list(HOSTILE_TOML))
def test_hostile_toml_is_one_error_naming_the_file(tmp_path, reader, case):
    p = tmp_path / "x.toml"
    p.write_bytes(HOSTILE_TOML[case])
    with pytest.raises(Vla0Error) as e:
        (PipelineSpec.load if reader == "pipeline spec" else TrainConfig.load)(p)
    msg = str(e.value)
    assert str(p) in msg and EXPECTED[case] in msg and "\n" not in msg, msg


BOM = b"\xef\xbb\xbf"


def test_a_utf8_bom_is_accepted(tmp_path, lerobot_root):
    stats = ActionStats.from_array(np.arange(12.0).reshape(6, 2), names=["a", "b"])
    plain = save_stats(stats, tmp_path / "plain.json")
    with_bom = tmp_path / "bom.json"
    with_bom.write_bytes(BOM + plain.read_bytes())
    assert load_stats(with_bom).to_dict() == load_stats(plain).to_dict()

    spec = tmp_path / "spec.toml"
    spec.write_bytes(BOM + PipelineSpec(fps=10.0).dumps().encode())
    assert PipelineSpec.load(spec) == PipelineSpec(fps=10.0)

    ds = tmp_path / "ds"
    shutil.copytree(lerobot_root, ds)
    info = ds / "meta" / "info.json"
    info.write_bytes(BOM + info.read_bytes())
    assert LeRobotRecording(ds).fps == 30


def test_a_bom_inside_the_text_is_still_an_error(tmp_path):
    p = tmp_path / "x.json"
    p.write_bytes(b'{"a": 1}' + BOM)
    with pytest.raises(Vla0Error, match=r"x\.json: not valid JSON"):
        read_json(p)


def test_depth_and_integers_the_toolkit_writes_pass(tmp_path):
    p = tmp_path / "ok.json"
    doc = {"a": [[[[1]]]], "seed": 2**63 - 1, "big": -(10**30)}
    p.write_text(json.dumps(doc))
    assert read_json(p) == doc
    t = tmp_path / "ok.toml"
    t.write_text("a = [[[1]]]\nseed = 9223372036854775807\n")
    assert read_toml(t) == {"a": [[[1]]], "seed": 2**63 - 1}
