"""Whether a document conforms to one of our JSON Schemas, decided without jsonschema.

Importing jsonschema (with ``referencing``, ``rpds`` and ``attrs``) costs 50-90 ms, a tenth of a
short command's start-up, and every command checks its pipeline spec before it starts. Most
documents are valid, and saying so needs only the keywords our schemas use, with jsonschema's own
semantics (Draft 2020-12, formats not asserted). So :func:`conforms` answers True or False for
the documents it can judge and None for anything else, and :func:`vla0_data.io.schemas.validate`
asks jsonschema only when the answer is not True: every error is still jsonschema's.
``tests/io/test_conforms.py`` holds the two to the same answer on mutated documents.
"""

from __future__ import annotations

import numbers
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

# Where every schema's ``$id`` lives: a reference to ``NAME.schema.json`` is that file.
BASE = "https://vla0-data.dev/schemas/"

# Keywords that assert nothing (annotations, and ``format`` without a format checker).
_ANNOTATIONS = frozenset(
    {"$schema", "$id", "$defs", "$comment", "title", "description", "default", "examples", "format"}
)


class _Unsure(Exception):
    """A keyword, reference or value this module does not judge: ask jsonschema."""


def conforms(doc: Any, schema: dict[str, Any], load: Callable[[str], dict[str, Any]]) -> bool | None:
    """True if ``doc`` is valid against ``schema``, False if it is not, None where a keyword or
    reference is beyond this module. ``load(name)`` gives the schema file ``name.schema.json``."""
    if not str(schema.get("$id", BASE)).startswith(BASE):
        return None
    try:
        return _Judge(load).valid(doc, schema, schema)
    except (_Unsure, TypeError, RecursionError):  # a comparison jsonschema would make and fail
        return None


class _Judge:
    def __init__(self, load: Callable[[str], dict[str, Any]]) -> None:
        self._load = load

    def valid(self, x: Any, s: Any, root: dict[str, Any]) -> bool:
        """``x`` against subschema ``s`` of the resource ``root`` (what ``#`` refers to)."""
        if s is True:
            return True
        if s is False:
            return False
        if not isinstance(s, dict):
            raise _Unsure
        if "$id" in s and s is not root:
            if not str(s["$id"]).startswith(BASE):
                raise _Unsure
            root = s
        for key, v in s.items():
            check = _KEYWORDS.get(key)
            if check is None:
                if key in _ANNOTATIONS or key in _SIBLINGS:
                    continue
                raise _Unsure
            if not check(self, x, v, s, root):
                return False
        return True

    def ref(self, x: Any, ref: Any, s: dict[str, Any], root: dict[str, Any]) -> bool:
        if not isinstance(ref, str):
            raise _Unsure
        name, _, pointer = ref.partition("#")
        if name:
            if "/" in name or not name.endswith(".schema.json"):
                raise _Unsure
            root = self._load(name.removesuffix(".schema.json"))
        target: Any = root
        if pointer:
            if not pointer.startswith("/") or "~" in pointer or "%" in pointer:
                raise _Unsure
            for part in pointer[1:].split("/"):
                if not isinstance(target, dict) or part not in target:
                    raise _Unsure
                target = target[part]
        return self.valid(x, target, root)


def is_type(x: Any, t: str) -> bool:
    """jsonschema's Draft 2020-12 type checker: bool is no number, 1.0 is an integer, a tuple is
    no array."""
    if t == "object":
        return isinstance(x, dict)
    if t == "array":
        return isinstance(x, list)
    if t == "string":
        return isinstance(x, str)
    if t == "boolean":
        return isinstance(x, bool)
    if t == "null":
        return x is None
    if isinstance(x, bool):
        return False
    if t == "integer":
        return isinstance(x, int) or (isinstance(x, float) and x.is_integer())
    if t == "number":
        return isinstance(x, numbers.Number)
    raise _Unsure


def equal(a: Any, b: Any) -> bool:
    """JSON equality as jsonschema has it: True is not 1, 1 is 1.0, lists compare by element."""
    if a is b:
        return True
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    if isinstance(a, Sequence) and isinstance(b, Sequence):
        return len(a) == len(b) and all(equal(i, j) for i, j in zip(a, b, strict=True))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    return a == b


def _unique(items: list[Any]) -> bool:
    if all(isinstance(i, str) for i in items) or all(
        isinstance(i, int | float) and not isinstance(i, bool) for i in items
    ):
        return len(set(items)) == len(items)
    if len(items) > 64:
        raise _Unsure
    return not any(equal(items[i], items[j]) for i in range(len(items)) for j in range(i))


def _number(x: Any) -> bool:
    return is_type(x, "number")


def _type(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    return any(is_type(x, t) for t in ([v] if isinstance(v, str) else v))


def _properties(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    if not isinstance(x, dict):
        return True
    return all(j.valid(x[k], sub, root) for k, sub in v.items() if k in x)


def _additional(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    if not isinstance(x, dict):
        return True
    known = s.get("properties", {})
    return all(j.valid(x[k], v, root) for k in x if k not in known)


def _items(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    if not isinstance(x, list):
        return True
    return all(j.valid(i, v, root) for i in x[len(s.get("prefixItems", ())) :])


def _prefix(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    return not isinstance(x, list) or all(j.valid(i, sub, root) for i, sub in zip(x, v, strict=False))


def _names(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    return not isinstance(x, dict) or all(j.valid(k, v, root) for k in x)


def _one_of(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    return sum(j.valid(x, sub, root) for sub in v) == 1


def _if(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    branch = "then" if j.valid(x, v, root) else "else"
    return branch not in s or j.valid(x, s[branch], root)


def _pattern(j: _Judge, x: Any, v: Any, s: dict, root: dict) -> bool:
    return not isinstance(x, str) or re.search(v, x) is not None


_KEYWORDS: dict[str, Callable[[_Judge, Any, Any, dict, dict], bool]] = {
    "$ref": lambda j, x, v, s, root: j.ref(x, v, s, root),
    "type": _type,
    "enum": lambda j, x, v, s, root: any(equal(e, x) for e in v),
    "const": lambda j, x, v, s, root: equal(x, v),
    "properties": _properties,
    "additionalProperties": _additional,
    "required": lambda j, x, v, s, root: not isinstance(x, dict) or all(k in x for k in v),
    "minProperties": lambda j, x, v, s, root: not isinstance(x, dict) or len(x) >= v,
    "propertyNames": _names,
    "items": _items,
    "prefixItems": _prefix,
    "minItems": lambda j, x, v, s, root: not isinstance(x, list) or len(x) >= v,
    "maxItems": lambda j, x, v, s, root: not isinstance(x, list) or len(x) <= v,
    "uniqueItems": lambda j, x, v, s, root: not (v and isinstance(x, list)) or _unique(x),
    "minimum": lambda j, x, v, s, root: not _number(x) or x >= v,
    "maximum": lambda j, x, v, s, root: not _number(x) or x <= v,
    "exclusiveMinimum": lambda j, x, v, s, root: not _number(x) or x > v,
    "exclusiveMaximum": lambda j, x, v, s, root: not _number(x) or x < v,
    "minLength": lambda j, x, v, s, root: not isinstance(x, str) or len(x) >= v,
    "maxLength": lambda j, x, v, s, root: not isinstance(x, str) or len(x) <= v,
    "pattern": _pattern,
    "allOf": lambda j, x, v, s, root: all(j.valid(x, sub, root) for sub in v),
    "oneOf": _one_of,
    "if": _if,
}

# Keywords read by another one's check (``if`` reads ``then`` and ``else``).
_SIBLINGS = frozenset({"then", "else"})
