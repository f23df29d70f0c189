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


# CI sets VLA0_REQUIRE_REAL=1: there the real recordings must be present and every test on them
# runs. From a clean clone elsewhere (no ../shared/) those tests skip, saying why.
REQUIRE_REAL = os.environ.get("VLA0_REQUIRE_REAL") == "1"
REAL_MISSING = f"real recordings not found at {SHARED_REAL} (set VLA0_SHARED_REAL)"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "shared_real" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.real)
    if SHARED_REAL.is_dir():
        return
    if REQUIRE_REAL:
        raise pytest.UsageError(f"VLA0_REQUIRE_REAL=1 but the {REAL_MISSING}")
    skip = pytest.mark.skip(reason=REAL_MISSING)
    for item in items:
        if item.get_closest_marker("real"):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def shared_real() -> Path:
    """The real recordings beside the project (tests using it are marked ``real``)."""
    assert SHARED_REAL.is_dir(), REAL_MISSING
    return SHARED_REAL


@pytest.fixture
def image_opens(monkeypatch) -> list[int]:
    """``[n]``: how many times ``PIL.Image.open`` was called (every image decode opens one) since
    the test began."""
    from PIL import Image

    opened = [0]
    real = Image.open

    def counting(*args, **kwargs):
        opened[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(Image, "open", counting)
    return opened


@pytest.fixture(autouse=True)
def schema_answers_agree(monkeypatch):
    """Every document a test validates in this process is judged by jsonschema too, and the fast
    path (vla0_data/io/conforms.py) must give jsonschema's answer wherever it gives one: the
    test that validated a document it misjudges fails at teardown, naming the schema."""
    from vla0_data.io import schemas

    judged = schemas.conforms
    disagreed: list[str] = []

    def checked(doc, schema, load):
        said = judged(doc, schema, load)
        if said is not None:
            import jsonschema

            if said != jsonschema.Draft202012Validator(schema, registry=schemas._registry()).is_valid(doc):
                disagreed.append(f"{schema.get('$id')}: the fast path said {said} of {str(doc)[:500]}")
        return said

    monkeypatch.setattr(schemas, "conforms", checked)
    yield
    assert not disagreed, disagreed
