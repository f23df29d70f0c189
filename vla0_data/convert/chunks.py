"""Action chunks of one episode, respecting holes in its timeline."""

from __future__ import annotations

import numpy as np

from vla0_data.core.chunking import EndPolicy, chunk_actions


def episode_chunks(
    actions: np.ndarray, ticks: np.ndarray, horizon: int, end: EndPolicy
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(chunks (N, H, D), pad (N, H), keep (N,)) for an episode's planned frames.

    A chunk never reaches across dropped ticks: each run of consecutive ticks is chunked on its
    own, so its end is padded (``repeat``) or its last H - 1 frames are not used (``drop``).
    """
    n, d = actions.shape
    chunks = np.zeros((n, horizon, d))
    pad = np.zeros((n, horizon), dtype=bool)
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return chunks, pad, keep
    cuts = np.flatnonzero(np.diff(ticks) != 1) + 1
    for lo, hi in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [n]]), strict=True):
        c, p = chunk_actions(actions[lo:hi], horizon, end)
        chunks[lo : lo + len(c)] = c
        pad[lo : lo + len(c)] = p
        keep[lo : lo + len(c)] = True
    return chunks, pad, keep
