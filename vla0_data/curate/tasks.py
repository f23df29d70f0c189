"""Task text: instructions that are empty, placeholders, or shared by episodes that differ."""

from __future__ import annotations

import re

import numpy as np

_PLACEHOLDER = re.compile(
    r"^\W*(|task|tasks|default|default task|none|null|nil|n/?a|todo|tbd|placeholder|test|demo|"
    r"unknown|untitled|debug|example|sample|instruction|prompt|\.\.\.|\?+|-+|<.*>|\{.*\}|task[ _-]?\d+)\W*$",
    re.IGNORECASE,
)


def task_problem(text: str) -> str | None:
    """``empty``, ``placeholder`` or None for a real instruction."""
    if not text.strip():
        return "empty"
    if _PLACEHOLDER.match(text.strip()):
        return "placeholder"
    return None


def shared_tasks(texts: list[str], means: np.ndarray, spread: np.ndarray, factor: float = 0.5) -> list[int]:
    """Episodes whose instruction another episode shares although their mean actions lie far
    apart: more than ``factor`` of a dimension's range (``spread``, (D,)) on some dimension.
    ``means`` (E, D): each episode's mean action. Only groups of real instructions count."""
    out: set[int] = set()
    groups: dict[str, list[int]] = {}
    for i, t in enumerate(texts):
        if task_problem(t) is None:
            groups.setdefault(t, []).append(i)
    m = np.asarray(means, dtype=np.float64)
    limit = factor * np.asarray(spread, dtype=np.float64)
    for members in groups.values():
        if len(members) < 2:
            continue
        g = m[members]
        far = (np.abs(g[:, None, :] - g[None, :, :]) > limit[None, None, :]) & (limit > 0)
        hit = far.any(axis=2).any(axis=1)
        out.update(np.asarray(members)[hit].tolist())
    return sorted(out)
