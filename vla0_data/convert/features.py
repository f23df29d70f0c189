"""The row schema of the shards, as ``datasets.Features``.

Written with the ``huggingface`` schema metadata, so ``datasets.load_dataset("parquet", ...)``
yields PIL images, and in TRL's conversational prompt-completion form (``images``, ``prompt``,
``completion``) so that ``SFTTrainer`` trains on the action text alone.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pyarrow as pa

if TYPE_CHECKING:
    from datasets import Features


def row_features(horizon: int, dims: int) -> Features:
    # datasets (with pandas) takes most of a second to import: only the commands that write or
    # read shards pay for it, not --help, inspect or stats
    from datasets import Features, Image, List, Value

    messages = List(
        {"role": Value("string"), "content": List({"type": Value("string"), "text": Value("string")})}
    )
    return Features(
        {
            "images": List(Image()),
            "prompt": messages,
            "completion": messages,
            "action_text": Value("string"),
            "actions": List(List(Value("float64"), length=dims), length=horizon),
            "action_pad": List(Value("bool"), length=horizon),
            "state": List(Value("float64")),
            "episode": Value("int64"),
            "frame": Value("int64"),
            "timestamp": Value("float64"),
            "task": Value("string"),
            "source": Value("string"),
        }
    )


# Columns that depend on the stats or on the episode's place among all sources: known only once
# every source is scanned, so they are added at assembly rather than stored in the parts.
LATE = ("completion", "action_text", "episode")


def part_schema(horizon: int, dims: int) -> pa.Schema:
    """The row schema less the LATE columns: what a per-episode part file holds."""
    full = row_features(horizon, dims).arrow_schema
    return pa.schema([f for f in full if f.name not in LATE])
