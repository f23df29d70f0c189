"""The dataset card of an exported LeRobot dataset: ``README.md`` in the Hugging Face dataset card
format, as a dataset pushed by lerobot carries one (the YAML header the hub reads, then what a
person needs: features, sources, stats, the pipeline, what was dropped)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from vla0_data.shards.card import drops_and_pipeline, header, table


def lerobot_card(info: Mapping[str, Any], stats: Mapping[str, Any], report: Mapping[str, Any]) -> str:
    """The card of a LeRobot v3.0 dataset from its ``meta/info.json`` and ``meta/stats.json``
    documents and export's report (``meta/vla0_export.json``)."""
    name = str(report["config"].get("name", "dataset"))
    robot = str(info.get("robot_type") or "")
    tags = ["LeRobot", "vla0-data", *([robot] if robot else [])]
    features = info.get("features", {})
    lines = header(int(info["total_frames"]), tags, {"train": "data/*/*.parquet"}, name)
    lines += [
        "",
        f"# {name}",
        "",
        f"A LeRobot {info.get('codebase_version', 'v3.0')} dataset of {info['total_episodes']} "
        f"episode(s) and {info['total_frames']} frames at {info['fps']} fps"
        + (f" from a {robot}" if robot else "")
        + f", exported by {report['tool']} from {len(report['sources'])} recording(s).",
        "",
        "```python",
        "from lerobot.datasets.lerobot_dataset import LeRobotDataset",
        "",
        'ds = LeRobotDataset("REPO_ID", root="PATH")  # this folder, or the hub repository it is pushed to',
        "```",
        "",
        "## Features",
        "",
        *table(
            ["feature", "dtype", "shape", "names"],
            [
                (k, f.get("dtype"), f.get("shape"), ", ".join(map(str, f.get("names") or [])) or "")
                for k, f in features.items()
            ],
        ),
        "",
        "## Actions and state",
        "",
        *table(
            ["feature", "dimension", "min", "max", "mean"],
            [
                (k, n, f"{lo:.6g}", f"{hi:.6g}", f"{m:.6g}")
                for k in ("action", "observation.state")
                if k in stats
                for n, lo, hi, m in zip(
                    features.get(k, {}).get("names") or range(len(stats[k]["min"])),
                    stats[k]["min"],
                    stats[k]["max"],
                    stats[k]["mean"],
                    strict=True,
                )
            ],
        ),
        "",
        "## Sources",
        "",
        *table(
            ["recording", "fingerprint"],
            [(s["name"], f"`{s['fingerprint'][:16]}`") for s in report["sources"]],
        ),
        "",
        *drops_and_pipeline(report["dropped"], report["config"]),
        "## meta/info.json",
        "",
        "```json",
        json.dumps(dict(info), indent=2),
        "```",
        "",
    ]
    return "\n".join(lines)
