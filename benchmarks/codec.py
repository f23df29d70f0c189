"""Codec throughput: the vectorised path against a plain-Python per-value loop."""

from __future__ import annotations

import numpy as np

from benchmarks.timing import Row, best_of_pair
from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import ActionCodec
from vla0_data.core.stats import ActionStats


def _python_encode(chunks: list, lo: list, span: list, bins: int) -> list[str]:
    out = []
    for chunk in chunks:
        toks = []
        for row in chunk:
            for d, a in enumerate(row):
                toks.append(str(round((a - lo[d]) / span[d] * bins)))
        out.append(" ".join(toks))
    return out


def _python_decode(texts: list[str], lo: list, span: list, bins: int, dims: int) -> list:
    out = []
    for t in texts:
        vals = [int(v) for v in t.split(" ")]
        out.append(
            [[lo[d] + vals[i + d] / bins * span[d] for d in range(dims)] for i in range(0, len(vals), dims)]
        )
    return out


def run(
    n_chunks: int = 20_000, horizon: int = 8, dims: int = 7, bins: int = 1000, repeat: int = 15
) -> list[Row]:
    rng = np.random.default_rng(0)
    actions = np.cumsum(rng.normal(size=(n_chunks, dims)), axis=0)
    stats = ActionStats.from_array(actions)
    codec = ActionCodec(stats, horizon, bins)
    chunks, _ = chunk_actions(actions, horizon)
    texts = codec.encode_batch(chunks)
    lo, span = stats.min.tolist(), stats.range.tolist()
    as_lists = chunks.tolist()
    assert _python_encode(as_lists[:50], lo, span, bins) == texts[:50], "baseline disagrees with the codec"

    t_enc, t_enc_py = best_of_pair(
        lambda: codec.encode_batch(chunks), lambda: _python_encode(as_lists, lo, span, bins), repeat
    )
    t_dec, t_dec_py = best_of_pair(
        lambda: codec.decode_array(texts), lambda: _python_decode(texts, lo, span, bins, dims), repeat
    )
    note = f"{n_chunks} chunks of one episode, H={horizon}, D={dims}, B={bins}"
    return [
        Row("codec encode", n_chunks / t_enc, n_chunks / t_enc_py, "chunks/s", 20, note),
        Row("codec decode", n_chunks / t_dec, n_chunks / t_dec_py, "chunks/s", 20, note),
    ]
