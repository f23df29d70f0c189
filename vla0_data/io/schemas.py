"""Locate the JSON Schemas and validate documents against them with a message naming the field."""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

from vla0_data.errors import SchemaError
from vla0_data.io.conforms import conforms

_PACKAGE = Path(__file__).resolve().parent.parent


def schema_dir() -> Path:
    """``schemas/`` of a source checkout, or the copy a wheel carries as ``vla0_data/_schemas``."""
    for candidate in (_PACKAGE / "_schemas", _PACKAGE.parent / "schemas"):
        if candidate.is_dir():
            return candidate
    raise SchemaError(
        f"the JSON Schemas are missing (looked in {_PACKAGE / '_schemas'} and {_PACKAGE.parent / 'schemas'})"
    )


@cache
def load_schema(name: str) -> dict[str, Any]:
    path = schema_dir() / f"{name}.schema.json"
    if not path.is_file():
        raise SchemaError(f"no schema named {name!r} in {schema_dir()}")
    return json.loads(path.read_text())


@cache
def _registry() -> Any:
    from referencing import Registry, Resource

    resources = []
    for path in sorted(schema_dir().glob("*.schema.json")):
        doc = json.loads(path.read_text())
        resources.append((doc["$id"], Resource.from_contents(doc)))
    return Registry().with_resources(resources)


def validate(doc: Any, name: str, where: str) -> None:
    """Raise :class:`SchemaError` for the first (most relevant) violation, naming its path.

    Schemas refer to each other by file name (the manifest embeds the stats and pipeline schemas).
    """
    bad = _non_finite(doc)
    if bad is not None:
        raise SchemaError(
            f"{where}: field {bad[0]!r}: {bad[1]} is not a finite number (schema {name}.schema.json)"
        )
    if conforms(doc, load_schema(name), load_schema):
        return
    import jsonschema  # 50-90 ms: only for a document that may be invalid, to say why

    validator = jsonschema.Draft202012Validator(load_schema(name), registry=_registry())
    error = jsonschema.exceptions.best_match(validator.iter_errors(doc))
    if error is not None:
        field = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        why = error.schema.get("description") if isinstance(error.schema, dict) else None
        reason = f" ({why})" if why and error.validator in _BOUNDS else ""
        raise SchemaError(f"{where}: field {field!r}: {_said(error)}{reason} (schema {name}.schema.json)")


def _said(error: Any) -> str:
    """The violation in a line: a long string by its length, not quoted whole (a 2 MB task)."""
    if error.validator in ("maxLength", "minLength") and isinstance(error.instance, str):
        side = "more" if error.validator == "maxLength" else "fewer"
        return f"a string of {len(error.instance)} characters, {side} than {error.validator_value}"
    text = " ".join(str(error.message).split())
    return text if len(text) <= 300 else text[:297] + "..."


# a value out of bounds: the message adds the field's description, which says why the bound is there
_BOUNDS = {"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "minLength", "maxLength"}


def _non_finite(doc: Any, path: str = "") -> tuple[str, float] | None:
    """The first NaN or infinity in a document, with its path: JSON Schema's bounds let NaN through
    (every comparison with it is false)."""
    if isinstance(doc, float) and not math.isfinite(doc):
        return path or "(top level)", doc
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list | tuple) else ()
    for k, v in items:
        found = _non_finite(v, f"{path}/{k}" if path else str(k))
        if found is not None:
            return found
    return None


def _file_refs(doc: Any) -> set[str]:
    """The other schema files a document refers to (``$ref`` values that are not fragments)."""
    if isinstance(doc, dict):
        ref = doc.get("$ref")
        own = {ref} if isinstance(ref, str) and not ref.startswith("#") else set()
        return own.union(*(_file_refs(v) for v in doc.values()))
    if isinstance(doc, list):
        return set().union(*(_file_refs(v) for v in doc))
    return set()


def _unbundled(doc: dict[str, Any]) -> dict[str, Any]:
    defs = {k: v for k, v in doc.get("$defs", {}).items() if not k.endswith(".schema.json")}
    return {k: v for k, v in doc.items() if k != "$defs"} | ({"$defs": defs} if defs else {})


def bundled(name: str) -> dict[str, Any]:
    """Schema ``name`` with every schema it refers to embedded under ``$defs`` by file name, each
    keeping its own ``$id``: a stock validator resolves the references within the one document,
    offline (the ``$id``s name the schemas; nothing needs to be served there)."""
    doc = _unbundled(json.loads((schema_dir() / f"{name}.schema.json").read_text()))
    embedded: dict[str, Any] = {}
    todo = sorted(_file_refs(doc))
    while todo:
        ref = todo.pop(0)
        if ref not in embedded:
            embedded[ref] = _unbundled(json.loads((schema_dir() / ref).read_text()))
            todo += sorted(_file_refs(embedded[ref]) - set(embedded))
    if embedded:
        doc["$defs"] = doc.get("$defs", {}) | dict(sorted(embedded.items()))
    return doc


def write_bundles() -> list[Path]:
    """Rewrite each schema that refers to others with them embedded (``make schemas``, after
    editing a schema that another one embeds)."""
    written = []
    for path in sorted(schema_dir().glob("*.schema.json")):
        doc = json.loads(path.read_text())
        if not _file_refs(_unbundled(doc)):
            continue
        text = (
            json.dumps(bundled(path.name.removesuffix(".schema.json")), indent=2, ensure_ascii=False) + "\n"
        )
        if path.read_text() != text:
            path.write_text(text)
            written.append(path)
    return written


if __name__ == "__main__":
    for p in write_bundles():
        print(f"wrote {p}")
