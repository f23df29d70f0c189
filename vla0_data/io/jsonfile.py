"""Atomic JSON writes and schema-checked JSON reads."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.io.durable import replace_durably
from vla0_data.io.schemas import validate


def write_json_atomic(path: str | os.PathLike[str], doc: Any) -> Path:
    """Write via a temporary file and a durable rename, so a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=2, sort_keys=False, allow_nan=False)
            f.write("\n")
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; the file is meant to be shared
        replace_durably(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_json(path: str | os.PathLike[str], schema: str | None = None) -> Any:
    """A JSON file (or, for a URI, object), schema-checked when ``schema`` is given."""
    from vla0_data.storage.rpath import path_of

    path = path_of(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise Vla0Error(f"{path}: no such file") from None
    except OSError as e:
        raise Vla0Error(f"{path}: cannot read: {e.strerror}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise Vla0Error(f"{path}: not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None
    if schema is not None:
        validate(doc, schema, str(path))
    return doc
