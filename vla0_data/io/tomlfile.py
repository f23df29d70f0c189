"""TOML files read with a one-line error naming the file."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from vla0_data.errors import Vla0Error


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """The document in ``path``; ``what`` names the kind of file in the error ("pipeline spec")."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise Vla0Error(f"{path}: no such {what}") from None
    except tomllib.TOMLDecodeError as e:
        raise Vla0Error(f"{path}: not valid TOML: {e}") from None
