"""The interop tests run in ``.venv-lerobot`` (``make interop``), where the real lerobot is
installed; the project's own environment has no lerobot (it needs Python >= 3.12), so there
they are not collected. The datasets are exported by the project's environment
(``VLA0_PYTHON``, default ``.venv/bin/python``) with ``make_reference.py``."""

from __future__ import annotations

import importlib.util
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

if importlib.util.find_spec("lerobot") is None:
    collect_ignore_glob = ["test_*.py"]


@pytest.fixture(scope="session")
def exported(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("interop")
    python = os.environ.get("VLA0_PYTHON", str(ROOT / ".venv/bin/python"))
    subprocess.run(
        [python, str(ROOT / "tests/interop/make_reference.py"), str(out)], check=True, cwd=ROOT, timeout=900
    )
    return out
