"""``export`` against its limit: reading + decoding the recording's images + encoding the same
frames with PyAV alone (the same encoder and options), writing nothing else; peak memory of a
5-minute recording against a 30-second one."""

from __future__ import annotations

import io
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from benchmarks.convert import LIMIT_MODULES, ROOT, _command, _images, _ref_work, _spec, startup_floor
from benchmarks.timing import PRINT_PEAK_MB, Row, best_in_turn
from vla0_data.export.run import encoder_threads
from vla0_data.runner.engine import usable_cpus
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SIZE = (320, 240)  # the recording's camera, exported as recorded


def limit(bags: list[Path], tmp: Path, threads: int | None = None) -> int:
    """rosbags read + full-size JPEG decode + PyAV encode (LeRobot's encoder settings, with
    ``threads`` encoder threads: None lets the encoder take every core), one video per bag."""
    from dataclasses import replace

    from vla0_data.export.video import VideoEncoder, VideoSettings, available_encoder

    settings = VideoSettings.lerobot(available_encoder("auto"))
    if threads is not None and settings.encoder == "libsvtav1":
        settings = replace(settings, threads=threads)
    n = 0
    for bag in bags:
        enc = VideoEncoder(tmp / f"limit-{bag.name}.mp4", 30.0, SIZE, settings)
        for k, data in enumerate(_images([bag])):
            enc.add(k, np.asarray(Image.open(io.BytesIO(data)).convert("RGB")))
            n += 1
        enc.close()
    return n


class AllCpuLimit:
    """The limit on every usable CPU as ``export`` shares them: N processes, each encoding every
    N-th bag with the encoder threads the command gives each of its N workers."""

    def __init__(self) -> None:
        from vla0_data.runner.engine import new_pool

        self.n = usable_cpus()
        self.threads = encoder_threads(self.n, self.n)
        self.pool = new_pool(self.n)
        list(self.pool.map(_ref_work, [1] * self.n))

    def __call__(self, bags: list[Path], tmp: Path) -> int:
        shares = [bags[k :: self.n] for k in range(self.n)]
        return sum(self.pool.map(limit, shares, [tmp] * self.n, [self.threads] * self.n))

    def close(self) -> None:
        self.pool.shutdown()


EXPORT_MODULES = (*LIMIT_MODULES, "av")  # the limit's encoder besides


def ours(bags: list[Path], out: Path) -> int:
    from vla0_data.export import export

    return export([str(b) for b in bags], _spec(), out, workers=1).frames


def _export_with(bags: list[Path], out: Path, threads: int | None) -> int:
    """``export`` in-process at the default workers, every encoder with ``threads`` threads
    (None: as the command gives them)."""
    import vla0_data.export.run as export_run

    given = export_run.encoder_threads
    if threads is not None:
        export_run.encoder_threads = lambda cpus, workers: threads
    try:
        return export_run.export([str(b) for b in bags], _spec(), out).frames
    finally:
        export_run.encoder_threads = given


def tail(tmp: Path, seconds: float, rounds: int) -> Row:
    """One episode more than workers, so that the last one encodes alone: the encoders' threads
    as the command gives them (twice each worker's share of the CPUs) against each worker's
    share, timed in turn."""
    cpus = usable_cpus()
    bags = [
        write_ros2_bag(tmp / f"tail{i}", SynthConfig(duration_s=seconds, image_size=SIZE, seed=i))
        for i in range(cpus + 1)
    ]
    share = 1  # usable_cpus() // workers at the default workers
    sides = {
        "given": lambda k: _export_with(bags, tmp / f"tail-given-{k}", None),
        "share": lambda k: _export_with(bags, tmp / f"tail-share-{k}", share),
    }
    n = _export_with(bags, tmp / "tail-warm", None)
    t = best_in_turn(sides, rounds)
    return Row(
        f"export, {cpus + 1} episodes on {cpus} workers: encoders at twice their CPU share vs at their share",
        n / t["given"],
        n / t["share"],
        "frames/s",
        1.05,
        f"{cpus + 1} x {seconds:.0f} s bags, {SIZE[0]}x{SIZE[1]}, in-process at the default workers: "
        f"{encoder_threads(cpus, cpus)} SVT-AV1 threads each {t['given']:.2f} s, {share} each "
        f"{t['share']:.2f} s; the last episode encodes alone; {rounds} rounds",
    )


def _whole(bags: list[Path], out: Path) -> float:
    """Seconds of one ``vla0-data export`` run as a process of its own, start-up included."""
    cmd = [*_command(), "export", *map(str, bags), "--pipeline", str(ROOT / "pipelines/so100_ros2.toml")]
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--out", str(out)], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _peak_mb(bag: Path, out: Path) -> float:
    code = (
        "import sys; from pathlib import Path; from benchmarks.convert import _spec; "
        "from vla0_data.export import export; "
        "export([sys.argv[1]], _spec(), Path(sys.argv[2]), workers=1); " + PRINT_PEAK_MB
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(bag), str(out)], capture_output=True, text=True, check=True
    )
    return float(res.stdout.strip().splitlines()[-1])


def run(seconds: float = 20.0, rounds: int = 3) -> list[Row]:
    cpus = usable_cpus()
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        bags = [
            write_ros2_bag(tmp / f"ep{i}", SynthConfig(duration_s=seconds, image_size=SIZE, seed=i))
            for i in range(2)
        ]
        ours(bags, tmp / "warm")  # imports, page cache
        limit_all = AllCpuLimit()
        t_ours = t_limit = t_whole = t_all = t_floor = float("inf")
        n_ours = n_limit = 0
        for k in range(rounds):  # in turn, so that all sides meet the same load
            t0 = time.perf_counter()
            n_limit = limit(bags, tmp)
            t_limit = min(t_limit, time.perf_counter() - t0)
            t0 = time.perf_counter()
            limit_all(bags, tmp)
            t_all = min(t_all, time.perf_counter() - t0)
            t0 = time.perf_counter()
            n_ours = ours(bags, tmp / f"o{k}")
            t_ours = min(t_ours, time.perf_counter() - t0)
            t_whole = min(t_whole, _whole(bags, tmp / f"w{k}"))
            t_floor = min(t_floor, startup_floor(EXPORT_MODULES))
        limit_all.close()
        tail_row = tail(tmp, seconds, rounds)
        short = write_ros2_bag(tmp / "short", SynthConfig(duration_s=30, image_size=SIZE))
        long = write_ros2_bag(tmp / "long", SynthConfig(duration_s=300, image_size=SIZE))
        m_short, m_long = _peak_mb(short, tmp / "ms"), _peak_mb(long, tmp / "ml")
    note = f"2 x {seconds:.0f} s ROS 2 bags, {SIZE[0]}x{SIZE[1]} JPEG 30 Hz -> LeRobot v3.0, 1 worker"
    t_best = min(t_limit, t_all)
    return [
        Row(
            "export, 1 worker vs limit",
            n_ours / t_ours,
            n_limit / t_limit,
            "frames/s",
            0.8,
            note + "; limit: rosbags read + JPEG decode + PyAV encode, same encoder and options",
        ),
        Row(
            "export, whole command vs all-CPU limit",
            n_ours / t_whole,
            n_limit / t_best,
            "frames/s",
            0.8,
            f"`vla0-data export` of the same bags as a process, start-up included, default workers "
            f"({cpus} here): {t_whole:.2f} s; the limit in {cpus} processes, each with "
            f"{encoder_threads(cpus, cpus)} encoder threads as the command gives each worker: "
            f"{t_all:.2f} s; in one process with every thread: {t_limit:.2f} s (the faster is the "
            f"baseline); a process that only starts Python and imports the limit's libraries takes "
            f"{t_floor:.2f} s, so no command reaches more than {t_best / (t_best + t_floor):.2f}x here",
        ),
        Row(
            "export, whole command vs all-CPU limit, start-up on both sides",
            n_ours / t_whole,
            n_limit / (t_best + t_floor),
            "frames/s",
            0.8,
            f"the limit's processes started as a command starts them: {t_floor:.2f} s of Python start-up "
            f"and the limit's imports ({', '.join(EXPORT_MODULES)}) + {t_best:.2f} s",
        ),
        tail_row,
        Row(
            "export peak memory, 30 s / 5 min recording",
            m_short,
            m_long,
            "MB (higher ratio = flatter)",
            1 / 1.2,
            f"30 s: {m_short:.0f} MB, 5 min: {m_long:.0f} MB",
        ),
    ]
