"""Object storage against local disk, on a local S3 server (moto, loopback): conversion reading
from and writing to it, shard streaming from it, and peak memory of a long recording read from
it. Loopback HTTP costs little, so what these measure is the storage layer's own overhead:
ranged reads of the recording, the parts and shards PUT by the tasks (and the parts read back by
the shard tasks), the streaming generator."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from benchmarks.convert import _peak_convert_mb, _spec
from benchmarks.timing import Row
from vla0_data.storage.blocks import SETTLED_S
from vla0_data.storage.local_server import environment
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SIZE = (320, 240)
ENV = {"AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench", "AWS_REGION": "us-east-1"}


def _upload(fs, local: Path, key: str) -> str:
    from pyarrow.fs import LocalFileSystem, copy_files

    copy_files(str(local), key, LocalFileSystem(), fs)
    return f"s3://{key}"


def _convert(sources: list[str], out: str, workers: int = 1) -> int:
    from vla0_data.convert.run import convert

    m = convert(sources, _spec().with_overrides(shard_size_mb=4.0), out, workers=workers).manifest
    return sum(m.counts.frames.values())


def _stream(shards: str) -> int:
    from vla0_data.shards import load_shards

    return sum(1 for _ in load_shards(shards, masking=None))


def fresh_process() -> None:
    """What this process keeps of object storage dropped, as a new command starts without it."""
    from vla0_data.shards import remote
    from vla0_data.storage import blocks, written

    blocks.CACHE.clear()
    written.clear()
    remote.forget_kept()


@contextmanager
def _server() -> Iterator[str]:
    """The local S3 server as a process of its own (in this one, its request handling would
    share the conversion's interpreter lock and be counted against it); yields its endpoint."""
    cmd = [sys.executable, "-m", "vla0_data.storage.local_server", "--port", "0", "--bucket", "bench"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, text=True, start_new_session=True, env={**os.environ, **ENV}
    )
    try:
        line = proc.stdout.readline().strip() if proc.stdout else ""
        if not line.startswith("VLA0_S3_ENDPOINT="):
            raise RuntimeError(f"the local S3 server did not start: {line!r}")
        yield line.split("=", 1)[1]
    finally:
        with suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run(seconds: float = 20.0, long_s: float = 300.0, rounds: int = 3) -> list[Row]:
    from pyarrow.fs import S3FileSystem

    with tempfile.TemporaryDirectory() as tmp_s, _server() as endpoint:
        tmp = Path(tmp_s)
        with environment(**ENV, VLA0_S3_ENDPOINT=endpoint):
            fs = S3FileSystem(endpoint_override=endpoint.removeprefix("http://"), scheme="http")
            bags = [
                write_ros2_bag(tmp / f"ep{i}", SynthConfig(duration_s=seconds, image_size=SIZE, seed=i))
                for i in range(2)
            ]
            uris = [_upload(fs, b, f"bench/rec/{b.name}") for b in bags]
            uploaded = time.perf_counter()
            local = [str(b) for b in bags]
            # the long recording written and uploaded first: the short ones have been in the
            # bucket a while when the rounds start, as a user's recordings have (settled objects
            # are read through the block cache, storage.blocks)
            long = write_ros2_bag(tmp / "long", SynthConfig(duration_s=long_s, image_size=SIZE))
            long_uri = _upload(fs, long, "bench/rec/long")
            time.sleep(max(0.0, SETTLED_S - (time.perf_counter() - uploaded)))
            _convert(local, str(tmp / "warm"))
            t_local = t_s3 = float("inf")
            n = 0
            for k in range(rounds):  # alternately, so that both meet the same load; new outputs
                t0 = time.perf_counter()
                n = _convert(local, str(tmp / f"local{k}"))
                t_local = min(t_local, time.perf_counter() - t0)
                fresh_process()
                t0 = time.perf_counter()
                _convert(uris, f"s3://bench/out{k}")
                t_s3 = min(t_s3, time.perf_counter() - t0)
            s_local = s_s3 = float("inf")
            for _ in range(2 * rounds):
                t0 = time.perf_counter()
                rows = _stream(str(tmp / "local0"))
                s_local = min(s_local, time.perf_counter() - t0)
                fresh_process()
                t0 = time.perf_counter()
                _stream("s3://bench/out0")
                s_s3 = min(s_s3, time.perf_counter() - t0)
            m_local, m_s3 = _peak_convert_mb(long, tmp / "ml"), _peak_convert_mb(long_uri, tmp / "ms")
    note = f"2 x {seconds:.0f} s ROS 2 bags, {SIZE[0]}x{SIZE[1]} JPEG 30 Hz, 1 worker, moto S3 on loopback"
    return [
        Row(
            "convert, S3 in and out vs local disk",
            n / t_s3,
            n / t_local,
            "frames/s",
            0.8,
            f"{note}, the recordings in the bucket {SETTLED_S:.0f} s or more before the rounds; S3: "
            f"{t_s3:.2f} s (every part, part metadata and shard one PUT), local: {t_local:.2f} s",
        ),
        Row(
            "shard streaming, S3 vs local",
            rows / s_s3,
            rows / s_local,
            "rows/s",
            0.8,
            f"load_shards(masking=None) over every train row ({rows}), sha256 verification included",
        ),
        Row(
            "convert peak memory, 5 min recording, local / S3 read",
            m_local,
            m_s3,
            "MB (higher ratio = less extra)",
            1 / 1.2,
            f"{long_s:.0f} s ROS 2 bag; local read: {m_local:.0f} MB, from S3: {m_s3:.0f} MB",
        ),
    ]
