"""The JSON Schemas in schemas/ work with a stock validator, offline: every reference to another
schema resolves inside the document (that schema embedded under $defs with its own $id)."""

from __future__ import annotations

import json
import socket

import jsonschema
import pytest

from tests.conftest import ROOT
from vla0_data.io.schemas import _file_refs, bundled

SCHEMAS = sorted((ROOT / "schemas").glob("*.schema.json"))


@pytest.mark.parametrize("path", SCHEMAS, ids=lambda p: p.name)
def test_every_schema_is_valid_and_its_embedded_copies_are_current(path):
    doc = json.loads(path.read_text())
    jsonschema.Draft202012Validator.check_schema(doc)
    assert doc == bundled(path.name.removesuffix(".schema.json")), (
        f"{path.name} embeds an outdated copy of a schema it refers to: run `make schemas`"
    )
    for ref in _file_refs(doc):
        assert (ROOT / "schemas" / ref).is_file() and ref in doc["$defs"]


@pytest.fixture
def no_network(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the validator tried to reach the network")

    monkeypatch.setattr(socket.socket, "connect", refuse)


def test_a_manifest_validates_with_stock_jsonschema_offline(no_network, tmp_path):
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.convert.run import convert

    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml")
    out = convert([str(ROOT / "examples/data/sim/ros2/episode_0")], spec, tmp_path / "s").out_dir
    manifest = json.loads((out / "manifest.json").read_text())
    schema = json.loads((ROOT / "schemas/manifest.schema.json").read_text())
    jsonschema.validate(manifest, schema)  # nothing but the one file
    unbound = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    with pytest.raises(jsonschema.ValidationError, match="'manifest_sha256' is a required property"):
        jsonschema.validate(unbound, schema)
    # the embedded pipeline and stats schemas are really applied
    for field, bad, message in (
        ("config", {"fps": -1.0}, "minimum"),
        ("stats", {"names": []}, "non-empty"),
    ):
        broken = dict(manifest, **{field: dict(manifest[field], **bad)})
        with pytest.raises(jsonschema.ValidationError, match=message):
            jsonschema.validate(broken, schema)
