from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering of the sample, headless

ROOT = Path(__file__).resolve().parent.parent
SHARED_REAL = Path(os.environ.get("VLA0_SHARED_REAL", ROOT.parent / "shared" / "data" / "real"))

settings.register_profile("ci", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def shared_real() -> Path:
    """The real recordings beside the project; their absence is a failure, not a skip."""
    assert SHARED_REAL.is_dir(), f"real recordings not found at {SHARED_REAL} (set VLA0_SHARED_REAL)"
    return SHARED_REAL
