"""``vla0-data validate``: what quantisation and decoding cost on a simulated arm.

For each episode, the actions are encoded with the shards' stats, H and B, decoded back,
temporally ensembled as at run time, and replayed in MuJoCo beside the original actions from the
same initial state. The report (``schemas/validation.schema.json``) has one row per B with joint,
end-effector and gripper errors, the codec's own round-trip error and the threshold the row is
held to; consistency checks name the likely cause when stats, dimension order or units are wrong.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vla0_data.config.pipeline import PipelineSpec, RobotSpec
from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import ActionCodec
from vla0_data.core.ensemble import TemporalEnsembler
from vla0_data.core.stats import ActionStats
from vla0_data.errors import Vla0Error
from vla0_data.sim.robot import Arm, load_arm, map_dims, norm_name
from vla0_data.sim.units import per_dim_units, scale_offset
from vla0_data.validate import checks
from vla0_data.validate.metrics import DYNAMICS_FACTOR, compare, ee_bound_mm
from vla0_data.validate.replay import Drive, Trajectory, absolute_targets, make_drive, replay

if TYPE_CHECKING:
    from vla0_data.shards.manifest import Manifest

REPORT_VERSION = 1


@dataclass(frozen=True)
class EpisodeActions:
    """One episode's per-frame actions (and states), as the shards or a recording hold them."""

    episode: int
    actions: np.ndarray  # (T, D)
    states: np.ndarray | None  # (T, S)
    frames: np.ndarray  # (T,) frame index of each row


@dataclass(frozen=True)
class ValidationInput:
    names: tuple[str, ...]
    state_names: tuple[str, ...]
    stats: ActionStats
    horizon: int
    bins: int
    fps: float
    robot: RobotSpec
    episodes: tuple[EpisodeActions, ...]
    source: str


# -- inputs -----------------------------------------------------------------------------------------


def from_shards(path: str | os.PathLike[str], episodes: Sequence[int] | None = None) -> ValidationInput:
    """Episodes of a conversion, read from its shards (both splits) without decoding images."""
    import pyarrow.parquet as pq

    from vla0_data.shards.load import shard_paths
    from vla0_data.shards.manifest import MANIFEST, read_manifest

    root = Path(path)
    m = read_manifest(root)
    spec = m.spec(str(root / MANIFEST))
    cols: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    h, d = m.action.horizon, m.action.dims
    for split in m.splits:
        for f in shard_paths(root, split):
            t = pq.read_table(f, columns=["episode", "frame", "actions", "state"])
            ep = t["episode"].to_numpy()
            fr = t["frame"].to_numpy()
            flat = t["actions"].combine_chunks().flatten().flatten().to_numpy()
            acts = flat.reshape(len(ep), h, d)[:, 0, :].astype(np.float64)
            st = t["state"].to_pylist()
            states = np.array(st, dtype=np.float64) if st and len(st[0]) else None
            for e in np.unique(ep):
                if episodes is not None and int(e) not in episodes:
                    continue
                k = ep == e
                cols.setdefault(int(e), []).append(
                    (fr[k], acts[k], states[k] if states is not None else None)
                )
    if episodes is not None:
        missing = sorted(set(episodes) - set(cols))
        if missing:
            raise Vla0Error(f"{root}: no episode {missing[0]} in the shards (episodes: {_ids(m)})")
    eps = []
    for e in sorted(cols):
        parts = cols[e]
        fr = np.concatenate([p[0] for p in parts])
        order = np.argsort(fr, kind="stable")
        acts = np.concatenate([p[1] for p in parts])[order]
        st = None if parts[0][2] is None else np.concatenate([p[2] for p in parts])[order]
        eps.append(EpisodeActions(e, acts, st, fr[order]))
    if not eps:
        raise Vla0Error(f"{root}: the shards hold no rows")
    return ValidationInput(
        names=m.action.names,
        state_names=m.action.state_names,
        stats=m.action_stats(),
        horizon=h,
        bins=m.action.bins,
        fps=float(spec.fps),
        robot=spec.robot,
        episodes=tuple(eps),
        source=str(root),
    )


def _ids(m: Manifest) -> str:
    ids = sorted(m.split_of_episode())
    return ", ".join(map(str, ids[:20])) + (" ..." if len(ids) > 20 else "")


def from_recordings(
    sources: Sequence[str | os.PathLike[str]], spec: PipelineSpec, episodes: Sequence[int] | None = None
) -> ValidationInput:
    """Episodes read straight from recordings (no image decoded), stats over all of them."""
    from vla0_data.sources import open_recording

    spec = replace(spec, cameras=())  # validation needs no image: do not let a camera drop frames
    eps, names, state_names, k = [], (), (), 0
    for src in sources:
        for ep in open_recording(src, spec.format, spec.msg_files).episodes(spec):
            if episodes is None or k in episodes:
                st = ep.states()
                eps.append(
                    EpisodeActions(k, np.asarray(ep.actions(), np.float64), st, np.arange(ep.n_frames))
                )
                names, state_names = ep.action_names, ep.state_names
            k += 1
    if not eps:
        raise Vla0Error(f"no episode to validate in {', '.join(map(str, sources))} (episodes found: {k})")
    stats = ActionStats.from_array(np.concatenate([e.actions for e in eps]), list(names))
    return ValidationInput(
        names=tuple(names),
        state_names=tuple(state_names),
        stats=stats,
        horizon=spec.output.horizon,
        bins=spec.output.bins,
        fps=spec.fps,
        robot=spec.robot,
        episodes=tuple(eps),
        source=", ".join(map(str, sources)),
    )


# -- the replay of one episode -----------------------------------------------------------------------


def decode_round_trip(codec: ActionCodec, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a model that reproduced every chunk exactly would execute: encode every frame's chunk,
    decode it, ensemble the overlapping chunks. Returns the (T, D) actions and clipped counts."""
    chunks, _ = chunk_actions(actions, codec.horizon)
    q = codec.quantize(chunks)
    decoded, _ = codec.decode_array(codec.text_from_values(q.values))
    return ensemble(decoded), q.clipped


def ensemble(chunks: np.ndarray) -> np.ndarray:
    ens = TemporalEnsembler(chunks.shape[1], chunks.shape[2], weighting="official")
    return np.stack([ens.step(c) for c in chunks])


@dataclass
class Setup:
    arm: Arm
    drive: Drive
    joint_names: list[str]


def make_setup(inp: ValidationInput, arm: Arm) -> Setup:
    r = inp.robot
    units = per_dim_units(r.units, len(inp.names))
    mapped = map_dims(inp.names, arm, r.actuators) if r.action != "ee_delta" else None
    drive = make_drive(arm, r.action, mapped, units, r.gripper, r.gripper_invert, inp.names)
    return Setup(arm, drive, [j.name for j in drive.all_joints])


def initial_state(s: Setup, inp: ValidationInput, ep: EpisodeActions) -> np.ndarray:
    """The recorded state of the driven joints at the first frame when it is recorded; else the
    first absolute command; else the model's rest pose."""
    joints = s.drive.all_joints
    q0 = np.array([s.arm.model.qpos0[j.qpos] for j in joints], dtype=np.float64)
    cols = _state_cols(s, inp)
    unit_of = _joint_units(s)
    if ep.states is not None and len(ep.states):
        for k, c in enumerate(cols):
            if c >= 0 and unit_of[k] is not None:
                a, b = scale_offset(unit_of[k], joints[k].lo, joints[k].hi, bool(s.drive.inverts[k]))
                q0[k] = ep.states[0, c] * a + b
        if all(c >= 0 for c in cols):
            return q0
    if s.drive.kind == "absolute":
        first = absolute_targets(s.drive, ep.actions[:1])[0]
        missing = [k for k, c in enumerate(cols) if c < 0 or ep.states is None]
        q0[missing] = first[missing]
    return q0


def _joint_units(s: Setup) -> list[str | None]:
    """The unit of the action dimension driving each joint (None for ee_delta arm joints)."""
    d = s.drive
    if d.kind != "ee_delta":
        return [d.units[i] for i in d.joint_dims]
    return [None] * len(d.joints) + ([d.units[d.gripper_dim]] if d.gripper is not None else [])


def _state_cols(s: Setup, inp: ValidationInput) -> list[int]:
    """Column of the recorded state for each driven joint, by name (-1 when not recorded)."""
    by = {norm_name(n): i for i, n in enumerate(inp.state_names)}
    out = []
    for j in s.drive.all_joints:
        out.append(by.get(norm_name(j.name), by.get(norm_name(j.joint), -1)))
    return out


def _joint_steps(s: Setup, codec: ActionCodec) -> np.ndarray:
    """Quantisation step (bound) of each arm joint in joint units."""
    d = s.drive
    return np.array(
        [
            codec.bound[i] * abs(scale_offset(d.units[i], j.lo, j.hi)[0])
            for i, j in zip(d.dims, d.joints, strict=True)
        ]
    )


def row_threshold(s: Setup, codec: ActionCodec, traj: Trajectory, steps: int) -> float:
    d = s.drive
    if d.kind == "ee_delta":
        scale = np.array([scale_offset(d.units[k], 0.0, 1.0)[0] for k in d.dims[:3]])
        return float(1000.0 * DYNAMICS_FACTOR * steps * np.linalg.norm(codec.bound[list(d.dims[:3])] * scale))
    lever = traj.lever[: len(d.joints)]
    return ee_bound_mm(_joint_steps(s, codec), lever, steps if d.kind == "delta" else 1)


# -- the job -------------------------------------------------------------------------------------------


def validate(
    inp: ValidationInput,
    bins_sweep: Sequence[int] = (),
    max_ee_error_mm: float | None = None,
    predictions: dict[int, list[str]] | None = None,
    plot: str | os.PathLike[str] | None = None,
    progress: Callable[[int], None] | None = None,
    max_predicted_ee_error_mm: float | None = None,
    max_undecoded_share: float = 0.0,
) -> dict[str, Any]:
    """The validation report (a dict following ``schemas/validation.schema.json``).

    Predictions get a verdict like the codec rows: they fail when their end-effector error
    exceeds ``max_predicted_ee_error_mm`` (by default the threshold derived for the shards' B,
    or ``max_ee_error_mm``) or when more than ``max_undecoded_share`` of them did not decode
    ``ok`` (a model that writes no valid string must not pass on a replay of fallbacks)."""
    arm = load_arm(inp.robot.model, inp.robot.ee_site)
    s = make_setup(inp, arm)
    sweep = list(dict.fromkeys(int(b) for b in (bins_sweep or [inp.bins])))
    all_actions = np.concatenate([e.actions for e in inp.episodes])
    findings = _findings(s, inp, all_actions)
    grip = s.drive.gripper is not None
    per_bins: dict[int, list[tuple[dict[str, Any], float, np.ndarray, np.ndarray, np.ndarray]]] = {
        b: [] for b in sweep
    }
    pred_rows: list[tuple[dict[str, Any], int, float]] = []
    statuses: dict[str, int] = {}
    first_plot: dict[str, Any] = {}
    for ep in inp.episodes:
        q0 = initial_state(s, inp, ep)
        ref = replay(arm, s.drive, ep.actions, q0, inp.fps)
        if not first_plot:
            first_plot = {"episode": ep.episode, "ref": ref, "decoded": {}, "ee": {}}
        for b in sweep:
            codec = ActionCodec(inp.stats, inp.horizon, b)
            dec, clipped = decode_round_trip(codec, ep.actions)
            traj = replay(arm, s.drive, dec, q0, inp.fps)
            metrics, ee = compare(ref, traj, s.joint_names, grip)
            thr = row_threshold(s, codec, ref, len(ep.actions))
            per_bins[b].append((metrics, thr, np.abs(dec - ep.actions).max(axis=0), clipped, codec.bound))
            if first_plot["episode"] == ep.episode:
                first_plot["decoded"][b] = traj
                first_plot["ee"][b] = ee
        if predictions is not None and ep.episode in predictions:
            codec = ActionCodec(inp.stats, inp.horizon, inp.bins)
            texts = predictions[ep.episode]
            if len(texts) != len(ep.actions):
                raise Vla0Error(
                    f"predictions for episode {ep.episode}: {len(texts)} strings for {len(ep.actions)} frames"
                )
            chunks, st = codec.decode_array(texts)
            for x in st:
                statuses[x.value] = statuses.get(x.value, 0) + 1
            traj = replay(arm, s.drive, ensemble(chunks), q0, inp.fps)
            metrics, ee = compare(ref, traj, s.joint_names, grip)
            pred_rows.append((metrics, len(ep.actions), row_threshold(s, codec, ref, len(ep.actions))))
            if first_plot["episode"] == ep.episode:
                first_plot["predicted"] = traj
                first_plot["ee"]["predicted"] = ee
        if progress:
            progress(len(ep.actions))  # frames of this episode replayed
    rows = [_row(b, per_bins[b], inp.names, max_ee_error_mm) for b in sweep]
    report: dict[str, Any] = {
        "version": REPORT_VERSION,
        "source": inp.source,
        "robot": {
            "model": inp.robot.model,
            "path": str(arm.path),
            "action": inp.robot.action,
            "end_effector": arm.ee_name,
            "mapping": _mapping(s, inp),
        },
        "fps": inp.fps,
        "horizon": inp.horizon,
        "episodes": [e.episode for e in inp.episodes],
        "frames": int(sum(len(e.actions) for e in inp.episodes)),
        "threshold": {
            "ee_max_mm": max_ee_error_mm,
            "source": "option" if max_ee_error_mm is not None else "derived",
            "rule": (
                "derived per row: sum over joints of the quantisation step (range/(2B), in joint units) "
                f"times the joint's largest distance to the end-effector, times {DYNAMICS_FACTOR} for the "
                "servos' overshoot (times the frame count for integrated deltas)"
            ),
        },
        "rows": rows,
        "checks": [f.to_dict() for f in findings],
    }
    pred_failures: list[str] = []
    if predictions is not None and not pred_rows:
        pred_failures.append(
            f"no predictions for the validated episode(s) {[e.episode for e in inp.episodes]}; "
            f"the predictions hold episode(s) {sorted(predictions)}"
        )
    if pred_rows:
        pred = _predicted_row(
            pred_rows, statuses, max_predicted_ee_error_mm, max_ee_error_mm, max_undecoded_share
        )
        report["predicted"] = pred
        if pred["ee_max_mm"] > pred["threshold_mm"]:
            pred_failures.append(
                f"predictions: end-effector error {pred['ee_max_mm']:.3g} mm exceeds the threshold "
                f"{pred['threshold_mm']:.3g} mm"
            )
        if pred["undecoded_share"] > max_undecoded_share:
            bad = {k: v for k, v in statuses.items() if k != "ok"}
            pred_failures.append(
                f"predictions: {sum(bad.values())} of {sum(statuses.values())} did not decode ok ({bad}); "
                f"at most a share of {max_undecoded_share:g} may (--max-undecoded-share)"
            )
    failed_rows = [r["bins"] for r in rows if not r["pass"]]
    errors = [f for f in findings if f.level == "error"]
    report["passed"] = not failed_rows and not errors and not pred_failures
    report["failures"] = (
        [f.message for f in errors]
        + [
            f"B = {r['bins']}: end-effector error {r['ee_max_mm']:.3g} mm exceeds the threshold "
            f"{r['threshold_mm']:.3g} mm" + _blame(r, inp.names)
            for r in rows
            if not r["pass"]
        ]
        + pred_failures
    )
    if plot is not None and first_plot:
        from vla0_data.validate.plot import plot_validation

        plot_validation(first_plot, s.joint_names, plot)
        report["plot"] = str(plot)
    from vla0_data.io.schemas import validate as check_schema

    check_schema(report, "validation", "validation report")
    return report


def _blame(row: dict[str, Any], names: tuple[str, ...]) -> str:
    clipped = {n: c for n, c in zip(names, row["clipped"], strict=True) if c}
    if clipped:
        dims = ", ".join(clipped)
        return f"; values were clipped to the stats range in {dims}: the stats do not fit the actions"
    return ""


def _findings(s: Setup, inp: ValidationInput, actions: np.ndarray) -> list[checks.Finding]:
    out = checks.check_stats(actions, list(inp.names), inp.stats)
    d = s.drive
    if d.kind == "absolute":
        dims = list(d.joint_dims)
        ranges = [(j.name, j.lo, j.hi) for j in d.all_joints]
        out += checks.check_units(actions, list(inp.names), d.units, ranges, dims, list(d.inverts))
        states = [e.states for e in inp.episodes]
        if all(st is not None and len(st) for st in states):
            out += checks.check_order(
                actions,
                list(inp.names),
                dims,
                [j.name for j in d.all_joints],
                np.concatenate(states),
                _state_cols(s, inp),
            )
    return out


def _mapping(s: Setup, inp: ValidationInput) -> list[dict[str, Any]]:
    d = s.drive
    if d.kind == "ee_delta":
        labels = ("x", "y", "z", "roll", "pitch", "yaw")
        out = [{"dim": inp.names[k], "target": f"ee.{labels[k]}", "unit": d.units[k]} for k in d.dims]
    else:
        out = [
            {"dim": inp.names[i], "target": j.name, "unit": d.units[i]}
            for i, j in zip(d.dims, d.joints, strict=True)
        ]
    if d.gripper is not None:
        out.append(
            {"dim": inp.names[d.gripper_dim], "target": d.gripper.name, "unit": d.units[d.gripper_dim]}
        )
    return out


def _aggregate(ms: list[dict[str, Any]], weights: list[int]) -> dict[str, Any]:
    w = np.asarray(weights, dtype=np.float64)
    out: dict[str, Any] = {}
    for k in ms[0]:
        if k == "joints":
            out[k] = {
                j: {
                    "max": max(m[k][j]["max"] for m in ms),
                    "mean": float(np.average([m[k][j]["mean"] for m in ms], weights=w)),
                }
                for j in ms[0][k]
            }
        elif "_max" in k:
            out[k] = max(m[k] for m in ms)
        else:
            out[k] = float(np.average([m[k] for m in ms], weights=w))
    return out


def _predicted_row(
    parts: list[tuple[dict[str, Any], int, float]],
    statuses: dict[str, int],
    override: float | None,
    codec_override: float | None,
    max_undecoded_share: float,
) -> dict[str, Any]:
    agg = _aggregate([m for m, _, _ in parts], [n for _, n, _ in parts])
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


def _row(bins: int, parts: list, names: tuple[str, ...], override: float | None) -> dict[str, Any]:
    ms = [p[0] for p in parts]
    agg = _aggregate(ms, [1] * len(ms))
    thr = override if override is not None else min(p[1] for p in parts)
    codec_err = np.max([p[2] for p in parts], axis=0)
    clipped = np.sum([p[3] for p in parts], axis=0)
    bound = parts[0][4]
    return {
        "bins": bins,
        **agg,
        "codec_max_error": dict(zip(names, codec_err.tolist(), strict=True)),
        "codec_bound": dict(zip(names, bound.tolist(), strict=True)),
        "codec_within_bound": bool(np.all(codec_err <= bound * (1 + 1e-9) + 1e-12)),
        "clipped": clipped.astype(int).tolist(),
        "threshold_mm": float(thr),
        "pass": bool(agg["ee_max_mm"] <= thr),
    }


def read_predictions(path: str | os.PathLike[str], episodes: Sequence[int]) -> dict[int, list[str]]:
    """Predicted action strings: JSON lines ``{"episode", "frame", "text", ...}``
    (``schemas/predictions.schema.json``, as ``vla0-data predict --out`` writes them), or plain
    text with one string per line for a single episode (the first one validated)."""
    import json

    from vla0_data.io.schemas import validate as check_schema

    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise Vla0Error(f"{p}: cannot read predictions: {e.strerror}") from None
    if lines and lines[0].lstrip().startswith("{"):
        rows: dict[int, dict[int, str]] = {}
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
            except ValueError as e:
                raise Vla0Error(
                    f"{p}:{n}: not a JSON prediction record {{episode, frame, text}}: {e}"
                ) from None
            check_schema(d, "predictions", f"{p}:{n}")
            frames = rows.setdefault(d["episode"], {})
            if d["frame"] in frames:
                raise Vla0Error(f"{p}:{n}: a second prediction for episode {d['episode']} frame {d['frame']}")
            frames[d["frame"]] = d["text"]
        return {e: [v for _, v in sorted(r.items())] for e, r in rows.items()}
    if not episodes:
        raise Vla0Error(f"{p}: plain-text predictions need an episode to belong to")
    return {int(episodes[0]): lines}


def policy_predictions(
    policy_dir: str | os.PathLike[str],
    shards: str | os.PathLike[str],
    inp: ValidationInput,
    batch_size: int = 8,
    progress: Callable[[int], None] | None = None,
) -> dict[int, list[str]]:
    """Run a trained policy on every frame of the chosen episodes (their shard images)."""
    from vla0_data.train.policy import Vla0Policy
    from vla0_data.train.predict import choose_rows, predict_records

    policy = Vla0Policy.from_pretrained(policy_dir)
    _, rows = choose_rows(shards, None, [e.episode for e in inp.episodes])
    out: dict[int, list[str]] = {}
    for r in predict_records(policy, rows, batch_size, progress):
        out.setdefault(r["episode"], []).append(r["text"])
    return out


# -- the command ------------------------------------------------------------------------------------

Bar = Callable[[str, int, str], AbstractContextManager[Callable[[int], None]]]  # (what, total, unit)


@dataclass(frozen=True)
class ValidateRequest:
    """What ``vla0-data validate`` is asked to do, as its flags say it."""

    sources: tuple[Path, ...]
    spec: Callable[[], PipelineSpec]  # for recordings; a shards folder carries its own
    spec_flags: bool = False  # --pipeline/--camera/--state/--action given
    episodes: tuple[int, ...] | None = None
    bins_sweep: tuple[int, ...] = ()
    max_ee_error_mm: float | None = None
    max_predicted_ee_error_mm: float | None = None
    max_undecoded_share: float = 0.0
    robot: str | None = None
    action_kind: str | None = None
    actuators: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    fps: float | None = None
    stats_file: Path | None = None
    predictions: Path | None = None
    policy: Path | None = None
    plot: Path | None = None


def run_validation(req: ValidateRequest, bar: Bar) -> dict[str, Any]:
    """The inputs (shards or recordings) with the flags' overrides, the predictions (a file or a
    policy run on the shards' images), then :func:`validate`."""
    from vla0_data.mixture.manifest import is_mixture_folder
    from vla0_data.shards.manifest import is_shards_folder

    if req.predictions is not None and req.policy is not None:
        raise Vla0Error("give --predictions or --policy, not both")
    if not 0 <= req.max_undecoded_share <= 1:
        raise Vla0Error(f"--max-undecoded-share must lie in [0, 1], got {req.max_undecoded_share:g}")
    if len(req.sources) == 1 and is_mixture_folder(req.sources[0]):  # per member
        from vla0_data.validate.mixture import validate_request

        return validate_request(req, bar)
    shards_in = len(req.sources) == 1 and is_shards_folder(req.sources[0])
    if shards_in:
        if req.spec_flags:
            raise Vla0Error(
                "a shards folder carries its own spec: --pipeline/--camera/--state/--action do not apply"
            )
        inp = from_shards(req.sources[0], req.episodes)
    else:
        if req.policy is not None:
            raise Vla0Error("--policy needs a shards folder (its images are what the policy sees)")
        inp = from_recordings(req.sources, req.spec(), req.episodes)
    rb = inp.robot
    rb = replace(
        rb,
        model=req.robot or rb.model,
        action=req.action_kind or rb.action,
        actuators=req.actuators or rb.actuators,
        units=req.units or rb.units,
    )
    inp = replace(inp, robot=rb, fps=req.fps or inp.fps)
    if req.stats_file is not None:
        from vla0_data.io.stats_file import load_stats

        inp = replace(inp, stats=load_stats(req.stats_file))
    frames = sum(len(e.actions) for e in inp.episodes)
    preds = None
    if req.predictions is not None:
        preds = read_predictions(req.predictions, [e.episode for e in inp.episodes])
    elif req.policy is not None:
        with bar("predict", frames, "rows") as advance:
            preds = policy_predictions(req.policy, req.sources[0], inp, progress=advance)
    with bar("replay", frames, "frames") as advance:
        return validate(
            inp,
            req.bins_sweep,
            req.max_ee_error_mm,
            preds,
            req.plot,
            progress=advance,
            max_predicted_ee_error_mm=req.max_predicted_ee_error_mm,
            max_undecoded_share=req.max_undecoded_share,
        )
