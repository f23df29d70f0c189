"""Action chunks: the next H actions from every frame of an episode."""

from __future__ import annotations

from typing import Literal

import numpy as np

from vla0_data.errors import Vla0Error

EndPolicy = Literal["repeat", "drop"]


def chunk_actions(
    actions: np.ndarray, horizon: int, end: EndPolicy = "repeat"
) -> tuple[np.ndarray, np.ndarray]:
    """(T, D) actions -> (T', H, D) chunks and a (T', H) mask that is True where padded.

    ``end="repeat"`` (official) keeps all T frames and repeats the episode's last action past
    its end; ``end="drop"`` keeps only the T - H + 1 frames whose chunk lies inside the episode.
    """
    a = np.asarray(actions)
    if a.ndim != 2:
        raise Vla0Error(f"chunk_actions expects (T, D) actions, got shape {a.shape}")
    if horizon < 1:
        raise Vla0Error(f"horizon must be >= 1, got {horizon}")
    if end not in ("repeat", "drop"):
        raise Vla0Error(f"end policy must be 'repeat' or 'drop', got {end!r}")
    t = a.shape[0]
    n = t if end == "repeat" else max(t - horizon + 1, 0)
    idx = np.arange(n)[:, None] + np.arange(horizon)[None, :]
    pad = idx >= t
    return a[np.minimum(idx, max(t - 1, 0))], pad
