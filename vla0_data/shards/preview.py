"""``vla0-data preview``: a grid of shard rows as the model sees them: the image, the task, the
action text, and with ``masked`` the input text after masked action augmentation."""

from __future__ import annotations

import io
import math
import os
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import read_manifest
from vla0_data.storage.rpath import arrow_source

# Characters per text line under a tile, and the line height of PIL's default font, in pixels.
_LINE_PX = 12


def pick_rows(shards: str | os.PathLike[str], n: int, split: str = "train") -> list[dict[str, Any]]:
    """``n`` rows spread evenly over the split, in order (the first and the last included)."""
    import pyarrow.parquet as pq

    from vla0_data.shards.load import shard_paths

    total = read_manifest(shards).split(split, shards).rows
    want = sorted(set(np.linspace(0, total - 1, min(n, total)).round().astype(int).tolist()))
    cols = ["images", "task", "action_text", "episode", "frame"]
    rows, start = [], 0
    for path in shard_paths(shards, split):
        src, fs = arrow_source(path)
        f = pq.ParquetFile(src, filesystem=fs)
        count = f.metadata.num_rows
        local = [i - start for i in want if start <= i < start + count]
        if local:
            t = f.read(columns=cols)
            rows += [t.slice(i, 1).to_pylist()[0] for i in local]
        start += count
    return rows


def masked_text(row: dict[str, Any], seed: int = 0, epoch: int = 0) -> str:
    """The action text as the model's input shows it in training (the official masking)."""
    from vla0_data.core.masking import MaskingConfig, mask_positions, masking_rng
    from vla0_data.shards.load import sample_key

    cfg = MaskingConfig()
    text = row["action_text"]
    pos = mask_positions(len(text), masking_rng(seed, epoch, sample_key(row["episode"], row["frame"])), cfg)
    chars = list(text)
    for p in pos:
        chars[int(p)] = cfg.mask_char
    return "".join(chars)


def preview_grid(
    shards: str | os.PathLike[str],
    out: str | os.PathLike[str],
    n: int = 16,
    masked: bool = False,
    split: str = "train",
    rows: list[dict[str, Any]] | None = None,
) -> Path:
    """Draw ``n`` rows (images with their captions) into one PNG at ``out``; ``rows``: these
    instead of the split's (a mixture's, each captioned with its member)."""
    from PIL import Image, ImageDraw

    if n < 1:
        raise Vla0Error(f"--n must be at least 1, got {n}")
    rows = pick_rows(shards, n, split) if rows is None else rows
    tiles = [Image.open(io.BytesIO(r["images"][0]["bytes"])).convert("RGB") for r in rows]
    w, h = tiles[0].size
    width_chars = max(20, w // 6)
    captions = []
    for r in rows:
        where = f"{r['member']}: " if "member" in r else ""
        lines = [
            f"{where}episode {r['episode']} frame {r['frame']}",
            *textwrap.wrap(r["task"], width_chars)[:2],
        ]
        lines += ["target:", *textwrap.wrap(r["action_text"], width_chars)]
        if masked:
            lines += ["input (masked):", *textwrap.wrap(masked_text(r), width_chars)]
        captions.append(lines)
    text_h = _LINE_PX * max(len(c) for c in captions) + 6
    cols = math.ceil(math.sqrt(len(rows)))
    grid_rows = math.ceil(len(rows) / cols)
    sheet = Image.new("RGB", (cols * w, grid_rows * (h + text_h)), "white")
    draw = ImageDraw.Draw(sheet)
    for k, (tile, lines) in enumerate(zip(tiles, captions, strict=True)):
        x, y = (k % cols) * w, (k // cols) * (h + text_h)
        sheet.paste(tile, (x, y))
        for j, line in enumerate(lines):
            draw.text((x + 3, y + h + 3 + j * _LINE_PX), line, fill="black")
    from vla0_data.io.durable import written

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with written(out) as tmp:  # a .jpg asked for is a JPEG; anything else a PNG
        sheet.save(tmp, format="JPEG" if out.suffix.lower() in (".jpg", ".jpeg") else "PNG")
    return out
