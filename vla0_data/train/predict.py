"""``vla0-data predict``: a trained policy on shard rows, one record per row and the aggregates.

The records (``schemas/predictions.schema.json``, one JSON object a line) are exactly what
``validate --predictions`` reads, so a run can be replayed on the simulated arm; the report
(``schemas/predict_report.schema.json``) holds decode statuses and the error against the
ground-truth chunks in physical units.
"""

from __future__ import annotations

import io
import os
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import read_manifest


def choose_rows(
    shards: str | os.PathLike[str], n: int | None = 32, episodes: Sequence[int] | None = None
) -> tuple[str, list[dict[str, Any]]]:
    """The rows to predict, in (episode, frame) order, as (split, rows): every frame of
    ``episodes`` (from whichever split holds them), else the first ``n`` rows of the validation
    split (the train split when there is none)."""
    import pyarrow.parquet as pq

    from vla0_data.shards.load import shard_paths

    m = read_manifest(shards)
    cols = ["episode", "frame", "images", "task", "actions"]
    if episodes is not None:
        want = set(int(e) for e in episodes)
        where = m.split_of_episode()
        missing = sorted(want - set(where))
        if missing:
            raise Vla0Error(f"{shards}: no episode {missing}; it has {sorted(where)}")
        rows = []
        for split in sorted({where[e] for e in want}):
            for f in shard_paths(shards, split):
                t = pq.read_table(f, columns=cols)
                rows += [r for r in t.to_pylist() if r["episode"] in want]
        label = ",".join(sorted({where[e] for e in want}))
    else:
        label = "val" if "val" in m.splits else "train"
        rows = []
        for f in shard_paths(shards, label):
            rows += pq.read_table(f, columns=cols).to_pylist()
            if n is not None and len(rows) >= n:
                break
        rows = rows[:n] if n is not None else rows
    rows.sort(key=lambda r: (r["episode"], r["frame"]))
    return label, rows


def predict_records(
    policy: Any,
    rows: Sequence[dict[str, Any]],
    batch_size: int = 8,
    progress: Callable[[int], None] | None = None,
    member: str | None = None,
) -> Iterator[dict[str, Any]]:
    """One record per row: episode, frame, the generated text, its decode status and the decoded
    (H, D) chunk in physical units (the mid-range action where nothing decoded); of a mixture's
    policy, decoded for ``member``."""
    from PIL import Image

    for i in range(0, len(rows), batch_size):
        chunk = rows[i : i + batch_size]
        images = [
            policy.split_tiles(Image.open(io.BytesIO(r["images"][0]["bytes"])).convert("RGB"), member=member)
            for r in chunk
        ]
        preds = policy.predict_batch(images, [r["task"] for r in chunk], member=member)
        for r, p in zip(chunk, preds, strict=True):
            yield {
                "episode": int(r["episode"]),
                "frame": int(r["frame"]),
                "text": p.text,
                "status": p.status.value,
                "actions": np.asarray(p.actions, dtype=np.float64).tolist(),
            }
        if progress:
            progress(len(chunk))


def write_predictions(path: str | os.PathLike[str], records: Sequence[dict[str, Any]]) -> None:
    """One JSON object a line (``schemas/predictions.schema.json``), written atomically."""
    import json

    from vla0_data.io.durable import written

    with written(path) as tmp, open(tmp, "w") as f:
        for r in records:
            f.write(json.dumps(r) + "\n")


def summarise(
    records: Sequence[dict[str, Any]],
    rows: Sequence[dict[str, Any]],
    codec: Any,
    split: str,
    predictions: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Decode statuses and per-dimension absolute error of ``records`` against their rows
    (``schemas/predict_report.schema.json``; ``predictions``: where the records were written)."""
    statuses = Counter(r["status"] for r in records)
    names = list(codec.stats.names)
    if records:
        err = np.stack(
            [
                np.abs(np.asarray(p["actions"]) - np.asarray(r["actions"]))
                for p, r in zip(records, rows, strict=True)
            ]
        )
        mean = dict(zip(names, err.mean(axis=(0, 1)).tolist(), strict=True))
        worst = dict(zip(names, err.max(axis=(0, 1)).tolist(), strict=True))
    else:
        mean, worst = {}, {}
    from vla0_data.io.schemas import validate

    report = {
        "split": split,
        "rows": len(records),
        "episodes": sorted({r["episode"] for r in records}),
        "statuses": dict(sorted(statuses.items())),
        "mean_abs_error": mean,
        "max_abs_error": worst,
        "quantisation_bound": dict(zip(names, codec.bound.tolist(), strict=True)),
    }
    if predictions is not None:
        report["predictions"] = str(predictions)
    validate(report, "predict_report", "predict report")
    return report


def resolve_member(
    policy: Any, shards: str | os.PathLike[str], robot: str | None = None, member: str | None = None
) -> tuple[str | None, str]:
    """(the member to decode for, the shard folder to read its rows from). A mixture folder gives
    the member's own shards; a shard folder given to a mixture's policy must be one of its
    members' (matched by binding when neither ``robot`` nor ``member`` says which)."""
    from vla0_data.mixture.manifest import is_mixture_folder, read_mixture

    if not policy.is_mixture:
        if robot is not None or member is not None:
            policy.head(robot, member)  # refuses: the policy has no members
        return None, str(shards)
    if is_mixture_folder(shards):
        head = policy.head(robot, member)
        return head.name, read_mixture(shards, verify=False).member(head.name).spec.shards
    binding = read_manifest(shards).binding_sha256
    if robot is None and member is None:
        found = [h for h in policy.heads.values() if h.manifest.binding_sha256 == binding]
        if not found:
            raise Vla0Error(
                f"{shards}: encoded with other stats than every member of the policy's mixture "
                f"({', '.join(policy.heads)}); give the member's own shards or the mixture folder"
            )
        return found[0].name, str(shards)
    head = policy.head(robot, member)
    if head.manifest.binding_sha256 != binding:
        raise Vla0Error(
            f"{shards}: not member {head.name!r}'s shards (other stats, H, D, B or image): its "
            "predictions would decode wrong"
        )
    return head.name, str(shards)


def checked_before_loading(
    policy_dir: str | os.PathLike[str],
    shards: str | os.PathLike[str],
    n: int | None,
    episodes: Sequence[int] | None,
) -> tuple[str, list[dict[str, Any]]] | None:
    """What can be refused before the weights load (minutes, for a 3B model): a policy of one
    shard set against shards whose action text has another H or D (its predictions could not be
    set beside their rows), episodes the shards do not hold. The chosen rows, for a policy of one
    shard set; None for a mixture's (its member is resolved once the policy is loaded)."""
    from vla0_data.mixture.manifest import is_mixture_folder

    run, trained = _one_set_run(policy_dir)
    if trained is None:
        return None  # not a run folder (refused on loading), or a mixture's policy
    if is_mixture_folder(shards):
        raise Vla0Error(
            f"{shards} is a mixture, and the policy in {run} was trained on one shard set: give the "
            "shards folder of one of its members"
        )
    _check_layout(shards, run, read_manifest(shards), trained)
    return choose_rows(shards, n, episodes)


def _one_set_run(policy_dir: str | os.PathLike[str]) -> tuple[Any, Any]:
    """(the run folder, the manifest of the one shard set it was trained on); the manifest None
    where the folder is no run (refused on loading) or a mixture's."""
    from pathlib import Path

    from vla0_data.mixture.manifest import RUN_MIXTURE
    from vla0_data.shards.manifest import RUN_MANIFEST, read_manifest_file

    run = Path(policy_dir)
    if not (run / RUN_MANIFEST).exists() or (run / RUN_MIXTURE).exists():
        return run, None
    return run, read_manifest_file(run / RUN_MANIFEST)


def _check_layout(shards: Any, run: Any, given: Any, trained: Any) -> None:
    g, t = given.action, trained.action
    if (g.horizon, g.dims) != (t.horizon, t.dims):
        raise Vla0Error(
            f"{shards}: H={g.horizon}, D={g.dims}, the policy in {run} was trained on "
            f"H={t.horizon}, D={t.dims}: its predictions cannot be set beside these rows "
            f"(convert with -H {t.horizon} the recordings of its robot)"
        )


def check_decodes_alike(
    policy_dir: str | os.PathLike[str], shards: str | os.PathLike[str], own_stats: bool = False
) -> None:
    """Before a policy is loaded to be validated on ``shards``: validate decodes its text with
    the shards' stats, so the shards must bind what the policy was trained on (stats, H, D,
    prompt, image layout), or the actions judged would not be the ones the policy means.
    ``own_stats``: the caller decodes with stats of its own (``--stats``): H and D are checked."""
    from vla0_data.mixture.manifest import is_mixture_folder
    from vla0_data.shards.manifest import RUN_MANIFEST

    run, trained = _one_set_run(policy_dir)
    if trained is None or is_mixture_folder(shards):
        return  # refused on loading, or a mixture's policy (each member decoded with its own stats)
    given = read_manifest(shards)
    _check_layout(shards, run, given, trained)
    if not own_stats and given.binding_sha256 != trained.binding_sha256:
        raise Vla0Error(
            f"{shards}: its stats (or prompt, or image layout) are not those the policy in {run} was "
            "trained with, and validate decodes the policy's text with the shards' stats: the "
            "actions judged would not be the ones it means. Validate on the shards it was trained "
            f"on, or on shards converted with its stats (convert --stats, the 'stats' of "
            f"{run / RUN_MANIFEST})"
        )


def predict_report(
    policy_dir: str | os.PathLike[str],
    shards: str | os.PathLike[str],
    n: int | None = 32,
    batch_size: int = 8,
    episodes: Sequence[int] | None = None,
    robot: str | None = None,
    member: str | None = None,
) -> dict[str, Any]:
    """:func:`summarise` of a policy's predictions on :func:`choose_rows` (of a mixture's policy,
    for the member or robot asked about)."""
    from vla0_data.train.policy import Vla0Policy

    chosen = checked_before_loading(policy_dir, shards, n, episodes)
    policy = Vla0Policy.from_pretrained(policy_dir)
    name, shards = resolve_member(policy, shards, robot, member)
    split, rows = chosen or choose_rows(shards, n, episodes)
    records = list(predict_records(policy, rows, batch_size, member=name))
    return summarise(records, rows, policy.head(member=name).codec, split)
