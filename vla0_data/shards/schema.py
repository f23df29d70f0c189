"""The row schema of the shards: an Arrow schema carrying ``datasets.Features`` metadata.

Written with the ``huggingface`` schema metadata, so ``datasets.load_dataset("parquet", ...)``
yields PIL images, and in TRL's conversational prompt-completion form (``images``, ``prompt``,
``completion``) so that ``SFTTrainer`` trains on the action text alone.

Built with pyarrow alone: importing ``datasets`` (and pandas with it) costs most of a second,
which every conversion would pay at start-up. ``tests/shards`` checks that this schema equals
``datasets.Features(...).arrow_schema`` field for field and byte for byte in its metadata.
"""

from __future__ import annotations

import json
from typing import Any

import pyarrow as pa


def _value(dtype: str) -> dict[str, Any]:
    return {"dtype": dtype, "_type": "Value"}


def _list(feature: Any, length: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"feature": feature}
    if length is not None:
        out["length"] = length
    out["_type"] = "List"
    return out


def _features(horizon: int, dims: int) -> dict[str, Any]:
    """The ``datasets`` feature dict, in the exact key order ``Features.to_dict()`` gives."""
    messages = _list(
        {"role": _value("string"), "content": _list({"type": _value("string"), "text": _value("string")})}
    )
    return {
        "images": _list({"_type": "Image"}),
        "prompt": messages,
        "completion": messages,
        "action_text": _value("string"),
        "actions": _list(_list(_value("float64"), dims), horizon),
        "action_pad": _list(_value("bool"), horizon),
        "state": _list(_value("float64")),
        "episode": _value("int64"),
        "frame": _value("int64"),
        "timestamp": _value("float64"),
        "log_time_ns": _value("int64"),
        "task": _value("string"),
        "source": _value("string"),
    }


def row_schema(horizon: int, dims: int) -> pa.Schema:
    s = pa.string()
    part = pa.struct([("type", s), ("text", s)])
    messages = pa.list_(pa.struct([("role", s), ("content", pa.list_(part))]))
    fields = [
        ("images", pa.list_(pa.struct([("bytes", pa.binary()), ("path", s)]))),
        ("prompt", messages),
        ("completion", messages),
        ("action_text", s),
        ("actions", pa.list_(pa.list_(pa.float64(), dims), horizon)),
        ("action_pad", pa.list_(pa.bool_(), horizon)),
        ("state", pa.list_(pa.float64())),
        ("episode", pa.int64()),
        ("frame", pa.int64()),
        ("timestamp", pa.float64()),  # seconds since the episode's first tick, for every source
        ("log_time_ns", pa.int64()),  # the recording's own clock (a bag's log time); null where it has none
        ("task", s),
        ("source", s),
    ]
    meta = json.dumps({"info": {"features": _features(horizon, dims)}})
    return pa.schema(fields, metadata={"huggingface": meta})


# Columns that depend on the stats or on the episode's place among all sources: known only once
# every source is scanned, so they are added at assembly rather than stored in the parts.
LATE = ("completion", "action_text", "episode")


def part_schema(horizon: int, dims: int) -> pa.Schema:
    """The row schema less the LATE columns: what a per-episode part file holds."""
    full = row_schema(horizon, dims)
    return pa.schema([f for f in full if f.name not in LATE])
