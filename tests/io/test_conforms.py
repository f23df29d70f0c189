"""io/conforms.py answers as jsonschema does wherever it answers, and answers the documents a
command validates on its way to the work, so that the command never imports jsonschema.

The conftest fixture ``schema_answers_agree`` also holds it to jsonschema's answer on every
document the rest of the suite validates in-process."""

from __future__ import annotations

import copy
import json
import random
import subprocess
import sys
import tomllib
from typing import Any

import jsonschema
import pytest

from tests.conftest import ROOT
from vla0_data.io.conforms import conforms, equal, is_type
from vla0_data.io.schemas import _registry, load_schema

PIPELINES = sorted((ROOT / "pipelines").glob("*.toml"))


def truth(doc: Any, name: str) -> bool:
    return jsonschema.Draft202012Validator(load_schema(name), registry=_registry()).is_valid(doc)


@pytest.fixture(scope="module")
def converted(tmp_path_factory) -> dict[str, Any]:
    """Documents of a real conversion of the embedded sample: its manifest and its stats."""
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.convert.run import convert

    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml")
    out = convert(
        [str(ROOT / "examples/data/sim/ros2/episode_0")], spec, tmp_path_factory.mktemp("c") / "s"
    ).out_dir
    manifest = json.loads((out / "manifest.json").read_text())
    return {"manifest": manifest, "stats": manifest["stats"]}


def corpus(converted: dict[str, Any]) -> list[tuple[str, Any]]:
    docs = [("pipeline", tomllib.loads(p.read_text())) for p in PIPELINES]
    return docs + [(name, doc) for name, doc in converted.items()]


# What a mutation puts in a value's place: every JSON type, bounds' neighbours, a bool where a
# number is wanted (True is not 1 to JSON Schema), a float where an integer is (1.0 is one).
REPLACEMENTS = [
    None,
    True,
    False,
    0,
    1,
    -1,
    0.5,
    1.0,
    2.0**40,
    -1e-9,
    "",
    "x",
    "train",
    [],
    [1],
    {},
    {"a": 1},
]


def paths(doc: Any, at: tuple = ()) -> list[tuple]:
    """Every place in ``doc``: the paths of its values, the document itself first."""
    found = [at]
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        found += paths(v, (*at, k))
    return found


def mutated(doc: Any, rng: random.Random) -> Any:
    doc = copy.deepcopy(doc)
    places = [p for p in paths(doc) if p]
    if not places:
        return rng.choice(REPLACEMENTS)
    path = rng.choice(places)
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    kind = rng.random()
    if kind < 0.6:
        parent[key] = copy.deepcopy(rng.choice(REPLACEMENTS))
    elif kind < 0.75:
        del parent[key]
    elif kind < 0.85 and isinstance(parent, dict):
        parent["unexpected_field"] = 1
    elif isinstance(parent[key], list) and parent[key]:
        parent[key].append(copy.deepcopy(parent[key][0]))  # a duplicate (uniqueItems, maxItems)
    elif isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
        parent[key] = -parent[key] - 1
    else:
        parent[key] = str(parent[key])
    return doc


def test_every_sound_document_is_answered_true(converted):
    for name, doc in corpus(converted):
        assert truth(doc, name), name
        assert conforms(doc, load_schema(name), load_schema) is True, name


def test_mutated_documents_get_jsonschemas_answer(converted):
    rng = random.Random(20261225)
    answered = rejected = 0
    for name, doc in corpus(converted):
        for _ in range(400 if name == "pipeline" else 150):
            bad = mutated(doc, rng)
            said = conforms(bad, load_schema(name), load_schema)
            if said is None:
                continue
            answered += 1
            rejected += not said
            assert said == truth(bad, name), (name, json.dumps(bad, default=str)[:2000])
    # the fast path answers nearly all of them, and the mutations break most
    assert answered > 0.9 * (400 * len(PIPELINES) + 300)
    assert rejected > answered / 2


@pytest.mark.parametrize(
    ("schema", "doc", "valid"),
    [
        ({"type": "integer"}, 3.0, True),
        ({"type": "integer"}, True, False),
        ({"type": "number"}, False, False),
        ({"type": "array"}, (1, 2), False),
        ({"enum": [1]}, True, False),
        ({"enum": [1]}, 1.0, True),
        ({"const": [1, "a"]}, [1.0, "a"], True),
        ({"uniqueItems": True}, [1, 1.0], False),
        ({"uniqueItems": True}, [1, True], True),
        ({"uniqueItems": True}, [[1], [True]], True),
        ({"oneOf": [{"type": "number"}, {"type": "integer"}]}, 1, False),
        ({"if": {"type": "string"}, "then": {"minLength": 2}}, "a", False),
        ({"if": {"type": "string"}, "then": {"minLength": 2}}, 5, True),
        ({"prefixItems": [{"type": "string"}], "items": {"type": "integer"}}, ["a", 1, 2], True),
        ({"prefixItems": [{"type": "string"}], "items": {"type": "integer"}}, ["a", "b"], False),
        ({"properties": {"a": {}}, "additionalProperties": False}, {"a": 1, "b": 2}, False),
        ({"propertyNames": {"enum": ["ok"]}}, {"ok": 1, "no": 2}, False),
        ({"pattern": "^b"}, "abc", False),
        ({"exclusiveMinimum": 0}, 0, False),
        ({"type": "string", "format": "date-time"}, "not a date", True),  # formats are not asserted
    ],
)
def test_keywords_as_jsonschema_has_them(schema, doc, valid):
    assert jsonschema.Draft202012Validator(schema).is_valid(doc) is valid
    assert conforms(doc, schema, load_schema) is valid


def test_what_it_does_not_judge_is_left_to_jsonschema():
    for schema in ({"patternProperties": {"^a": {}}}, {"multipleOf": 2}, {"$ref": "#/$defs/x~1y"}):
        assert conforms({"a": 1}, schema, load_schema) is None
    assert conforms(1, {"$id": "https://elsewhere.example/s.json"}, load_schema) is None
    assert not is_type(1, "boolean") and is_type(1.0, "integer")
    assert not equal(True, 1) and equal({"a": [1]}, {"a": [1.0]})


def test_a_command_checks_its_spec_and_writes_its_manifest_without_jsonschema(tmp_path):
    """What the fast path is for: loading a spec and converting import no jsonschema; a bad spec
    still gets jsonschema's message naming the field."""
    code = f"""
import sys
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
spec = PipelineSpec.load({str(ROOT / "pipelines/so100_ros2.toml")!r})
convert([{str(ROOT / "examples/data/sim/ros2/episode_0")!r}], spec, {str(tmp_path / "s")!r}, workers=1)
assert "jsonschema" not in sys.modules, "a sound spec and manifest imported jsonschema"
from vla0_data.errors import SchemaError
try:
    PipelineSpec.from_dict(dict(spec.to_dict(), fps=-1.0))
except SchemaError as e:
    print(e)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "field 'fps'" in done.stdout and "minimum" in done.stdout
