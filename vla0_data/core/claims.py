"""What the shards may claim about their actions' kind and units, and on what basis: stated by
the pipeline spec, told by the dimension names, or assumed (the spec's defaults, which nothing
confirms). Pure: names and the spec's [robot] values in, claims out."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

DEFAULT_KIND = "absolute"
DEFAULT_UNITS = ("rad",)
_VELOCITY = re.compile(r"(^|[._])(vel|velocity|velocities|speed|qd|dq|twist)([._\d[]|$)|_dot$", re.I)
# A dimension name's unit suffix (``elbow_deg``, ``x_mm``, ``shoulder.pos`` is none of them).
_UNIT = re.compile(r"(?:^|[._])(deg|degrees|rad|radians|mm|m|cm|pct|percent)$", re.I)
_CANONICAL = {"degrees": "deg", "radians": "rad", "percent": "pct"}


def unit_of_name(name: str) -> str | None:
    m = _UNIT.search(name)
    return _CANONICAL.get(m.group(1).lower(), m.group(1).lower()) if m else None


def action_claims(names: Sequence[str], kind: str, units: Sequence[str]) -> dict[str, Any]:
    """``{"kind": {"value", "basis"}, "units": {"value", "basis"}}``, basis one of ``spec``
    (the pipeline spec says something other than the defaults), ``names`` (the dimension names
    tell) or ``assumed`` (the defaults, which nothing confirms)."""
    if kind != DEFAULT_KIND:
        kind_claim = {"value": kind, "basis": "spec"}
    elif any(_VELOCITY.search(n) for n in names):
        kind_claim = {"value": "velocity", "basis": "names"}
    else:
        kind_claim = {"value": DEFAULT_KIND, "basis": "assumed"}
    named = [unit_of_name(n) for n in names]
    if tuple(units) != DEFAULT_UNITS:
        units_claim = {"value": list(units), "basis": "spec"}
    elif any(named):
        units_claim = {"value": [u or "unknown" for u in named], "basis": "names"}
    else:
        units_claim = {"value": list(DEFAULT_UNITS), "basis": "assumed"}
    return {"kind": kind_claim, "units": units_claim}


def describe(claims: dict[str, Any]) -> str:
    """One line for a person: ``absolute (assumed), rad (assumed)``."""
    k, u = claims["kind"], claims["units"]
    units = ", ".join(dict.fromkeys(u["value"]))
    why = {
        "spec": "the pipeline spec",
        "names": "from the dimension names",
        "assumed": "assumed: the defaults",
    }
    return f"action kind {k['value']} ({why[k['basis']]}); units {units} ({why[u['basis']]})"
