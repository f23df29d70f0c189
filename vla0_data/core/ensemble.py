"""Temporal ensembling of overlapping action chunks for closed-loop control.

Each query returns an (H, D) chunk starting at the current step. At step t, every chunk issued
at t - a (a < H) still predicts step t with its row a; the executed action is their weighted
mean. Weightings: ``"official"`` (the newest prediction 1.0, every older one 0.5), ``"mean"``
(the paper: equal weights) and ``"exp"`` (``decay ** age``). With an execution horizon k <= H the
policy is queried every k steps only; at k = H chunks no longer overlap and the ensemble
reduces to executing each chunk open-loop.
"""

from __future__ import annotations

from collections import deque
from typing import Literal

import numpy as np

from vla0_data.errors import Vla0Error

Weighting = Literal["official", "mean", "exp"]


def ensemble_weights(ages: np.ndarray, weighting: Weighting, decay: float = 0.5) -> np.ndarray:
    """Weights of predictions of one step by their ages (0 = issued now), newest first or not."""
    ages = np.asarray(ages)
    if weighting == "official":
        return np.where(ages == ages.min(), 1.0, 0.5)
    if weighting == "mean":
        return np.ones(len(ages))
    if weighting == "exp":
        return decay ** ages.astype(np.float64)
    raise Vla0Error(f"unknown ensemble weighting {weighting!r}; use 'official', 'mean' or 'exp'")


class TemporalEnsembler:
    """Streaming ensembler: ``step(chunk)`` at every control step returns the action to run."""

    def __init__(
        self,
        horizon: int,
        dims: int,
        weighting: Weighting = "official",
        decay: float = 0.5,
        execution_horizon: int = 1,
    ) -> None:
        if horizon < 1 or dims < 1:
            raise Vla0Error(f"horizon and dims must be >= 1, got {horizon} and {dims}")
        if not 1 <= execution_horizon <= horizon:
            raise Vla0Error(
                f"execution_horizon must lie in 1..{horizon} (the chunk length), got {execution_horizon}"
            )
        ensemble_weights(np.zeros(1), weighting, decay)  # validates the name
        if not 0.0 < decay <= 1.0:
            raise Vla0Error(f"decay must lie in (0, 1], got {decay}")
        self.horizon = horizon
        self.dims = dims
        self.weighting: Weighting = weighting
        self.decay = decay
        self.execution_horizon = execution_horizon
        self.reset()

    def reset(self) -> None:
        """Forget all chunks; call between episodes."""
        self._t = 0
        self._chunks: deque[tuple[int, np.ndarray]] = deque()

    @property
    def needs_query(self) -> bool:
        """Whether the policy must be queried at the current step."""
        return self._t % self.execution_horizon == 0

    def step(self, chunk: np.ndarray | None = None) -> np.ndarray:
        """Add the chunk predicted now (required exactly when ``needs_query``) and advance."""
        if chunk is not None:
            c = np.asarray(chunk, dtype=np.float64)
            if c.shape != (self.horizon, self.dims):
                raise Vla0Error(f"expected a ({self.horizon}, {self.dims}) chunk, got shape {c.shape}")
            if not self.needs_query:
                raise Vla0Error(
                    f"step {self._t} is not a query step for execution horizon {self.execution_horizon}"
                )
            self._chunks.append((self._t, c))
        elif self.needs_query:
            raise Vla0Error(f"step {self._t} needs a new chunk (execution horizon {self.execution_horizon})")
        while self._chunks and self._t - self._chunks[0][0] >= self.horizon:
            self._chunks.popleft()
        ages = np.array([self._t - t0 for t0, _ in self._chunks])
        preds = np.stack([c[a] for a, (_, c) in zip(ages, self._chunks, strict=True)])
        w = ensemble_weights(ages, self.weighting, self.decay)
        self._t += 1
        return (w[:, None] * preds).sum(axis=0) / w.sum()
