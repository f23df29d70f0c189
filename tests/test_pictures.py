"""The pictures under docs/img/ are what ``make pictures`` draws from the embedded sample today:
drawn again here and compared pixel by pixel, so a change that moves a picture fails until
``make pictures`` is run and the new PNGs committed."""

from __future__ import annotations

import importlib.util
import re

import numpy as np
import pytest
from PIL import Image, ImageDraw

from tests.conftest import ROOT

IMG = ROOT / "docs/img"
# Within the same pinned versions the pictures come out bit for bit; the tolerance leaves room
# for another CPU's last-bit float differences in the replay (a curve moved by a pixel here and
# there), not for a changed picture: a caption, a curve or a tile of its own changes far more.
MAX_DIFFERING_SHARE = 0.0002  # of the pixels, each differing by more than ...
MAX_LEVEL_DIFFERENCE = 48  # ... of 255 in some channel


def _pictures():
    spec = importlib.util.spec_from_file_location("docs_pictures", ROOT / "docs/pictures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def differing_share(a: Image.Image, b: Image.Image) -> float:
    """The share of pixels that differ visibly; 1.0 when the sizes differ."""
    if a.size != b.size:
        return 1.0
    x = np.asarray(a.convert("RGB"), dtype=np.int16)
    y = np.asarray(b.convert("RGB"), dtype=np.int16)
    return float((np.abs(x - y).max(axis=-1) > MAX_LEVEL_DIFFERENCE).mean())


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    out = tmp_path_factory.mktemp("pictures")
    _pictures().make(out)
    return out


def test_every_picture_is_committed_and_referenced():
    names = set(_pictures().PICTURES)
    assert names == {p.name for p in IMG.glob("*.png")}, "run `make pictures` and commit docs/img/"
    docs = "\n".join(p.read_text() for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
    shown = set(re.findall(r"img/([\w.-]+\.png)\)", docs))
    assert names <= shown, f"pictures no document shows: {sorted(names - shown)}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(_pictures().PICTURES))
def test_the_committed_picture_is_what_make_pictures_draws(drawn, name):
    share = differing_share(Image.open(drawn / name), Image.open(IMG / name))
    assert share <= MAX_DIFFERING_SHARE, (
        f"docs/img/{name} is stale ({share:.2%} differs): run `make pictures`"
    )


def test_the_comparison_sees_a_changed_caption_and_a_resized_picture():
    committed = Image.open(IMG / "validation.png").convert("RGB")
    assert differing_share(committed, committed.copy()) == 0.0
    changed = committed.copy()
    ImageDraw.Draw(changed).text((420, 8), "episode 1: replay of original vs decoded", fill="black")
    assert differing_share(changed, committed) > MAX_DIFFERING_SHARE
    assert differing_share(committed.resize((committed.width, committed.height - 1)), committed) == 1.0
