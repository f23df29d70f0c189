"""Stats JSON files (``schemas/stats.schema.json``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vla0_data.core.stats import ActionStats, check_magnitudes
from vla0_data.errors import SchemaError
from vla0_data.io.jsonfile import read_json, write_json_atomic


def save_stats(stats: ActionStats, path: str | os.PathLike[str], sources: Sequence[str] = ()) -> Path:
    doc = stats.to_dict()
    if sources:
        doc["source"] = [str(s) for s in sources]
    return write_json_atomic(path, doc)


def load_stats(path: str | os.PathLike[str]) -> ActionStats:
    doc = read_json(path, schema="stats")
    d = len(doc["names"])
    for key in ("min", "max", "mean", "std", "q01", "q99"):
        if key in doc and len(doc[key]) != d:
            raise SchemaError(f"{path}: field {key!r} has {len(doc[key])} values for {d} names")
    if "quantile_sketch" in doc and len(doc["quantile_sketch"]["dims"]) != d:
        raise SchemaError(f"{path}: field 'quantile_sketch/dims' has the wrong length for {d} names")
    check_magnitudes(
        {k: doc[k] for k in ("min", "max", "mean", "std", "q01", "q99") if k in doc}, doc["names"], str(path)
    )
    lo, hi = np.asarray(doc["min"]), np.asarray(doc["max"])
    if (lo > hi).any():
        i = int(np.argmax(lo > hi))
        raise SchemaError(f"{path}: dimension {i} ({doc['names'][i]!r}) has min {lo[i]} > max {hi[i]}")
    return ActionStats.from_dict(doc)
