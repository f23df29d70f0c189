"""Conversion on a Ray cluster (a head and two worker nodes of one CPU each, on this machine)
against ``--engine local`` with as many workers, both as the command a user runs; the shards
must be byte-identical (asserted)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.timing import Row
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

ROOT = Path(__file__).resolve().parents[1]
NODES = 2  # worker nodes, one CPU each; the local engine gets as many workers


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _convert(cmd: list[str], out: Path, env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([*cmd, "--out", str(out)], check=True, env=env, stdout=subprocess.DEVNULL, timeout=600)
    return time.perf_counter() - t0


def run(episodes: int = 4, seconds: float = 10.0, rounds: int = 2) -> list[Row]:
    from vla0_data.testing.ray_cluster import local_cluster

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bags = [
            str(
                write_ros2_bag(tmp / f"ep{i}", SynthConfig(duration_s=seconds, image_size=(640, 480), seed=i))
            )
            for i in range(episodes)
        ]
        spec = tmp / "spec.toml"
        PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=30.0).save(spec)
        base = [sys.executable, "-m", "vla0_data", "convert", *bags, "-p", str(spec)]
        with local_cluster(worker_nodes=NODES, cpus_per_node=1, object_store_mb=80) as cluster:
            on_cluster = [*base, "--engine", "ray", "--ray-address", cluster.address]
            local = [*base, "--engine", "local", "-w", str(NODES)]
            best = {"ray": float("inf"), "local": float("inf")}
            for k in range(rounds):  # alternately, so that both meet the same disturbances
                for name, cmd in (("ray", on_cluster), ("local", local)):
                    best[name] = min(best[name], _convert(cmd, tmp / f"{name}{k}", cluster.env))
            identical = all(_files(tmp / f"ray{k}") == _files(tmp / "local0") for k in range(rounds))
        assert identical, "the cluster's shards differ from the local engine's"
        frames = _frames(tmp / "local0")
    return [
        Row(
            f"convert on a Ray cluster (head + {NODES} worker nodes of 1 CPU, this machine) vs "
            f"--engine local -w {NODES}",
            frames / best["ray"],
            frames / best["local"],
            "frames/s",
            0.0,
            f"{episodes} x {seconds:g} s 640x480 recordings, the whole command, best of {rounds}; "
            "ratio reported (no target); shards byte-identical (asserted)",
        )
    ]


def _frames(out: Path) -> int:
    from vla0_data.shards.manifest import read_manifest

    return sum(read_manifest(out).counts.frames.values())
