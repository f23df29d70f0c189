"""A spec to start from for a LeRobot dataset (``inspect --suggest-pipeline``): its own defaults,
or when no feature is named like an action, one whose action the user fills in."""

from __future__ import annotations

from typing import TYPE_CHECKING

from vla0_data.errors import Vla0Error
from vla0_data.sources.suggest import COMMAND, PLACEHOLDER, Suggestion

if TYPE_CHECKING:
    from vla0_data.sources.lerobot.recording import LeRobotRecording


def suggest(rec: LeRobotRecording) -> Suggestion:
    """The dataset's own defaults; when no feature is named like an action, a spec whose action
    the user fills in, with a note saying so."""
    try:
        return Suggestion(rec.default_spec())
    except Vla0Error:
        pass
    candidates = [k for k, f in rec.features.items() if f.get("dtype") not in ("video", "image")]
    named = [k for k in candidates if COMMAND.search(k)]
    action = named[0] if named else None
    spec = rec.default_spec(action=action or PLACEHOLDER, check=False)
    notes = (
        (f"the action feature was guessed from its name: {action!r}; check it",)
        if action
        else (
            f"no feature is named like an action: replace {PLACEHOLDER!r} in [action.vector] with the "
            f"feature holding the actions (features: {', '.join(candidates)})",
        )
    )
    return Suggestion(spec, notes)
