"""What ``vla0-data validate`` replays: the episodes' actions (and states), read from a conversion's
shards or straight from recordings, and the predicted action strings (a file, or a trained policy
run on the shards' images)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from vla0_data.config.pipeline import PipelineSpec, RobotSpec
from vla0_data.core.stats import ActionStats
from vla0_data.errors import Vla0Error

if TYPE_CHECKING:
    from vla0_data.shards.manifest import Manifest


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


def from_shards(path: str | os.PathLike[str], episodes: Sequence[int] | None = None) -> ValidationInput:
    """Episodes of a conversion, read from its shards (both splits) without decoding images."""
    import pyarrow.parquet as pq

    from vla0_data.shards.load import shard_paths
    from vla0_data.shards.manifest import MANIFEST, read_manifest
    from vla0_data.storage.rpath import arrow_source, path_of

    root = path_of(path)  # a folder, or a URI (s3://...)
    m = read_manifest(root)
    spec = m.spec(str(root / MANIFEST))
    cols: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    h, d = m.action.horizon, m.action.dims
    for split in m.splits:
        for f in shard_paths(root, split):
            src, fs = arrow_source(f)
            t = pq.read_table(src, filesystem=fs, columns=["episode", "frame", "actions", "state"])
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


def read_predictions(path: str | os.PathLike[str], episodes: Sequence[int]) -> dict[int, list[str]]:
    """Predicted action strings: JSON lines ``{"episode", "frame", "text", ...}``
    (``schemas/predictions.schema.json``, as ``vla0-data predict --out`` writes them), or plain
    text with one string per line for a single episode (the first one validated). A frame
    predicted twice is refused (``validate`` itself counts it: ``predictions_check``)."""
    from vla0_data.validate.predictions_check import read_records

    records = read_records(path)
    if records and records[0].frame is None:
        if not episodes:
            raise Vla0Error(f"{path}: plain-text predictions need an episode to belong to")
        return {int(episodes[0]): [r.text for r in records]}
    rows: dict[int, dict[int, str]] = {}
    for r in records:
        frames = rows.setdefault(r.episode, {})
        if r.frame in frames:
            raise Vla0Error(f"{path}:{r.line}: a second prediction for episode {r.episode} frame {r.frame}")
        frames[r.frame] = r.text  # type: ignore[index]
    return {e: [v for _, v in sorted(r.items())] for e, r in rows.items()}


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
