"""``convert s3://... --out s3://... --engine ray`` on a multi-node Ray cluster (a head and two
worker nodes on this machine) against the loopback S3 server: every worker reads its source
from the store and PUTs its parts and shards there itself, so the driver's disk holds nothing
of the run; the bytes are those of the local engine writing a local folder; a killed driver's
rerun resumes from the parts in the store; and the manifest is the last object written.

The cluster is started without the store's variables in its environment (no endpoint, no
credentials), as the nodes of a real cluster would be: the run hands them to its tasks."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import read_manifest
from vla0_data.storage.registry import ENVIRONMENT
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

pytest.importorskip("ray")

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.25)
pytestmark = pytest.mark.slow


@contextlib.contextmanager
def _without(names: tuple[str, ...]) -> Iterator[None]:
    saved = {k: os.environ.pop(k) for k in names if k in os.environ}
    try:
        yield
    finally:
        os.environ.update(saved)


@pytest.fixture(scope="module")
def cluster(s3):
    from vla0_data.testing.ray_cluster import local_cluster

    with contextlib.ExitStack() as stack:
        with _without(ENVIRONMENT):  # the nodes' processes start without the store's variables
            c = stack.enter_context(local_cluster(worker_nodes=2, cpus_per_node=1, object_store_mb=80))
        yield c
    assert not c.pids(), "a process of the cluster outlived its teardown"


@pytest.fixture(scope="module")
def sources(s3, tmp_path_factory):
    """Two recordings of 12 s at 15 fps (two parts each), uploaded: their URIs and the spec."""
    root = tmp_path_factory.mktemp("rec")
    bucket = s3.bucket("cluster")
    uris = []
    for i in range(2):
        cfg = SynthConfig(duration_s=12.0, image_size=(96, 72), seed=i)
        local = write_ros2_bag(root / f"ep{i}", cfg) if i == 0 else write_ros1_bag(root / f"ep{i}.bag", cfg)
        uris.append(s3.upload(local, f"{bucket}/rec/{local.name}"))
    spec = root / "spec.toml"
    SPEC.save(spec)
    return uris, spec


@pytest.fixture(scope="module")
def local(sources, tmp_path_factory):
    """The same sources converted by the local engine into a local folder."""
    return Path(convert(sources[0], SPEC, tmp_path_factory.mktemp("local") / "out", workers=1).out_dir)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _driver_env(cluster, s3, root: Path) -> dict[str, str]:
    """The driver's environment: the store's variables, and its own temporary and staging
    folders, to see that nothing of the run lands there."""
    (root / "tmp").mkdir()
    return {
        **cluster.env,
        **s3.env(),
        "TMPDIR": str(root / "tmp"),
        "VLA0_STAGING_DIR": str(root / "staging"),
    }


def _cmd(sources, out: str, cluster) -> list[str]:
    uris, spec = sources
    return [
        "convert",
        *uris,
        "-p",
        str(spec),
        "--out",
        out,
        "--engine",
        "ray",
        "--ray-address",
        cluster.address,
    ]


def _left_on_the_driver(root: Path) -> list[str]:
    """What the run left in the driver's temporary and staging folders."""
    found = [str(p) for p in (root / "tmp").rglob("*")]
    return found + ([str(root / "staging")] if (root / "staging").exists() else [])


def _convert(sources, out: str, cluster, env: dict[str, str]):
    """The conversion into ``out`` on the cluster, as a command of its own, to its end."""
    return procs.run(
        [sys.executable, "-m", "vla0_data", *_cmd(sources, out, cluster)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_ray_workers_write_parts_and_shards_to_the_store_and_the_bytes_are_the_local_ones(
    cluster, s3, sources, local, tmp_path
):
    out = "s3://cluster/shards"
    env = _driver_env(cluster, s3, tmp_path)
    res = _convert(sources, out, cluster, env)
    assert res.returncode == 0, res.stderr
    assert f"engine ray (the cluster at {cluster.address})" in res.stdout
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)
    assert _left_on_the_driver(tmp_path) == []
    keys = s3.keys(out)
    assert not any(k.startswith(".work") for k in keys) and ".lock" not in keys
    infos = {i.path.rsplit("/", 1)[-1]: i for i in s3.fs.get_file_info([f"cluster/shards/{k}" for k in keys])}
    assert all(i.mtime <= infos["manifest.json"].mtime for i in infos.values()), "the manifest is last"


def test_a_killed_driver_leaves_no_manifest_and_its_rerun_resumes_from_the_parts_in_the_store(
    cluster, s3, sources, local, tmp_path
):
    out = "s3://cluster/killed"
    env = _driver_env(cluster, s3, tmp_path)

    def half_done() -> None:  # parts in the store, no manifest, and a reader is refused
        deadline = time.monotonic() + 60
        while not [k for k in s3.keys(out) if k.startswith(".work/ep-") and k.endswith(".json")]:
            assert time.monotonic() < deadline, "no part written"
            time.sleep(0.05)
        assert "manifest.json" not in s3.keys(out)
        with pytest.raises(Vla0Error, match="conversion not finished"):
            read_manifest(out)

    procs.kill_9_after_first_part(_cmd(sources, out, cluster), at_the_mark=half_done, env=env)
    assert "manifest.json" not in s3.keys(out)
    res = _convert(sources, out, cluster, env)
    assert res.returncode == 0, res.stderr
    assert "resumed:" in res.stdout, res.stdout
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)
    assert _left_on_the_driver(tmp_path) == []
