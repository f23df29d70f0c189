"""Atomic JSON writes, and the one way the toolkit reads JSON and TOML it did not just make.

Every file read goes through :func:`read_text`: a regular file, valid UTF-8 (a leading UTF-8 BOM
is accepted and removed, as Windows editors write one). Every document is parsed by
:func:`parse_json` or :func:`parse_toml`, which turn each way a hostile document can break a
parser (nesting past Python's recursion limit, integers past ``int()``'s digit limit) into one
:class:`Vla0Error` naming the file, and refuse documents nested deeper than :data:`MAX_DEPTH` or
holding integers longer than :data:`MAX_INT_DIGITS` digits: no file the toolkit reads needs
either, and both keep what comes after (schema checks, numpy) away from their own limits.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.durable import written
from vla0_data.io.paths import check_readable
from vla0_data.io.schemas import validate

MAX_DEPTH = 64  # nesting levels of arrays and objects (the deepest file the toolkit writes has 6)
MAX_INT_DIGITS = 40  # an int64 has 19 digits; a seed or a byte count never needs more
_BOM = "\ufeff"


def json_text(doc: Any) -> str:
    """A document as every JSON file of the toolkit holds it (indented, a final newline): the
    same bytes whether written to a file or PUT as an object."""
    return json.dumps(doc, indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_json_atomic(path: str | os.PathLike[str], doc: Any) -> Path:
    """Write via a temporary file and a durable rename, so a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with written(path) as tmp, open(tmp, "w") as f:  # .NAME.PID.tmp, a name folder checks know
        f.write(json_text(doc))
    return path


def read_text(path: str | os.PathLike[str], what: str = "file") -> str:
    """The text of a regular UTF-8 file, without a leading BOM; a missing, unreadable or
    non-UTF-8 file is one :class:`Vla0Error` naming it. A URI (``s3://...``) is read from its
    storage."""
    from vla0_data.storage.rpath import path_of

    path = path_of(path)
    if isinstance(path, Path):
        check_readable(path, what)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise Vla0Error(f"{path}: no such {what}") from None
    except OSError as e:
        raise Vla0Error(f"{path}: cannot read {what}: {e.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise Vla0Error(f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None
    return text.removeprefix(_BOM)


class _TooLong(ValueError):
    """An integer literal past :data:`MAX_INT_DIGITS` (its digit count in ``args[0]``)."""


def _json_int(digits: str) -> int:
    if len(digits.lstrip("-")) > MAX_INT_DIGITS:
        raise _TooLong(len(digits.lstrip("-")))
    return int(digits)


def parse_json(text: str | bytes, where: str) -> Any:
    """One JSON document; ``where`` (a file, a file and line, a topic) heads the error message."""
    try:
        doc = json.loads(text, parse_int=_json_int)
    except json.JSONDecodeError as e:
        raise Vla0Error(f"{where}: not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None
    except _TooLong as e:
        raise Vla0Error(f"{where}: an integer of {e.args[0]} digits (at most {MAX_INT_DIGITS})") from None
    except RecursionError:
        raise Vla0Error(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except (ValueError, UnicodeDecodeError) as e:  # bytes that are not UTF-8, a number out of range
        raise Vla0Error(f"{where}: not valid JSON: {e}") from None
    check_document(doc, where)
    return doc


def parse_toml(text: str, where: str) -> dict[str, Any]:
    import tomllib

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise Vla0Error(f"{where}: not valid TOML: {e}") from None
    except RecursionError:
        raise Vla0Error(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as e:  # an integer past int()'s digit limit
        raise Vla0Error(f"{where}: not valid TOML: {e}") from None
    check_document(doc, where)
    return doc


def check_document(doc: Any, where: str) -> None:
    """Refuse nesting deeper than :data:`MAX_DEPTH` and integers longer than
    :data:`MAX_INT_DIGITS` digits (TOML has no hook to refuse them while parsing)."""
    todo: list[tuple[Any, int]] = [(doc, 1)]
    limit = 10**MAX_INT_DIGITS
    while todo:
        value, depth = todo.pop()
        if isinstance(value, dict | list):
            if depth > MAX_DEPTH:
                raise Vla0Error(f"{where}: nested deeper than {MAX_DEPTH} levels")
            todo += [(v, depth + 1) for v in (value.values() if isinstance(value, dict) else value)]
        elif isinstance(value, int) and not isinstance(value, bool) and abs(value) >= limit:
            raise Vla0Error(f"{where}: an integer of more than {MAX_INT_DIGITS} digits")


def read_json(path: str | os.PathLike[str], schema: str | None = None, what: str = "file") -> Any:
    doc = parse_json(read_text(path, what), str(path))
    if schema is not None:
        validate(doc, schema, str(path))
    return doc


def read_toml(path: str | os.PathLike[str], what: str = "file") -> dict[str, Any]:
    return parse_toml(read_text(path, what), str(path))
