"""Outputs in S3: the bytes of a local output, the manifest last, resumed after a kill, one writer."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from tests import procs
from tests.storage.recordings import CFG, ROS_SPEC
from vla0_data.convert.run import convert
from vla0_data.errors import Vla0Error
from vla0_data.storage.lock import PrefixLock
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return [
        str(write_ros2_bag(root / "a", SynthConfig(duration_s=2.0, image_size=CFG.image_size, seed=1))),
        str(write_ros1_bag(root / "b.bag", SynthConfig(duration_s=1.5, image_size=CFG.image_size, seed=2))),
    ]


@pytest.fixture(scope="module")
def local(bags, tmp_path_factory):
    return Path(convert(bags, ROS_SPEC, tmp_path_factory.mktemp("local") / "out", workers=1).out_dir)


def test_convert_to_s3_writes_the_bytes_of_a_local_conversion_and_reruns_up_to_date(
    s3, bags, local, tmp_path
):
    out = f"{s3.bucket('outputs')}/same"
    res = convert(bags, ROS_SPEC, out, workers=2)
    assert not res.up_to_date
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)
    assert ".lock" not in s3.keys(out) and not any(k.startswith(".work") for k in s3.keys(out))
    again = convert(bags, ROS_SPEC, out, workers=1)
    assert again.up_to_date
    with pytest.raises(
        Vla0Error, match="s3://outputs/same already holds a conversion with a different config"
    ):
        convert(bags, ROS_SPEC.with_overrides(horizon=4), out)
    assert _tree(s3.download(out, tmp_path / "kept")) == _tree(local), "a refused run changes nothing"
    other = convert(bags, ROS_SPEC.with_overrides(horizon=4), out, overwrite=True)
    assert other.manifest.action.horizon == 4
    back = _tree(s3.download(out, tmp_path / "h4"))
    assert set(back) == {
        "manifest.json",
        "README.md",
        *(f"data/{s.path.split('/')[-1]}" for s in other.manifest.splits["train"].shards),
    }


def _parts_in(s3, out: str) -> list[str]:
    return [k for k in s3.keys(out) if k.startswith(".work/ep-") and k.endswith(".json")]


def test_a_killed_run_resumes_and_ends_with_the_local_bytes(s3, bags, local, tmp_path):
    """Killed while it builds: the lock it left is taken over (its holder is dead), the parts it
    finished in the prefix's work folder are kept, the prefix holds no manifest until the rerun
    has put every shard; nothing is built in a local staging folder."""
    out = f"{s3.bucket('outputs')}/killed"
    spec_path = tmp_path / "spec.toml"
    ROS_SPEC.save(spec_path)
    staging = Path(os.environ["VLA0_STAGING_DIR"])

    def uploaded() -> None:  # the run is paused; its part goes up behind it
        deadline = time.monotonic() + 60
        while not _parts_in(s3, out) and time.monotonic() < deadline:
            time.sleep(0.05)

    procs.kill_9_after_first_part(
        ["convert", *bags, "-p", spec_path, "--out", out, "-w", "1"], at_the_mark=uploaded, env=s3.env()
    )
    assert _parts_in(s3, out), "killed after it had finished a part"
    assert "manifest.json" not in s3.keys(out)
    assert ".lock" in s3.keys(out), "the killed run's lock is still there"
    res = convert(bags, ROS_SPEC, out, workers=1)
    assert res.resumed_parts >= 1
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)
    assert not list(staging.glob("killed-*")), "a conversion needs no staging folder"


def test_a_rerun_keeps_the_shards_already_published_and_replaces_the_wrong_ones(s3, bags, local, tmp_path):
    """A run killed while it published left some shards, one of them cut short, and an object
    from some other conversion: the rerun ends with exactly the local bytes."""
    out = f"{s3.bucket('outputs')}/published"
    shards = sorted((local / "data").iterdir())
    s3.upload(shards[0], f"{out}/data/{shards[0].name}")
    cut = tmp_path / "cut"
    cut.write_bytes(shards[1].read_bytes()[:100])
    s3.upload(cut, f"{out}/data/{shards[1].name}")
    s3.upload(cut, f"{out}/data/train-00099-of-00100.parquet")
    convert(bags, ROS_SPEC, out, workers=1)
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)


def test_a_part_in_the_store_that_fails_its_checksum_is_written_again(s3, bags, local, tmp_path):
    """A work folder of this conversion whose one part does not match its metadata (cut, or
    replaced): the part is written again, counted as remade, and the work folder goes."""
    from pyarrow.fs import FileType

    from vla0_data.convert.run import fingerprints_of

    out = f"{s3.bucket('outputs')}/damaged"
    work = "outputs/damaged/.work"
    for name, data in (
        ("fingerprint", fingerprints_of(bags, ROS_SPEC, None)[2].encode()),
        ("ep-00000-000000-00000.parquet", b"cut short"),
        ("ep-00000-000000-00000.json", b'{"rows": 1, "drops": {}, "sha256": "%s"}' % (b"0" * 64)),
    ):
        with s3.fs.open_output_stream(f"{work}/{name}") as f:
            f.write(data)
    res = convert(bags, ROS_SPEC, out, workers=1)
    assert (res.remade_parts, res.resumed_parts) == (1, 0)
    assert _tree(s3.download(out, tmp_path / "back")) == _tree(local)
    assert s3.fs.get_file_info(work).type == FileType.NotFound


def test_a_second_writer_into_a_locked_prefix_is_refused_in_one_line(s3, bags, tmp_path):
    out = f"{s3.bucket('outputs')}/contended"
    spec_path = tmp_path / "spec.toml"
    ROS_SPEC.save(spec_path)
    with PrefixLock(out, "conversion"):
        r = s3.cli("convert", *bags, "-p", spec_path, "--out", out)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert (
        len(lines) == 1
        and "s3://outputs/contended: another conversion is writing into this prefix" in lines[0]
    )
    assert s3.keys(out) == [], "the refused run wrote nothing"


def test_of_two_runs_racing_for_a_prefix_exactly_one_gets_it(s3):
    prefix = f"{s3.bucket('outputs')}/race"
    results: list[str] = []
    start = threading.Barrier(4)
    held: list[PrefixLock] = []

    def take() -> None:
        lock = PrefixLock(prefix)
        start.wait()
        try:
            lock.__enter__()
            held.append(lock)
            results.append("won")
        except Vla0Error as e:
            results.append(str(e))

    threads = [threading.Thread(target=take) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert results.count("won") == 1, results
        assert all("another conversion is writing" in r for r in results if r != "won")
    finally:
        for lock in held:
            lock.__exit__(None, None, None)
    assert ".lock" not in s3.keys(prefix)


def test_a_run_that_lost_its_lock_commits_nothing(s3):
    prefix = f"{s3.bucket('outputs')}/lost"
    with PrefixLock(prefix) as lock:
        with PrefixLock(prefix + "-other") as thief:  # another run's lock object put in its place
            s3.fs.copy_file("outputs/lost-other/.lock", "outputs/lost/.lock")
            with pytest.raises(Vla0Error, match="s3://outputs/lost: this run lost its lock"):
                lock.check()
        assert thief.token != lock.token


def test_an_expired_lease_is_taken_over(s3):
    prefix = f"{s3.bucket('outputs')}/expired"
    old = PrefixLock(prefix, lease_s=0.5)
    old.__enter__()
    old._stop.set()  # a holder that stopped renewing (hung, or on a machine that went away)
    old._thread.join()
    try:
        with pytest.raises(Vla0Error, match="another conversion"):
            PrefixLock(prefix).__enter__()
        time.sleep(0.6)
        with PrefixLock(prefix) as new:
            assert new.stale is not None and new.stale["token"] == old.token
    finally:
        old._stop.set()


def test_export_and_stats_to_s3_write_the_local_bytes(s3, bags, tmp_path):
    spec_path = tmp_path / "spec.toml"
    ROS_SPEC.save(spec_path)
    prefix = s3.bucket("outputs")
    runs = {}
    for name, out in (("local", tmp_path / "ds"), ("s3", f"{prefix}/ds")):
        r = s3.cli("export", *bags, "-p", spec_path, "--out", out, "--video", "image")
        assert r.returncode == 0, r.stderr
        runs[name] = r
    assert _tree(s3.download(f"{prefix}/ds", tmp_path / "ds-back")) == _tree(tmp_path / "ds")
    again = s3.cli("export", *bags, "-p", spec_path, "--out", f"{prefix}/ds")
    assert again.returncode == 2 and "s3://outputs/ds already holds a dataset" in again.stderr
    from vla0_data.storage.commit import staging_dir

    assert not staging_dir(f"{prefix}/ds").exists()  # refused before building: nothing left behind
    for out in (tmp_path / "stats.json", f"{prefix}/stats.json"):
        r = s3.cli("stats", *bags, "-p", spec_path, "--out", out)
        assert r.returncode == 0, r.stderr
    back = s3.download(f"{prefix}/stats.json", tmp_path / "stats-back.json")
    assert back.read_bytes() == (tmp_path / "stats.json").read_bytes()


def test_stats_of_recordings_in_s3_are_those_of_their_local_copies(s3, bags, tmp_path):
    import json

    spec_path = tmp_path / "spec.toml"
    ROS_SPEC.save(spec_path)
    uris = [s3.upload(Path(b), f"{s3.bucket('outputs')}/stats-src/{Path(b).name}") for b in bags]
    docs = []
    for srcs, out in ((bags, tmp_path / "here.json"), (uris, tmp_path / "there.json")):
        r = s3.cli("stats", *srcs, "-p", spec_path, "--out", out)
        assert r.returncode == 0, r.stderr
        docs.append(json.loads(out.read_text()))
    assert docs[1].pop("source") == uris and docs[0].pop("source") == bags
    assert docs[0] == docs[1]
