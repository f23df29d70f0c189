"""The dataset card of a shards folder: a ``README.md`` in the Hugging Face dataset card format
(a YAML header the hub reads, then what a person needs), so that a folder pushed to a hub
repository reads right. Built from the manifest alone: pure, no I/O."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import tomli_w

from vla0_data.shards.manifest import Manifest

CARD = "README.md"
SPLIT_NAMES = {"train": "train", "val": "validation"}


def size_category(rows: int) -> str:
    """The hub's ``size_categories`` bucket for ``rows`` rows."""
    bounds = [(1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"), (1_000_000, "100K<n<1M")]
    bounds += [(10_000_000, "1M<n<10M"), (100_000_000, "10M<n<100M")]
    return next((label for bound, label in bounds if rows < bound), "n>100M")


def header(rows: int, tags: Sequence[str], data_files: Mapping[str, str], pretty_name: str = "") -> list[str]:
    """The YAML front matter: license placeholder, task category, size, tags, the splits' files."""
    lines = ["---", "license: other  # the recordings' license: replace before publishing"]
    if pretty_name:
        lines.append(f"pretty_name: {_yaml_str(pretty_name)}")
    lines += ["task_categories:", "- robotics", "tags:", *(f"- {_yaml_str(t)}" for t in tags)]
    lines += ["size_categories:", f"- {size_category(rows)}", "configs:", "- config_name: default"]
    lines.append("  data_files:")
    for split, pattern in data_files.items():
        lines += [f"  - split: {split}", f"    path: {_yaml_str(pattern)}"]
    return [*lines, "---"]


def table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table."""
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return out + ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]


def dropped_table(dropped: Mapping[str, Mapping[str, int]]) -> list[str]:
    if not dropped:
        return ["Nothing was dropped."]
    return table(
        ["stream", "reason", "count"], [(s, r, n) for s, rs in dropped.items() for r, n in rs.items()]
    )


def shards_card(manifest: Manifest) -> str:
    """The card of the shards ``manifest`` describes."""
    m = manifest
    a, im = m.action, m.image
    rows = sum(m.counts.frames.values())
    splits = {SPLIT_NAMES.get(k, k): f"data/{k}-*.parquet" for k, s in m.splits.items() if s.shards}
    name = str(m.config.get("name", "vla0-data shards"))
    formats = sorted({s.format for s in m.sources})
    lines = header(rows, ["vla0-data", "VLA-0", *formats], splits, name)
    lines += [
        "",
        f"# {name}",
        "",
        f"Supervised fine-tuning shards for a [VLA-0](https://github.com/NVlabs/vla0)-style policy, "
        f"written by vla0-data {m.tool_version}: one row per frame, an image of "
        f"{len(im.cameras)} camera(s) ({', '.join(im.cameras)}) tiled at {im.width}x{im.height} each, "
        f"the instruction, and the next {a.horizon} actions of {a.dims} dimensions as text: each "
        f"value normalised with the training split's min/max and quantised to an integer 0..{a.bins}.",
        "",
        "## Loading",
        "",
        "```python",
        "from datasets import load_dataset",
        "",
        'ds = load_dataset("PATH", streaming=True)  # this folder, or the hub repository it is pushed to',
        "```",
        "",
        "`vla0_data.shards.load_shards(folder)` also checks the manifest's hashes and applies masked "
        "action augmentation as rows are read; `manifest.json` holds everything needed to decode "
        "the action text (stats, H, D, B).",
        "",
        "## Splits",
        "",
        *table(
            ["split", "episodes", "rows", "shards"],
            [
                (k, m.counts.episodes.get(k, 0), m.counts.frames.get(k, 0), len(s.shards))
                for k, s in m.splits.items()
            ],
        ),
        "",
        "## Actions",
        "",
        f"{a.horizon} steps x {a.dims} dimensions, B = {a.bins}, at {m.config.get('fps', '?')} Hz; "
        f"stats {m.stats_source} over the training split; {_claims_line(m)}.",
        "",
        *table(
            ["dimension", "min", "max"],
            [
                (n, f"{lo:.6g}", f"{hi:.6g}")
                for n, lo, hi in zip(a.names, m.stats["min"], m.stats["max"], strict=True)
            ],
        ),
        "",
        "## Sources",
        "",
        *table(
            ["source", "format", "episodes", "fingerprint"],
            [(s.name, s.format, s.episodes, f"`{s.fingerprint[:16]}`") for s in m.sources],
        ),
        "",
        *drops_and_pipeline(m.counts.dropped, m.config),
    ]
    return "\n".join(lines)


def drops_and_pipeline(dropped: Mapping[str, Mapping[str, int]], config: Mapping[str, Any]) -> list[str]:
    """A card's last sections: what was dropped, and the pipeline spec that read the recordings."""
    pipeline = tomli_w.dumps(dict(config)).rstrip()
    return ["## Dropped", "", *dropped_table(dropped), "", "## Pipeline", "", "```toml", pipeline, "```", ""]


def _claims_line(m: Manifest) -> str:
    from vla0_data.core.claims import describe
    from vla0_data.shards.inspect import claims_of

    return describe(claims_of(m))


def _yaml_str(text: str) -> str:
    """A YAML scalar that stays a string (quoted where plain YAML would read it otherwise)."""
    plain = text.replace("-", "").replace("_", "").replace(".", "").replace(" ", "").replace("/", "")
    return text if plain.isalnum() and not text[0].isdigit() else json.dumps(text)
