"""The prediction replay: a model's predicted action strings decoded, ensembled and replayed
beside the original actions, with a verdict like the codec rows' (end-effector error against a
threshold, and the share of strings that did not decode ``ok``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vla0_data.core.codec import ActionCodec
from vla0_data.errors import Vla0Error
from vla0_data.validate.inputs import EpisodeActions, ValidationInput
from vla0_data.validate.metrics import compare
from vla0_data.validate.replay import Trajectory, replay
from vla0_data.validate.sweep import Setup, aggregate, ensemble, row_threshold


@dataclass
class Predicted:
    """The replayed predictions' rows (metrics, frames, threshold) and decoding statuses."""

    rows: list[tuple[dict[str, Any], int, float]] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)

    def add(
        self,
        s: Setup,
        inp: ValidationInput,
        ep: EpisodeActions,
        texts: list[str],
        ref: Trajectory,
        q0: np.ndarray,
        plot: dict[str, Any] | None,
    ) -> None:
        """Replay episode ``ep``'s predicted strings beside ``ref``; ``plot`` (the plotted
        episode's, or None) gets the trajectory."""
        codec = ActionCodec(inp.stats, inp.horizon, inp.bins)
        if len(texts) != len(ep.actions):
            raise Vla0Error(
                f"predictions for episode {ep.episode}: {len(texts)} strings for {len(ep.actions)} frames"
            )
        chunks, st = codec.decode_array(texts)
        for x in st:
            self.statuses[x.value] = self.statuses.get(x.value, 0) + 1
        traj = replay(s.arm, s.drive, ensemble(chunks), q0, inp.fps)
        metrics, ee = compare(ref, traj, s.joint_names, s.drive.gripper is not None)
        self.rows.append((metrics, len(ep.actions), row_threshold(s, codec, ref, len(ep.actions))))
        if plot is not None:
            plot["predicted"] = traj
            plot["ee"]["predicted"] = ee


def predicted_row(
    parts: list[tuple[dict[str, Any], int, float]],
    statuses: dict[str, int],
    override: float | None,
    codec_override: float | None,
    max_undecoded_share: float,
) -> dict[str, Any]:
    agg = aggregate([m for m, _, _ in parts], [n for _, n, _ in parts])
    thr = override if override is not None else codec_override
    thr = thr if thr is not None else min(t for _, _, t in parts)
    total = sum(statuses.values())
    share = (total - statuses.get("ok", 0)) / total if total else 0.0
    return agg | {
        "statuses": statuses,
        "threshold_mm": float(thr),
        "undecoded_share": share,
        "max_undecoded_share": max_undecoded_share,
        "pass": bool(agg["ee_max_mm"] <= thr and share <= max_undecoded_share),
    }
