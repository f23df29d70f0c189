"""Sparse teacher guidance for on-policy RL (VLAJS), the pure parts: no torch, no simulator.

A teacher (a VLA-0 policy, or a script) is asked now and then for an (H, D) chunk; its advice is
turned into a *delta* from the current state and spread over the next ``window`` control steps
as equal increments. The schedule decides when the teacher may be asked: on at most ``cap`` of
the rollout steps, less as returns improve, and never again once recent returns have improved
monotonically by more than ``switch_off_gain``. Every decision is logged.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error

Teacher = Callable[[Mapping[str, Any]], np.ndarray]  # observation -> (H, D) absolute targets


def discretize(delta: np.ndarray, window: int) -> np.ndarray:
    """(window, D) equal increments that add up to ``delta``: the teacher's low-rate action as
    per-step targets for the next ``window`` control steps."""
    if window < 1:
        raise Vla0Error(f"the guidance window must be >= 1 step, got {window}")
    d = np.asarray(delta, dtype=np.float64)
    return np.repeat(d[None] / window, window, axis=0)


@dataclass(frozen=True)
class TeacherAdapter:
    """Any teacher -> a delta from the current state, in the learner's action units.

    ``step`` picks which row of the chunk is the goal (the last by default: where the teacher
    wants to be H steps from now); ``action_scale`` is how far one unit of the learner's action
    moves a joint in one control step, so targets are comparable to the policy's mean action."""

    teacher: Teacher
    action_scale: np.ndarray
    step: int = -1

    def delta(self, observation: Mapping[str, Any], state: np.ndarray) -> np.ndarray:
        return self.delta_of(self.teacher(observation), state)

    def delta_of(self, chunk: Any, state: np.ndarray) -> np.ndarray:
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != len(state):
            raise Vla0Error(f"the teacher returned shape {chunk.shape}; expected (H, {len(state)})")
        return (chunk[self.step] - state) / self.action_scale


@dataclass(frozen=True)
class ScheduleConfig:
    cap: float = 0.2  # largest share of rollout steps on which the teacher is asked
    window: int = 5  # control steps each teacher answer covers
    decay: float = 1.0  # rate = cap * (1 - progress) ** decay, progress = recent return / return_scale
    return_scale: float = 1.0  # the return of a solved episode (1 for a sparse success reward)
    history: int = 5  # updates looked back on by the switch-off rule
    switch_off_gain: float = 0.25  # ... which fires when returns rose monotonically by more than this
    coef: float = 0.5  # weight of the directional loss while guidance is on

    def __post_init__(self) -> None:
        if not 0.0 <= self.cap <= 1.0:
            raise Vla0Error(f"the query cap must lie in [0, 1], got {self.cap}")
        if self.history < 2:
            raise Vla0Error(f"the switch-off rule needs a history of >= 2 updates, got {self.history}")


@dataclass
class GuidanceSchedule:
    """State of the schedule over training: call :meth:`rate` before a rollout, :meth:`update`
    after it with the rollout's mean episode return."""

    config: ScheduleConfig = field(default_factory=ScheduleConfig)
    active: bool = True
    returns: list[float] = field(default_factory=list)
    log: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.config.cap == 0.0:  # no teacher at all: plain PPO
            self.active = False

    def rate(self) -> float:
        if not self.active:
            return 0.0
        c = self.config
        recent = float(np.mean(self.returns[-c.history :])) if self.returns else 0.0
        progress = float(np.clip(recent / c.return_scale, 0.0, 1.0))
        return c.cap * (1.0 - progress) ** c.decay

    def budget(self, steps: int) -> int:
        """Most teacher queries allowed in a rollout of ``steps`` steps (over all environments)."""
        return int(np.floor(self.rate() * steps + 1e-9))

    @property
    def coef(self) -> float:
        return self.config.coef if self.active else 0.0

    def update(self, mean_return: float, update: int, timesteps: int, queries: int, steps: int) -> None:
        c = self.config
        was = self.active
        self.returns.append(float(mean_return))
        recent = self.returns[-c.history :]
        rising = len(recent) == c.history and all(b >= a for a, b in itertools.pairwise(recent))
        gain = recent[-1] - recent[0] if len(recent) > 1 else 0.0
        if self.active and rising and gain > c.switch_off_gain:
            self.active = False
        self.log.append(
            {
                "update": update,
                "timesteps": timesteps,
                "mean_return": float(mean_return),
                "queries": queries,
                "query_share": queries / steps if steps else 0.0,
                "rate_next": self.rate(),
                "coef_next": self.coef,
                "guidance": "switched_off" if was and not self.active else ("on" if self.active else "off"),
                "reason": (
                    f"returns rose monotonically over {c.history} updates by {gain:.3g} > {c.switch_off_gain}"
                    if was and not self.active
                    else ""
                ),
            }
        )
