"""Actions derived from states, for recordings that hold no command stream. Pure numpy.

Every format derives them here, the same way: ``next_state`` (the action at a tick is the state
at the next tick, an absolute target) or ``delta`` (that state minus this one). The last tick has
no next state; its action is NaN, and the caller drops and counts it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

DERIVED = ("next_state", "delta")


def derive_actions(states: np.ndarray, source: str) -> np.ndarray:
    """(N, D) actions from (N, D) states, one per tick; the last row NaN."""
    if source not in DERIVED:
        raise ValueError(f"actions derive from states as {' or '.join(DERIVED)}, not {source!r}")
    nxt = np.full_like(states, np.nan, dtype=np.float64)
    nxt[:-1] = states[1:]
    return nxt if source == "next_state" else nxt - states


def has_next(sound: np.ndarray) -> np.ndarray:
    """Per tick, whether the next tick exists and is itself sound (``sound``: per tick)."""
    out = np.zeros(len(sound), dtype=bool)
    out[:-1] = sound[1:]
    return out


def derived_names(state_names: Sequence[str], source: str) -> tuple[str, ...]:
    """The action dimensions' names: the states' own for targets, ``d_<name>`` for deltas."""
    return tuple(state_names) if source == "next_state" else tuple(f"d_{n}" for n in state_names)
