"""``vla0-data validate`` on a mixture folder: one report per member, each with its own stats.

Codec errors always: every frame's chunk encoded with the member's stats, H and B, decoded and
ensembled, against the recorded actions, per dimension, beside the quantisation bound. Where a
simulator model drives the member's actions (its manifest's ``robot`` settings, or ``--robot``),
the member's full replay report too; where none does, why not. With ``policy``, the policy's
predictions for each member, decoded with that member's stats.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from vla0_data.core.codec import ActionCodec
from vla0_data.errors import Vla0Error

REPORT_VERSION = 1


def codec_errors(codec: ActionCodec, actions: np.ndarray, names: tuple[str, ...]) -> dict[str, Any]:
    """What quantisation costs a member, per dimension, in its own units."""
    from vla0_data.validate.sweep import decode_round_trip

    decoded, clipped = decode_round_trip(codec, actions)
    err = np.abs(decoded - actions).max(axis=0)
    bound = codec.bound
    return {
        "max_abs_error": dict(zip(names, err.tolist(), strict=True)),
        "quantisation_bound": dict(zip(names, bound.tolist(), strict=True)),
        "clipped": int(np.asarray(clipped).sum()),
        "pass": bool(np.all(err <= bound * (1 + 1e-9) + 1e-12)) and not int(np.asarray(clipped).sum()),
    }


def validate_member(
    name: str,
    shards: str,
    robot_model: str | None,
    episodes: tuple[int, ...] | None,
    policy: Any = None,
    max_undecoded_share: float = 0.0,
    max_ee_error_mm: float | None = None,
    max_predicted_ee_error_mm: float | None = None,
) -> dict[str, Any]:
    from vla0_data.validate.inputs import from_shards
    from vla0_data.validate.report import validate

    inp = from_shards(shards, episodes)
    if robot_model:
        inp = replace(inp, robot=replace(inp.robot, model=robot_model))
    actions = np.concatenate([e.actions for e in inp.episodes])
    out: dict[str, Any] = {
        "name": name,
        "shards": shards,
        "dims": len(inp.names),
        "horizon": inp.horizon,
        "bins": inp.bins,
        "frames": len(actions),
    }
    codec = ActionCodec(inp.stats, inp.horizon, inp.bins)
    errors = []
    for e in inp.episodes:
        errors.append(codec_errors(codec, e.actions, inp.names))
    out["codec"] = {
        "max_abs_error": {n: max(r["max_abs_error"][n] for r in errors) for n in inp.names},
        "quantisation_bound": errors[0]["quantisation_bound"],
        "clipped": sum(r["clipped"] for r in errors),
        "pass": all(r["pass"] for r in errors),
    }
    preds = None
    if policy is not None:
        preds, out["predicted"] = _predictions(policy, name, shards, inp, codec, max_undecoded_share)
    try:
        out["simulation"] = validate(
            inp,
            max_ee_error_mm=max_ee_error_mm,
            predictions=preds,
            max_undecoded_share=max_undecoded_share,
            max_predicted_ee_error_mm=max_predicted_ee_error_mm,
        )
    except Vla0Error as e:  # no simulated arm takes this member's actions
        out["simulation_skipped"] = str(e)
    failures = [] if out["codec"]["pass"] else ["codec: decoded actions exceed the quantisation bound"]
    if "predicted" in out and out["predicted"]["undecoded_share"] > max_undecoded_share:
        failures.append(f"predictions: undecoded share {out['predicted']['undecoded_share']:.3g}")
    failures += out.get("simulation", {}).get("failures", [])
    out["passed"] = not failures
    out["failures"] = failures
    return out


def _predictions(
    policy: Any, name: str, shards: str, inp: Any, codec: ActionCodec, max_undecoded_share: float
) -> tuple[dict[int, list[str]], dict[str, Any]]:
    from vla0_data.train.predict import choose_rows, predict_records

    _, rows = choose_rows(shards, None, [e.episode for e in inp.episodes])
    texts: dict[int, list[str]] = {}
    statuses: Counter[str] = Counter()
    worst = np.zeros(len(inp.names))
    for r, rec in zip(rows, predict_records(policy, rows, member=name or None), strict=True):
        texts.setdefault(rec["episode"], []).append(rec["text"])
        statuses[rec["status"]] += 1
        worst = np.maximum(worst, np.abs(np.asarray(rec["actions"]) - np.asarray(r["actions"])).max(axis=0))
    total = sum(statuses.values())
    return texts, {
        "statuses": dict(sorted(statuses.items())),
        "undecoded_share": (total - statuses["ok"]) / total if total else 0.0,
        "max_abs_error": dict(zip(inp.names, worst.tolist(), strict=True)),
    }


def validate_mixture(
    path: str | os.PathLike[str],
    robot: str | None = None,
    episodes: tuple[int, ...] | None = None,
    policy_dir: str | os.PathLike[str] | None = None,
    max_undecoded_share: float = 0.0,
    progress: Callable[[int], None] | None = None,
    max_ee_error_mm: float | None = None,
    max_predicted_ee_error_mm: float | None = None,
) -> dict[str, Any]:
    """The per-member report (``schemas/mixture_validation.schema.json``); the thresholds apply
    to every member."""
    from vla0_data.io.schemas import validate as check_schema
    from vla0_data.mixture.manifest import read_mixture

    mix = read_mixture(path)
    policy = None
    if policy_dir is not None:
        from vla0_data.train.policy import Vla0Policy

        policy = Vla0Policy.from_pretrained(policy_dir)
    members = []
    for m in mix.members:
        members.append(
            validate_member(
                m.name,
                m.spec.shards,
                robot,
                episodes,
                policy,
                max_undecoded_share,
                max_ee_error_mm,
                max_predicted_ee_error_mm,
            )
        )
        if progress:
            progress(1)
    report = {
        "version": REPORT_VERSION,
        "mixture": str(path),
        "members": members,
        "passed": all(m["passed"] for m in members),
        "failures": [f"member {m['name']!r}: {f}" for m in members for f in m["failures"]],
    }
    check_schema(report, "mixture_validation", "mixture validation report")
    return report


def validate_request(req: Any, bar: Any) -> dict[str, Any]:
    """``vla0-data validate MIXTURE_DIR``: the flags that apply to every member."""
    unsupported = [
        flag
        for flag, given in (
            ("--pipeline/--camera/--state/--action", req.spec_flags),
            ("--bins-sweep", bool(req.bins_sweep)),
            ("--predictions", req.predictions is not None),
            ("--stats", req.stats_file is not None),
            ("--plot", req.plot is not None),
            ("--actuators/--units/--action-kind", bool(req.actuators or req.units or req.action_kind)),
            ("--fps", req.fps is not None),
        )
        if given
    ]
    if unsupported:
        raise Vla0Error(
            f"{req.sources[0]}: a mixture is validated member by member with each member's own "
            f"settings: {', '.join(unsupported)} apply to one shard folder (validate that member's)"
        )
    from vla0_data.mixture.manifest import read_mixture

    with bar("members", len(read_mixture(req.sources[0]).members), "members") as advance:
        return validate_mixture(
            req.sources[0],
            req.robot,
            req.episodes,
            req.policy,
            req.max_undecoded_share,
            advance,
            req.max_ee_error_mm,
            req.max_predicted_ee_error_mm,
        )
