"""``vla0-data predict``: a trained policy on held-out shard rows, against the ground truth."""

from __future__ import annotations

import itertools
import os
from collections import Counter
from typing import Any

import numpy as np

from vla0_data.convert.manifest import read_manifest
from vla0_data.data import load_shards


def predict_report(
    policy_dir: str | os.PathLike[str], shards: str | os.PathLike[str], n: int = 32, batch_size: int = 8
) -> dict[str, Any]:
    """Decode statuses and per-dimension absolute error (physical units) on ``n`` rows of the
    validation split (the train split when there is none)."""
    from vla0_data.train.policy import Vla0Policy

    policy = Vla0Policy.from_pretrained(policy_dir)
    split = "val" if "val" in read_manifest(shards)["splits"] else "train"
    rows = list(itertools.islice(load_shards(shards, split=split, masking=None), n))
    statuses: Counter[str] = Counter()
    errors = []
    for i in range(0, len(rows), batch_size):
        chunk = rows[i : i + batch_size]
        images = [policy.split_tiles(r["images"][0]) for r in chunk]
        for r, p in zip(chunk, policy.predict_batch(images, [r["task"] for r in chunk]), strict=True):
            statuses[p.status.value] += 1
            errors.append(np.abs(p.actions - np.asarray(r["actions"])))
    err = np.stack(errors) if errors else np.zeros((0, policy.codec.horizon, policy.codec.dims))
    names = list(policy.codec.stats.names)
    return {
        "split": split,
        "rows": len(rows),
        "statuses": dict(statuses),
        "mean_abs_error": dict(zip(names, err.mean(axis=(0, 1)).tolist(), strict=True)) if len(err) else {},
        "max_abs_error": dict(zip(names, err.max(axis=(0, 1)).tolist(), strict=True)) if len(err) else {},
        "quantisation_bound": dict(zip(names, policy.codec.bound.tolist(), strict=True)),
    }
