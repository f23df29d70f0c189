"""``vla0-data encode``: the action strings a model would learn from a file, and their error."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pyarrow.parquet as pq

from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import ActionCodec
from vla0_data.core.stats import ActionStats
from vla0_data.errors import Vla0Error
from vla0_data.io.arrays import iter_action_batches


@dataclass(frozen=True, eq=False)
class EncodePreview:
    texts: list[str]
    max_error: np.ndarray  # (D,) max |decode(encode(a)) - clip(a)| over all chunks
    bound: np.ndarray  # (D,) range / (2B)
    clipped: np.ndarray  # (D,) values outside the stats range
    episodes: int


def _episode_splits(path: str | os.PathLike[str], n: int, episode_column: str) -> list[int]:
    if str(path).lower().endswith(".parquet"):
        f = pq.ParquetFile(path)
        if episode_column in f.schema_arrow.names:
            ep = f.read(columns=[episode_column]).column(episode_column).to_numpy()
            if len(ep) != n:
                raise Vla0Error(f"{path}: column {episode_column!r} has {len(ep)} rows, actions have {n}")
            return (np.flatnonzero(np.diff(ep)) + 1).tolist()
    return []


def encode_preview(
    path: str | os.PathLike[str],
    stats: ActionStats,
    horizon: int,
    bins: int,
    column: str = "action",
    episode_column: str = "episode_index",
) -> EncodePreview:
    """Chunk each episode (split on ``episode_column`` where the file has one), encode, decode."""
    actions = np.concatenate(list(iter_action_batches(path, column)))
    if actions.shape[1] != stats.dims:
        raise Vla0Error(f"{path}: actions have {actions.shape[1]} dimensions, the stats have {stats.dims}")
    codec = ActionCodec(stats, horizon, bins)
    episodes = np.split(actions, _episode_splits(path, len(actions), episode_column))
    chunks = np.concatenate([chunk_actions(e, horizon)[0] for e in episodes])
    q = codec.quantize(chunks)
    texts = codec.text_from_values(q.values)
    decoded, _ = codec.decode_array(texts)
    err = np.abs(decoded - np.clip(chunks, stats.min, stats.max)).max(axis=(0, 1))
    return EncodePreview(texts, err, codec.bound, q.clipped, len(episodes))
