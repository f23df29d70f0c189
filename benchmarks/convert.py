"""End-to-end conversion against its limit and a naive converter; workers; shard reading
against LeRobot-style per-frame video seeking; peak memory against recording length."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from benchmarks.timing import PRINT_PEAK_MB, Row, best_in_turn, reachable_target
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.tasks import FRAMES_PER_PART
from vla0_data.runner.scan import windows_for
from vla0_data.testing.recordings import SynthConfig, camera_image, write_ros2_bag

ROOT = Path(__file__).resolve().parents[1]  # the checkout: benchmarks run from one


def _spec() -> PipelineSpec:
    return PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=30.0)


def _images(bags: list[Path], share: int = 0, shares: int = 1):
    """Every message of ``bags`` deserialized (joints included), yielding the bytes of every
    ``shares``-th camera image from the ``share``-th on."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    k = 0
    for bag in bags:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
            for conn, _, raw in r.messages():
                msg = r.deserialize(raw, conn.msgtype)
                if conn.msgtype.endswith("CompressedImage"):
                    if k % shares == share:
                        yield msg.data.tobytes()
                    k += 1


def limit(bags: list[Path], share: int = 0, shares: int = 1) -> int:
    """Raw rosbags read + reduced-size JPEG decode + resize + JPEG encode, writing nothing (of
    every ``shares``-th image: one process's share of :class:`AllCpuLimit`)."""
    quality = _spec().output.jpeg_quality
    n = 0
    for data in _images(bags, share, shares):
        img = Image.open(io.BytesIO(data))
        img.draft("RGB", (224, 224))
        out = io.BytesIO()
        img.convert("RGB").resize((224, 224), Image.BILINEAR).save(out, format="JPEG", quality=quality)
        n += 1
    return n


class AllCpuLimit:
    """The limit on every usable CPU: N processes at once, each reading every message of the
    bags and encoding every N-th image. Its processes are started (and their imports done)
    before the first timed call, as a user's machine has Python's start-up behind it."""

    def __init__(self) -> None:
        from vla0_data.runner.engine import new_pool, usable_cpus

        self.n = usable_cpus()
        self.pool = new_pool(self.n)
        list(self.pool.map(_ref_work, [1] * self.n))

    def __call__(self, bags: list[Path]) -> int:
        return sum(self.pool.map(limit, [bags] * self.n, range(self.n), [self.n] * self.n))

    def close(self) -> None:
        self.pool.shutdown()


def naive(bags: list[Path]) -> int:
    """A naive converter: full-size decode, resize, PNG encode of every frame."""
    n = 0
    for data in _images(bags):
        img = Image.open(io.BytesIO(data)).convert("RGB").resize((224, 224), Image.BILINEAR)
        img.save(io.BytesIO(), format="PNG")
        n += 1
    return n


def ours(bags: list[Path], out: Path, workers: int | None) -> int:
    from vla0_data.convert.run import convert

    res = convert([str(b) for b in bags], _spec(), out, workers=workers)
    return res.manifest.counts.frames["train"]


def _timed(fn, *args, repeat: int = 2) -> tuple[float, int]:
    """Fastest of ``repeat`` runs (the least disturbed by the other load on a shared machine).
    A callable taking an output folder gets a fresh one each time."""
    best, n = float("inf"), 0
    for k in range(repeat):
        call_args = [
            a.with_name(f"{a.name}-{k}") if isinstance(a, Path) and not a.exists() else a for a in args
        ]
        t0 = time.perf_counter()
        n = fn(*call_args)
        best = min(best, time.perf_counter() - t0)
    return best, n


def _ref_work(n: int) -> int:
    """Pure CPU work (resize + JPEG encode) for the machine's own 2-process scaling."""
    img = Image.fromarray(camera_image(0, (640, 480)))
    for _ in range(n):
        img.resize((224, 224), Image.BILINEAR).save(io.BytesIO(), format="JPEG")
    return n


class MachineScaling:
    """How much faster two processes do embarrassingly parallel work than one: the ceiling for
    any 2-worker speed-up on this (shared) machine, sampled beside each timed conversion so that
    both meet the same load; the best of each side over the samples."""

    def __init__(self, n: int = 300) -> None:
        from vla0_data.runner.engine import new_pool

        self.n, self.t1, self.t2 = n, float("inf"), float("inf")
        self.pool = new_pool(2)
        list(self.pool.map(_ref_work, [2, 2]))

    def sample(self) -> None:
        t0 = time.perf_counter()
        _ref_work(self.n)
        t1 = time.perf_counter()
        list(self.pool.map(_ref_work, [self.n // 2, self.n // 2]))
        self.t1, self.t2 = min(self.t1, t1 - t0), min(self.t2, time.perf_counter() - t1)

    @property
    def ratio(self) -> float:
        return self.t1 / self.t2

    def close(self) -> None:
        self.pool.shutdown()


def _peak_convert_mb(bag: Path, out: Path) -> float:
    code = (
        "import sys; from pathlib import Path; from benchmarks.convert import _spec; "
        "from vla0_data.convert.run import convert; "
        "convert([sys.argv[1]], _spec().with_overrides(shard_size_mb=4.0), Path(sys.argv[2])); "
        + PRINT_PEAK_MB
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(bag), str(out)], capture_output=True, text=True, check=True
    )
    return float(res.stdout.strip().splitlines()[-1])


def _lerobot_style(video: Path, n: int, fps: int) -> int:
    """Per-frame random access as a LeRobot-style loader does: seek, then decode to the frame."""
    import av

    rng = np.random.default_rng(0)
    got = 0
    with av.open(str(video)) as c:
        s = c.streams.video[0]
        for i in rng.permutation(n):
            t = i / fps
            c.seek(int(t / s.time_base), stream=s, backward=True)
            for f in c.decode(s):
                if f.time is not None and f.time >= t - 0.5 / fps:
                    f.to_ndarray(format="rgb24")
                    got += 1
                    break
    return got


def stored_images(shards: Path) -> Iterator[bytes]:
    """Each row's first image as a conversion's shards hold it (encoded), read with pyarrow alone,
    one shard at a time."""
    import pyarrow.parquet as pq

    for p in sorted((shards / "data").rglob("*.parquet")):
        for cells in pq.read_table(p, columns=["images"]).column("images").to_pylist():
            yield cells[0]["bytes"]


def reading(tmp: Path) -> Row:
    from vla0_data.convert.run import convert
    from vla0_data.shards import load_shards
    from vla0_data.sources import open_recording
    from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3

    n, fps = 600, 30
    rng = np.random.default_rng(0)
    imgs = np.stack([camera_image(i, (224, 224)) for i in range(n)])
    ep = EpisodeData(
        rng.normal(size=(n, 6)), rng.normal(size=(n, 6)), {"observation.images.front": imgs}, "task"
    )
    root = write_lerobot_v3(tmp / "lerobot", [ep], fps=fps, codec="h264")
    spec = open_recording(root).default_spec()
    convert([str(root)], spec, tmp / "lr-shards")

    def shard_reader() -> int:
        k = 0
        for row in load_shards(tmp / "lr-shards", seed=0, epoch=0, verify=False):
            np.asarray(row["images"][0])
            k += len(row["mask_positions"]) >= 0
        return k

    def bare_decode() -> int:
        """The ceiling of any reader of these shards: pyarrow read + one PIL decode per image."""
        k = 0
        for data in stored_images(tmp / "lr-shards"):
            np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
            k += 1
        return k

    video = root / "videos/observation.images.front/chunk-000/file-000.mp4"
    shard_reader()
    t_ours = t_base = t_bare = float("inf")
    k = kb = kc = 0
    for _ in range(3):  # in turn, so that all meet the same load
        t, k = _timed(shard_reader, repeat=1)
        t_ours = min(t_ours, t)
        t, kb = _timed(_lerobot_style, video, n, fps, repeat=1)
        t_base = min(t_base, t)
        t, kc = _timed(bare_decode, repeat=1)
        t_bare = min(t_bare, t)
    return Row(
        "streaming shard read with masking",
        k / t_ours,
        kb / t_base,
        "samples/s",
        0.6,
        "vs LeRobot-style per-frame seek + decode of an h264 mp4 (224x224, random order, a keyframe "
        f"every 2 frames): ours {k / t_ours:.0f}, baseline {kb / t_base:.0f} samples/s; the ceiling "
        f"(pyarrow + one PIL decode per image, no datasets) {kc / t_bare:.0f} samples/s, "
        f"{(kc / t_bare) / (kb / t_base):.2f}x the baseline",
    )


def _command() -> list[str]:
    """``vla0-data`` as a user runs it: the console script beside this Python, else ``-m``."""
    script = Path(sys.executable).with_name("vla0-data")
    return [str(script)] if script.exists() else [sys.executable, "-m", "vla0_data"]


def _whole(bag: Path, out: Path, *flags: str) -> float:
    """Seconds of one ``vla0-data convert`` run, as a process of its own, start-up included."""
    cmd = [*_command(), "convert", str(bag), "--pipeline", str(ROOT / "pipelines/so100_ros2.toml")]
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--out", str(out), *flags], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


# What the limit imports: a process that starts Python and imports these is what any converter
# built on rosbags and PIL pays before its first frame (and what the limits, whose processes
# are started before the clock, do not).
LIMIT_MODULES = (
    "PIL.Image",
    "PIL.JpegImagePlugin",
    "rosbags.highlevel",
    "rosbags.typesys.stores.ros2_humble",
)


def startup_floor(modules: tuple[str, ...]) -> float:
    """Seconds of a process that starts this Python, imports ``modules`` and exits."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import " + ", ".join(modules)], check=True)
    return time.perf_counter() - t0


def _whole_sides(bag: Path, base: Path, limit_all: AllCpuLimit) -> dict[str, Callable[[int], object]]:
    """The sides of the whole-command rows, each called with the round's number."""
    return {
        "floor": lambda k: startup_floor(LIMIT_MODULES),
        "limit": lambda k: limit([bag]),
        "limit_all": lambda k: limit_all([bag]),
        "all": lambda k: _whole(bag, base.with_name(f"{base.name}-all-{k}")),
        "one": lambda k: _whole(bag, base.with_name(f"{base.name}-one-{k}"), "--workers", "1"),
        "in_all": lambda k: ours([bag], base.with_name(f"{base.name}-in-all-{k}"), None),
        "in_one": lambda k: ours([bag], base.with_name(f"{base.name}-in-one-{k}"), 1),
    }


def _phases(bag: Path, out: Path) -> dict[str, float]:
    """CPU seconds of each phase of an in-process conversion at one worker (everything in this
    process, so the figures count work, not the machine's other load): the scan (with the
    checks before it), the parts, stats + assembly, the card and manifest."""
    marks: dict[str, float] = {}

    def progress(phase: str, done: int, total: int) -> None:
        marks[phase.split(":")[0]] = time.process_time()

    from vla0_data.convert.run import convert

    t0 = time.process_time()
    convert([str(bag)], _spec(), out, workers=1, progress=progress)
    t1 = time.process_time()
    return {
        "scan": marks["scan"] - t0,
        "parts": marks["write"] - marks["scan"],
        "assembly": marks["shards"] - marks["write"],
        "manifest": t1 - marks["shards"],
    }


def _phase_tasks(
    bag: Path, ph: dict[str, float], frames: int, shards: int, cpus: int
) -> dict[str, tuple[float, int]]:
    """Each parallel phase of converting ``bag`` as (CPU seconds, tasks) on ``cpus`` CPUs."""
    return {
        "scan": (ph["scan"], windows_for(str(bag), "rosbag", cpus)),
        "parts": (ph["parts"], -(-frames // FRAMES_PER_PART)),
        "shards": (ph["assembly"], shards),
    }


def expected_speedup(serial: float, phases: dict[str, tuple[float, int]], cpus: int) -> float:
    """The whole command's speed-up on ``cpus`` CPUs over one: ``serial`` seconds run alone, and
    each phase's (seconds, tasks) shared by at most as many workers as it has tasks (Amdahl's
    law with each parallel phase capped by its task count)."""
    one = serial + sum(t for t, _ in phases.values())
    return one / (serial + sum(t / min(cpus, n) for t, n in phases.values()))


def whole_command(tmp: Path, rounds: int = 4) -> list[Row]:
    """The command a user times, against the limit, every side timed in turn in each round: one
    640x480 JPEG ROS 2 bag (30 Hz camera, 200 Hz joints), ``vla0-data convert`` as a process at
    the default worker count against the limit on every CPU, and at ``--workers 1`` against the
    limit on one; the in-process conversion (warm pool) beside each. This process's own pools end
    first: the command's workers get the machine to themselves."""
    from vla0_data.runner.engine import shutdown_pools, usable_cpus

    shutdown_pools()
    cpus = usable_cpus()
    limit_all = AllCpuLimit()
    rows = []
    for seconds, target_all, target_one in ((30, 0.8, 0.8), (120, 0.9, 0.9)):
        bag = write_ros2_bag(tmp / f"whole{seconds}", SynthConfig(duration_s=seconds, image_size=(640, 480)))
        n = limit([bag])  # the page cache
        ours([bag], tmp / f"whole{seconds}-warm", None)  # the in-process pool's imports
        t = best_in_turn(_whole_sides(bag, tmp / f"whole{seconds}", limit_all), rounds)
        runs = [_phases(bag, tmp / f"whole{seconds}-phases-{k}") for k in range(2)]
        ph = min(runs, key=lambda d: sum(d.values()))
        # Serial on any CPU count: start-up (the whole command at one worker less the same work
        # in-process), the plan of the recording from its scan's windows (a few milliseconds, in
        # the scan's figure), the card and manifest. Parallel: the scan in its windows, the parts,
        # the shards (one task each); on N CPUs each phase has at most as many workers as tasks.
        startup = max(0.0, t["one"] - t["in_one"])
        serial = startup + ph["manifest"]
        shards = len(list((tmp / f"whole{seconds}-phases-0" / "data").glob("*.parquet")))
        share = serial / (serial + sum(ph[k] for k in ("scan", "parts", "assembly")))
        expected = ", ".join(
            f"{c} CPUs {expected_speedup(serial, _phase_tasks(bag, ph, n, shards, c), c):.1f}x"
            for c in (2, 16, 64)
        )
        started = t["floor"] + t["limit_all"]  # the limit's processes as a command starts them
        target, why = reachable_target(target_all, t["limit_all"] / started)
        rows += [
            Row(
                f"whole command, {seconds} s recording vs all-CPU limit",
                n / t["all"],
                n / t["limit_all"],
                "frames/s",
                target,
                f"`vla0-data convert` as a process at the default workers ({cpus} here) {t['all']:.2f} s, "
                f"the limit in {cpus} processes {t['limit_all']:.2f} s (the limit's own {cpus}-process "
                f"scaling: {t['limit'] / t['limit_all']:.2f}x); in-process {t['in_all']:.2f} s "
                f"({t['limit_all'] / t['in_all']:.2f}x); a process that only starts Python and imports "
                f"the limit's libraries takes {t['floor']:.2f} s, so no command reaches more than "
                f"{t['limit_all'] / started:.2f}x here{'; ' + why if why else ''}; {rounds} rounds",
            ),
            Row(
                f"whole command, {seconds} s recording vs all-CPU limit, start-up on both sides",
                n / t["all"],
                n / started,
                "frames/s",
                target_all,
                f"the limit's processes started as a command starts them: {t['floor']:.2f} s of Python "
                f"start-up and the limit's imports ({', '.join(LIMIT_MODULES)}) + {t['limit_all']:.2f} s",
            ),
            Row(
                f"whole command at 1 worker, {seconds} s recording vs limit",
                n / t["one"],
                n / t["limit"],
                "frames/s",
                target_one,
                f"`vla0-data convert --workers 1` as a process {t['one']:.2f} s, the limit on one core "
                f"{t['limit']:.2f} s; in-process {t['in_one']:.2f} s ({t['limit'] / t['in_one']:.2f}x); "
                f"serial work (start-up {startup:.2f} s, manifest {ph['manifest']:.3f} s) {share:.1%} of the "
                f"one-worker total; in parallel the scan {ph['scan']:.2f} s (in "
                f"{windows_for(str(bag), 'rosbag', cpus)} windows here, "
                f"{windows_for(str(bag), 'rosbag', 64)} on 64 CPUs), parts {ph['parts']:.2f} s "
                f"({-(-n // FRAMES_PER_PART)}), shards {ph['assembly']:.2f} s ({shards}): expected speed-up "
                f"at the default workers on {expected}",
            ),
        ]
    limit_all.close()
    shutdown_pools()
    return rows


def run(episodes: int = 4, seconds: float = 15.0, repeat: int = 8) -> list[Row]:
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        bags = [
            write_ros2_bag(tmp / f"ep{i}", SynthConfig(duration_s=seconds, image_size=(640, 480), seed=i))
            for i in range(episodes)
        ]
        limit(bags)  # warm the page cache
        # Warm up imports and the worker pool's fork server, so that conversion, not Python's
        # start-up, is what is timed.
        warm = [
            write_ros2_bag(tmp / f"warm{i}", SynthConfig(duration_s=0.5, image_size=(64, 48), seed=i))
            for i in range(2)
        ]
        ours(warm, tmp / "warm-1", 1)
        ours(warm, tmp / "warm-2", 2)
        t_naive, n_naive = _timed(naive, bags)
        # The limit, one worker, two, and the machine's own scaling, in turn, so that all meet
        # the same disturbances (a second core shared with other load slows only the 2-process
        # runs, hence more rounds than the other sections take).
        t_limit, t1, t2, n_limit, n1, n2 = float("inf"), float("inf"), float("inf"), 0, 0, 0
        machine = MachineScaling()
        for k in range(repeat):
            t, n_limit = _timed(limit, bags, repeat=1)
            t_limit = min(t_limit, t)
            t, n1 = _timed(ours, bags, tmp / f"w1-{k}", 1, repeat=1)
            t1 = min(t1, t)
            t, n2 = _timed(ours, bags, tmp / f"w2-{k}", 2, repeat=1)
            t2 = min(t2, t)
            machine.sample()
        machine.close()
        scaling = machine.ratio
        # Durability's price: the same conversion with and without the fsyncs, in turn.
        t_durable, t_loose = float("inf"), float("inf")
        for k in range(3):
            t, _ = _timed(ours, bags, tmp / f"d-{k}", 1, repeat=1)
            t_durable = min(t_durable, t)
            os.environ["VLA0_FSYNC"] = "0"
            try:
                t, _ = _timed(ours, bags, tmp / f"nd-{k}", 1, repeat=1)
            finally:
                del os.environ["VLA0_FSYNC"]
            t_loose = min(t_loose, t)
        same = all(
            (tmp / "w1-0-0" / "data" / p.name).read_bytes() == p.read_bytes()
            for p in (tmp / "w2-0-0" / "data").iterdir()
        )
        note = f"{episodes} x {seconds:.0f} s ROS 2 bags, 640x480 JPEG 30 Hz -> 224x224 JPEG shards"
        rows = [
            Row(
                "convert, 1 worker vs limit",
                n1 / t1,
                n_limit / t_limit,
                "frames/s",
                0.8,
                note + "; limit: rosbags read + draft decode + resize + JPEG encode, no writes",
            ),
            Row(
                "convert, 1 worker vs naive",
                n1 / t1,
                n_naive / t_naive,
                "frames/s",
                5.0,
                "naive: full-size decode + resize + PNG encode per frame",
            ),
            Row(
                "convert, 2 workers vs 1",
                n2 / t2,
                n1 / t1,
                "frames/s",
                1.8,
                f"byte-identical output: {same}; this machine's own 2-process scaling of pure JPEG work "
                f"in this run: {scaling:.2f}x (ours / the machine's: {(n2 / t2) / (n1 / t1) / scaling:.2f})",
            ),
            Row(
                "convert, durable writes vs no fsync",
                n1 / t_durable,
                n1 / t_loose,
                "frames/s",
                0.9,
                "every part, shard and the manifest fsynced before its rename, its folder after; "
                "baseline VLA0_FSYNC=0",
            ),
            reading(tmp),
        ]
        short = write_ros2_bag(tmp / "short", SynthConfig(duration_s=10, image_size=(640, 480)))
        long = write_ros2_bag(tmp / "long", SynthConfig(duration_s=60, image_size=(640, 480)))
        m_short, m_long = _peak_convert_mb(short, tmp / "ms"), _peak_convert_mb(long, tmp / "ml")
        rows += whole_command(tmp)
        rows.append(
            Row(
                "convert peak memory, 10 s / 60 s recording",
                m_short,
                m_long,
                "MB (higher ratio = flatter)",
                1 / 1.2,
                f"4 MB shards; 10 s: {m_short:.0f} MB, 60 s: {m_long:.0f} MB",
            )
        )
        return rows
