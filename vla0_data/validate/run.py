"""``vla0-data validate``: the inputs (shards or recordings) with the flags' overrides, the
predictions, then the report (:func:`~vla0_data.validate.report.validate`)."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.validate.inputs import (  # read_predictions: imported from here by its callers
    from_recordings,
    from_shards,
    policy_predictions,
    read_predictions,  # noqa: F401
)
from vla0_data.validate.report import validate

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

        stats = load_stats(req.stats_file)
        if stats.dims != len(inp.names):
            raise Vla0Error(
                f"{req.stats_file}: the stats have {stats.dims} dimensions, the actions of "
                f"{inp.source} {len(inp.names)} ({', '.join(inp.names)})"
            )
        inp = replace(inp, stats=stats)
    if req.policy is not None:
        from vla0_data.train.predict import check_decodes_alike

        check_decodes_alike(req.policy, req.sources[0], own_stats=req.stats_file is not None)
    frames = sum(len(e.actions) for e in inp.episodes)
    preds, matched = None, None
    if req.predictions is not None:
        from vla0_data.validate.predictions_check import match_frames

        matched = match_frames(req.predictions, inp.episodes, chosen=req.episodes is not None)
        if not matched.texts and matched.held:
            raise Vla0Error(
                f"{req.predictions}: no prediction of the validated episode(s) "
                f"{[e.episode for e in inp.episodes]}; it holds episode(s) {list(matched.held)}"
            )
        preds = matched.texts
    elif req.policy is not None:
        with bar("predict", frames, "rows") as advance:
            preds = policy_predictions(req.policy, req.sources[0], inp, progress=advance)
    with bar("replay", frames, "frames") as advance:
        report = validate(
            inp,
            req.bins_sweep,
            req.max_ee_error_mm,
            preds,
            req.plot,
            progress=advance,
            max_predicted_ee_error_mm=req.max_predicted_ee_error_mm,
            max_undecoded_share=req.max_undecoded_share,
        )
    return matched.apply(report) if matched is not None else report
