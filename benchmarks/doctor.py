"""``doctor`` against ``convert`` and against reading the same 120-s 640x480 recording, and the
``[filter]``'s overhead inside ``convert``."""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

from benchmarks.timing import Row, best_of
from vla0_data.config.pipeline import FilterSpec, IdleSpec, PipelineSpec
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 120.0


def _spec() -> PipelineSpec:
    return PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=30.0)


def _convert(bag: Path, spec: PipelineSpec, out: Path) -> int:
    from vla0_data.convert.run import convert

    return convert([str(bag)], spec, out, workers=1).manifest.counts.frames["train"]


def _doctor(bag: Path, spec: PipelineSpec) -> int:
    from vla0_data.curate.doctor import doctor

    return doctor([str(bag)], spec).summary()["frames"]


def _read(bag: Path, spec: PipelineSpec) -> int:
    """Every frame as convert's workers read it (decoded at the output size), nothing written."""
    from vla0_data.sources import open_recording

    rec = open_recording(bag)
    try:
        size = (spec.output.image_width, spec.output.image_height)
        return sum(1 for ep in rec.episodes(spec, size) for _ in ep.frames())
    finally:
        rec.close()


def _best(fn, repeat: int = 2) -> float:
    """Least CPU time of ``repeat`` calls, this process's own: with one worker convert runs here
    too, and CPU time is what the other load on a shared machine disturbs least."""
    return best_of(fn, repeat, clock=time.process_time)


def run() -> list[Row]:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        bag = write_ros2_bag(t / "bag", SynthConfig(duration_s=SECONDS, image_size=(640, 480)))
        spec = _spec()
        # a filter that looks at every frame and removes none (the arm never rests): its cost alone
        idle = replace(
            spec, filter=FilterSpec(idle=IdleSpec(threshold=0.0, window=15), max_episode_seconds=1e6)
        )
        frozen = replace(spec, filter=FilterSpec(frozen_camera="drop"))
        runs = iter(range(1000))
        frames = _doctor(bag, spec)
        t_doctor, t_read = float("inf"), float("inf")
        for _ in range(3):  # alternately, so that both meet the same disturbances
            t_doctor = min(t_doctor, _best(lambda: _doctor(bag, spec), 1))
            t_read = min(t_read, _best(lambda: _read(bag, spec), 1))
        t_plain, t_idle = float("inf"), float("inf")
        for _ in range(2):  # alternately, so that both meet the same disturbances
            t_plain = min(t_plain, _best(lambda: _convert(bag, spec, t / f"c{next(runs)}"), 1))
            t_idle = min(t_idle, _best(lambda: _convert(bag, idle, t / f"c{next(runs)}"), 1))
        t_frozen = _best(lambda: _convert(bag, frozen, t / f"c{next(runs)}"), 1)
    fps = lambda s: frames / s  # noqa: E731
    note = f"{SECONDS:g} s at 640x480, 30 Hz, {frames} frames, 1 worker, CPU time"
    return [
        Row("doctor vs convert (frames/s)", fps(t_doctor), fps(t_plain), "frames/s", 1.0, note),
        Row("doctor vs reading the frames (frames/s)", fps(t_doctor), fps(t_read), "frames/s", 1.0, note),
        Row(
            "convert with [filter] idle vs without (frames/s)",
            fps(t_idle),
            fps(t_plain),
            "frames/s",
            0.95,
            "idle filter on, nothing removed: its overhead alone (target: at most 5 %)",
        ),
        Row(
            "convert with frozen_camera = drop vs without (frames/s)",
            fps(t_frozen),
            fps(t_plain),
            "frames/s",
            0.5,
            "one more reduced-size decode of every image at scan time",
        ),
    ]
