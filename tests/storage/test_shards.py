"""Shards in S3: streamed into training with the manifest's integrity checks, and every command
that reads shards (inspect, preview, validate, train) gives what it gives on the local copy."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests import procs
from tests.storage.recordings import ROS_SPEC, write
from vla0_data.convert.run import convert
from vla0_data.errors import Vla0Error
from vla0_data.shards import load_shards
from vla0_data.shards.load import shard_paths
from vla0_data.storage.blocks import BlockCache
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag


@pytest.fixture(scope="module")
def shards(s3, tmp_path_factory):
    """(local shards folder, its copy's URI)."""
    root = tmp_path_factory.mktemp("shards")
    bags = [
        str(write("ros2-mcap", root)),
        str(write_ros1_bag(root / "b.bag", SynthConfig(duration_s=1.0, image_size=(96, 72), seed=3))),
    ]
    local = Path(convert(bags, ROS_SPEC.with_overrides(val_fraction=0.5), root / "out", workers=1).out_dir)
    return local, s3.upload(local, f"{s3.bucket('shards')}/out")


@pytest.mark.parametrize("streaming", [True, False])
def test_load_shards_over_s3_gives_the_rows_of_the_local_copy(shards, streaming):
    local, uri = shards
    for split in ("train", "val"):
        here = list(load_shards(local, split, streaming=streaming, seed=3))
        there = list(load_shards(uri, split, streaming=streaming, seed=3))
        assert len(there) == len(here) > 0
        assert there == here
    if streaming:
        assert load_shards(uri, masking=None).num_shards == len(shard_paths(local))


def test_the_manifest_checks_hold_over_s3(s3, shards, tmp_path):
    local, _ = shards
    bad = f"{s3.bucket('shards')}/tampered"
    s3.upload(local, bad)
    first = sorted((local / "data").glob("train-*.parquet"))[0]
    damaged = tmp_path / first.name
    data = bytearray(first.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, footer intact: only the sha256 tells
    damaged.write_bytes(bytes(data))
    s3.upload(damaged, f"{bad}/data/{first.name}")
    with pytest.raises(Vla0Error, match=rf"s3://shards/tampered/data/{first.name}: sha256 does not match"):
        load_shards(bad)
    m = json.loads((local / "manifest.json").read_text())
    m["stats"]["max"][0] += 1.0
    edited = tmp_path / "manifest.json"
    edited.write_text(json.dumps(m))
    s3.upload(edited, f"{bad}/manifest.json")
    with pytest.raises(Vla0Error, match=r"s3://shards/tampered/manifest.json: 'stats' do not match"):
        load_shards(bad)
    s3.fs.delete_file("shards/tampered/manifest.json")
    with pytest.raises(Vla0Error, match=r"s3://shards/tampered: conversion not finished|no manifest.json"):
        load_shards(bad)


def test_inspect_preview_and_validate_read_shards_in_s3(s3, shards, tmp_path):
    local, uri = shards
    here, there = (s3.cli("inspect", p, "--json") for p in (local, uri))
    assert here.returncode == there.returncode == 0, there.stderr
    a, b = json.loads(here.stdout), json.loads(there.stdout)
    assert b.pop("path") == uri and a.pop("path") == str(local)
    assert a == b
    for name, src in (("here", local), ("there", uri)):
        r = s3.cli("preview", src, "--out", tmp_path / f"{name}.png", "--n", "4")
        assert r.returncode == 0, r.stderr
    assert (tmp_path / "here.png").read_bytes() == (tmp_path / "there.png").read_bytes()
    # the two-episode fixture's val split lies outside the train stats: validate fails the same way
    codes = [
        s3.cli("validate", src, "--report", tmp_path / f"{n}.json")
        for n, src in (("here", local), ("there", uri))
    ]
    assert codes[0].returncode == codes[1].returncode == 1 and codes[0].stderr == codes[1].stderr
    ra, rb = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("here", "there"))
    ra.pop("source", None), rb.pop("source", None)
    assert ra == rb


def test_train_streams_shards_from_s3(s3, shards, tmp_path):
    from vla0_data.models.families import FAMILIES
    from vla0_data.models.qwen import load_tokenizer

    _, uri = shards
    family = next(iter(FAMILIES.values()))
    model = tmp_path / "tiny"
    family.tiny_model().save_pretrained(model)
    load_tokenizer(family=family).save_pretrained(model)
    r = s3.cli(
        "train",
        uri,
        "--output",
        tmp_path / "run",
        "--model",
        model,
        "--max-steps",
        "2",
        "--batch-size",
        "2",
    )
    assert r.returncode == 0, r.stderr[-3000:]
    kept = json.loads((tmp_path / "run" / "vla0_manifest.json").read_text())
    assert kept == json.loads((shards[0] / "manifest.json").read_text())


def test_shards_rewritten_under_the_same_uri_are_never_read_from_a_stale_cache(s3, tmp_path):
    """``datasets`` caches a map-style dataset by its generator's arguments: the shards' hashes
    are among them, so another conversion published under the same URI reads as itself."""
    bag = str(write("ros2-mcap", tmp_path))
    uri = f"{s3.bucket('shards')}/rewritten"
    for task in ("stack the cups", "open the drawer"):
        local = convert(
            [bag], ROS_SPEC.with_overrides(task=task, val_fraction=0.0), tmp_path / task, workers=1
        )
        s3.upload(Path(local.out_dir), uri)
        rows = list(load_shards(uri, streaming=False, masking=None))
        assert rows and {r["task"] for r in rows} == {task}


def test_a_missing_or_foreign_shard_in_s3_is_refused_by_name(s3, shards, tmp_path):
    local, _ = shards
    first, second = sorted((local / "data").glob("train-*.parquet"))[:2]
    gone = s3.upload(local, f"{s3.bucket('shards')}/gone")
    s3.fs.delete_file(f"shards/gone/data/{first.name}")
    for verify in (True, False):
        with pytest.raises(
            Vla0Error, match=rf"s3://shards/gone/data/{first.name}: shard listed in the manifest is missing"
        ):
            load_shards(gone, verify=verify)
    # another shard of the same conversion under this one's name: its hash, then its rows tell
    swapped = s3.upload(local, f"{s3.bucket('shards')}/swapped")
    s3.upload(second, f"s3://shards/swapped/data/{first.name}")
    with pytest.raises(Vla0Error, match=rf"s3://shards/swapped/data/{first.name}: sha256 does not match"):
        load_shards(swapped)


def test_the_stream_reads_the_bytes_that_were_verified(s3, shards, monkeypatch):
    """A shard replaced after the checks (a valid shard of the same conversion) is not what the
    stream reads: the verified bytes are kept for it. Without keeping, it reads the store."""
    from vla0_data.shards import remote

    local, _ = shards
    first, second = sorted((local / "data").glob("train-*.parquet"))[:2]
    expected = [r["frame"] for r in load_shards(local, masking=None)]
    for keep, bucket in ((remote.KEEP, "kept"), (0, "refetched")):
        monkeypatch.setattr(remote, "_KEPT", BlockCache(keep))
        uri = s3.upload(local, f"{s3.bucket('shards')}/{bucket}")
        ds = load_shards(uri, masking=None)  # verified here
        assert len(remote._KEPT) == (len(shard_paths(local)) if keep else 0)
        s3.upload(second, f"s3://shards/{bucket}/data/{first.name}")
        frames = [r["frame"] for r in ds]
        assert (frames == expected) is bool(keep)


def test_large_shards_are_hashed_as_they_stream_and_read_in_ranges(s3, shards, tmp_path, monkeypatch):
    """Shards above the size fetched whole (256 MB by default in a real conversion) are never
    held in memory whole: hashed in blocks, then read in ranged requests; the checks hold."""
    from vla0_data.shards import remote
    from vla0_data.storage import rpath

    monkeypatch.setattr(remote, "WHOLE", 1000)
    monkeypatch.setattr(rpath, "WHOLE", 1000)
    remote.forget_kept()
    local, uri = shards
    assert list(load_shards(uri, seed=3)) == list(load_shards(local, seed=3))
    assert not remote._KEPT  # nothing held whole
    first = sorted((local / "data").glob("train-*.parquet"))[0]
    data = bytearray(first.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (tmp_path / first.name).write_bytes(bytes(data))
    bad = s3.upload(local, f"{s3.bucket('shards')}/large-tampered")
    s3.upload(tmp_path / first.name, f"{bad}/data/{first.name}")
    with pytest.raises(Vla0Error, match=rf"{bad}/data/{first.name}: sha256 does not match"):
        load_shards(bad)


def test_commands_on_s3_import_on_their_main_thread_only(s3, shards, tmp_path):
    """Threads waiting on the store (fetches, PUTs behind, the lease) import nothing: beside the
    main thread's imports they could find a package half-initialised (tests/runner/test_threads)."""
    _, uri = shards
    local = write("ros2-mcap", tmp_path)
    bag = s3.upload(local, f"{s3.bucket('threads')}/in/bag")
    again = s3.upload(local, f"{s3.bucket('threads')}/in/bag-again")  # two sources, read at once
    spec = tmp_path / "spec.toml"
    ROS_SPEC.save(spec)
    for args in (
        ["inspect", uri],
        ["preview", uri, "--out", tmp_path / "p.png", "--n", "4"],
        ["convert", bag, again, "-p", spec, "--out", f"{s3.bucket('threads')}/out", "--workers", "2"],
    ):
        assert procs.imported_off_the_main_thread(args, env=s3.env()) == "", args


def test_a_mixture_streams_a_member_in_s3_as_it_streams_it_from_disk(s3, shards, tmp_path):
    """Members are read through the storage layer, as a shard folder is: the same rows, in the
    same interleave, whether a member lies in the bucket or on disk."""
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MixtureSpec

    local, uri = shards

    def mixture(first: str, name: str) -> Path:
        members = "".join(
            f'\n[[members]]\nname = "{m}"\nshards = "{where}"\nweight = 1\n'
            for m, where in (("a", first), ("b", local))
        )
        (tmp_path / f"{name}.toml").write_text(f'name = "{name}"\nseed = 3\nepoch = 40\n{members}')
        build_mixture(MixtureSpec.load(tmp_path / f"{name}.toml")).write(tmp_path / name)
        return tmp_path / name

    here = list(load_shards(mixture(str(local), "disk"), seed=1))
    there = list(load_shards(mixture(uri, "bucket"), seed=1))
    assert len(there) == len(here) == 40 and {r["member"] for r in there} == {"a", "b"}
    assert there == here
    png = tmp_path / "preview.png"
    done = s3.cli("preview", tmp_path / "bucket", "--out", png)
    assert done.returncode == 0, done.stderr
    assert png.stat().st_size > 0


def test_streaming_a_verified_split_gets_each_shard_once(s3, shards, s3_requests, monkeypatch):
    """Verifying fetches each shard whole; the stream, its features (the first shard's footer)
    included, reads the bytes verified, with no request of its own."""
    from vla0_data.shards import remote

    local, _ = shards
    monkeypatch.setattr(remote, "_KEPT", BlockCache(remote.KEEP))
    uri = s3.upload(local, f"{s3.bucket('shards')}/once")
    s3_requests.clear()
    frames = [r["frame"] for r in load_shards(uri, masking=None)]
    assert frames == [r["frame"] for r in load_shards(local, masking=None)]
    gets = [key for method, key in s3_requests if method == "GET" and key.endswith(".parquet")]
    assert gets and sorted(gets) == sorted(set(gets)), sorted(gets)
    assert len(gets) == len(shard_paths(local))
