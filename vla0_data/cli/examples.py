"""One example per command, shown at the end of its ``--help``."""

from __future__ import annotations

EXAMPLES: dict[str, str] = {
    "stats": "vla0-data stats run1.bag run2.bag --pipeline spec.toml --out stats.json",
    "convert": "vla0-data convert run1.bag run2.bag --pipeline spec.toml --out shards/ -H 8",
    "export": "vla0-data export run1.bag --pipeline spec.toml --out my_dataset/ --robot-type so100",
    "mix": "vla0-data mix arms.toml --out mixes/arms",
    "train": "vla0-data train shards/ --out runs/so100 --config examples/train/cpu-smoke.toml",
    "predict": "vla0-data predict runs/so100 --shards shards/ --episodes 0 --out preds.jsonl",
    "validate": "vla0-data validate shards/ --bins-sweep 250,1000 --report report.json --plot report.png",
    "jumpstart": "vla0-data jumpstart --steps 20000 --seeds 3 --report js.json --plot js.png",
    "encode": "vla0-data encode ep0.parquet --stats stats.json --horizon 8 --bins 1000",
    "inspect": "vla0-data inspect run.mcap --suggest-pipeline spec.toml",
    "doctor": "vla0-data doctor run1.bag run2.bag --pipeline spec.toml --plot doctor.png",
    "preview": "vla0-data preview shards/ --out preview.png --n 16 --masked",
    "prompt": "vla0-data prompt -H 8 -D 7 -B 1000",
}


def epilog(command: str) -> str | None:
    """The example as a click epilog (``\\b`` keeps click from re-wrapping the line)."""
    example = EXAMPLES.get(command)
    return f"\b\nExample:\n  {example}" if example else None
