"""Mixtures: the spec's round trip, the sampling math, and the streamed interleave of three
members with different D, H and B (shares, decoding with each member's own stats, splits)."""

from __future__ import annotations

import json
import math
import sys
from collections import Counter

import numpy as np
import pytest

from tests import procs
from tests.conftest import ROOT
from tests.mixture.conftest import MEMBERS
from vla0_data.mixture.sampling import apportion, plan, shares
from vla0_data.mixture.spec import MemberSpec, MixtureSpec
from vla0_data.shards import load_shards, read_manifest


def test_spec_round_trips_through_toml_and_its_schema(tmp_path):
    import tomllib

    spec = MixtureSpec(
        (MemberSpec("a", "/x/a", 2.5, "so100", "so100: ", "val"), MemberSpec("b", "s3://bucket/b")),
        name="m",
        sampling="temperature",
        temperature=2.0,
        seed=3,
        epoch=5000,
    )
    assert MixtureSpec.from_dict(spec.to_dict()) == spec
    assert MixtureSpec.from_dict(tomllib.loads(spec.dumps())) == spec
    (tmp_path / "m.toml").write_text(spec.dumps().replace("/x/a", "rel/a"))
    loaded = MixtureSpec.load(tmp_path / "m.toml")
    assert loaded.members[0].shards == str(tmp_path / "rel/a") and loaded.members[1].shards == "s3://bucket/b"
    with pytest.raises(Exception, match="epoch"):
        MixtureSpec.from_dict(spec.to_dict() | {"epoch": "smallest"})


def test_the_worked_example_of_the_docs():
    """docs/mixtures.md: 1,000, 4,000 and 20,000 rows."""
    rows = [1000, 4000, 20000]
    w = plan("weight", [1, 1, 2], rows, 1.0, "largest")
    assert w.shares == (0.25, 0.25, 0.5) and w.total == 40000
    assert w.counts == (10000, 10000, 20000) and w.repeats == (10.0, 2.5, 1.0)
    s = plan("size", [1, 1, 1], rows, 1.0, "largest")
    assert s.counts == tuple(rows) and s.repeats == (1.0, 1.0, 1.0)
    t = plan("temperature", [1, 1, 1], rows, 2.0, "largest")
    p = np.sqrt(rows) / np.sqrt(rows).sum()
    assert np.allclose(t.shares, p) and t.counts[2] == 20000 and t.repeats[2] == 1.0
    assert t.total == round(20000 / p[2]) and sum(t.counts) == t.total
    fixed = plan("weight", [1, 2, 3], rows, 1.0, 1000)
    assert fixed.counts == (167, 333, 500) and fixed.total == 1000


@pytest.mark.parametrize("total", [1, 7, 100, 12345])
def test_apportion_adds_up_and_stays_within_one_of_exact(total):
    p = shares("weight", [0.1, 0.7, 3.3, 1.9], [1, 1, 1, 1])
    c = apportion(p, total)
    assert c.sum() == total and np.all(np.abs(c - p * total) < 1)


@pytest.fixture(scope="module")
def epoch0(mixture):
    return list(load_shards(mixture, masking=None))


def test_mix_writes_a_manifest_bound_to_each_member(mixture, members):
    from vla0_data.mixture.manifest import read_mixture

    doc = json.loads((mixture / "mixture.json").read_text())
    assert [m["name"] for m in doc["members"]] == list(MEMBERS)
    assert [(m["dims"], m["horizon"], m["bins"]) for m in doc["members"]] == [
        (6, 4, 100),
        (7, 3, 256),
        (14, 2, 1000),
    ]
    mix = read_mixture(mixture)
    assert [m.digest for m in mix.members] == [m["manifest_digest"] for m in doc["members"]]
    assert doc["epoch_rows"] == 1200 and [m["count"] for m in doc["members"]] == [200, 400, 600]


def test_streamed_shares_match_the_weights(epoch0, mixture):
    """Over the whole epoch exactly the plan's counts; over every prefix of 300 rows within four
    binomial standard deviations of the weights."""
    assert len(epoch0) == 1200
    names = [r["member"] for r in epoch0]
    assert Counter(names) == {"arm6": 200, "arm7": 400, "bimanual14": 600}
    for start in range(0, 1200, 300):
        got = Counter(names[start : start + 300])
        for name, p in (("arm6", 1 / 6), ("arm7", 2 / 6), ("bimanual14", 3 / 6)):
            assert abs(got[name] - 300 * p) <= 4 * math.sqrt(300 * p * (1 - p)), (start, got)


def test_every_row_decodes_with_its_own_members_stats(epoch0, members):
    from vla0_data.core.codec import DecodeStatus

    codecs = {n: read_manifest(p).codec() for n, p in members.items()}
    own = {
        n: {(r["episode"], r["frame"]): r for r in load_shards(p, masking=None)} for n, p in members.items()
    }
    for row in epoch0:
        codec, src = codecs[row["member"]], own[row["member"]][(row["episode"], row["frame"])]
        assert row["action_text"] == src["action_text"] and row["actions"] == src["actions"]
        decoded = codec.decode(row["action_text"])
        assert decoded.status == DecodeStatus.OK
        truth = np.asarray(src["actions"])
        assert decoded.actions.shape == truth.shape == (codec.horizon, codec.dims)
        assert (np.abs(decoded.actions - truth) <= codec.bound * (1 + 1e-9) + 1e-12).all()
        prefix = MEMBERS[row["member"]][4]
        assert row["task"] == prefix + src["task"]
        user = [p["text"] for m in row["prompt"] if m["role"] == "user" for p in m["content"] if p["text"]]
        assert user == [prefix + src["task"]]
        assert row["prompt"][0]["content"][0]["text"] == src["prompt"][0]["content"][0]["text"]


def test_each_member_cycles_through_its_rows_evenly(epoch0, members):
    """A member repeating r times an epoch shows each row floor(r) or ceil(r) times."""
    for name, path in members.items():
        n = read_manifest(path).split("train").rows
        seen = Counter((r["episode"], r["frame"]) for r in epoch0 if r["member"] == name)
        assert len(seen) == n and max(seen.values()) - min(seen.values()) <= 1


def test_the_order_is_a_function_of_seed_and_epoch(epoch0, mixture):
    key = [(r["member"], r["episode"], r["frame"]) for r in epoch0]
    again = [(r["member"], r["episode"], r["frame"]) for r in load_shards(mixture, masking=None)]
    assert key == again
    other = [(r["member"], r["episode"], r["frame"]) for r in load_shards(mixture, masking=None, epoch=1)]
    assert other != key and Counter(r[0] for r in other) == Counter(r[0] for r in key)


def _keys(ds):
    return Counter((r["member"], r["episode"], r["frame"]) for r in ds)


@pytest.mark.parametrize(("world", "workers"), [(2, 0), (3, 2), (5, 1), (7, 3)])
def test_rank_and_worker_splits_see_the_epoch_once(epoch0, mixture, world, workers):
    """Ranks (split_dataset_by_node, as Accelerate calls it) and DataLoader workers together read
    the epoch's rows exactly as one reader does: nothing dropped, nothing doubled."""
    from datasets.distributed import split_dataset_by_node
    from torch.utils.data import DataLoader

    cols = ["member", "episode", "frame"]
    total: Counter = Counter()
    for rank in range(world):
        part = split_dataset_by_node(load_shards(mixture, masking=None), rank, world).select_columns(cols)
        loader = DataLoader(part, batch_size=None, num_workers=workers)
        total += _keys(loader)
    assert total == _keys(epoch0)


def test_largest_epoch_shows_the_largest_member_exactly_once(members, tmp_path):
    from tests.mixture.conftest import mixture_toml
    from vla0_data.mixture.manifest import build_mixture

    (tmp_path / "m.toml").write_text(mixture_toml(members, {"arm6": 1, "arm7": 1, "bimanual14": 1}))
    mix = build_mixture(MixtureSpec.load(tmp_path / "m.toml"))
    mix.write(tmp_path / "out")
    largest = max(members, key=lambda n: read_manifest(members[n]).split("train").rows)
    assert mix.plan.repeats[list(members).index(largest)] == 1.0
    for epoch in (0, 1):
        seen = Counter(
            (r["episode"], r["frame"])
            for r in load_shards(tmp_path / "out", masking=None, epoch=epoch)
            if r["member"] == largest
        )
        assert set(seen.values()) == {1} and len(seen) == read_manifest(members[largest]).split("train").rows


def test_two_processes_split_a_mixture_epoch(mixture, epoch0, tmp_path):
    """torchrun, two CPU processes with two workers each, as vla0-data train reads it."""
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29561"]
    cmd += [str(ROOT / "tests/dist_epoch.py"), str(mixture), str(tmp_path), "2"]
    proc = procs.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = [json.loads((tmp_path / f"rank-{k}.json").read_text()) for k in range(2)]
    assert all(seen)
    got = Counter(tuple(r) for r in seen[0] + seen[1])
    assert got == Counter((r["episode"], r["frame"], r["member"]) for r in epoch0)


def test_masking_draws_per_row_epoch_and_keeps_the_clean_text(mixture):
    from vla0_data.core.masking import MaskingConfig

    cfg = MaskingConfig(p_none=0.0, max_fraction=0.4)
    a = list(load_shards(mixture, masking=cfg, seed=1))
    b = list(load_shards(mixture, masking=cfg, seed=1, epoch=1))
    assert sum(len(r["mask_positions"]) for r in a) > 0
    assert all(max(r["mask_positions"], default=0) < len(r["action_text"]) for r in a)
    pos = {(r["member"], r["episode"], r["frame"]): r["mask_positions"] for r in a}
    assert any(pos.get((r["member"], r["episode"], r["frame"])) != r["mask_positions"] for r in b)


def test_inspect_and_preview_a_mixture_folder(mixture, tmp_path):
    from PIL import Image

    from vla0_data.mixture.stream import first_rows

    out = procs.run(
        [sys.executable, "-m", "vla0_data", "inspect", str(mixture), "--json"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["format"] == "mixture" and [m["dims"] for m in doc["members"]] == [6, 7, 14]
    table = procs.run(
        [sys.executable, "-m", "vla0_data", "inspect", str(mixture)], capture_output=True, text=True
    )
    assert table.returncode == 0 and "bimanual14" in table.stdout
    rows = first_rows(mixture, 12)
    assert len({r["member"] for r in rows}) >= 2
    png = tmp_path / "p.png"
    pv = procs.run(
        [sys.executable, "-m", "vla0_data", "preview", str(mixture), "--out", str(png), "--n", "12"],
        capture_output=True,
        text=True,
    )
    assert pv.returncode == 0, pv.stderr
    assert Image.open(png).size[0] >= 56 * 4


def test_a_mixture_streams_each_image_decoded_once(mixture, image_opens):
    """As a shard folder's rows are (datasets alone decodes a list of images twice)."""
    rows = [[np.asarray(im) for im in row["images"]] for row in load_shards(mixture, masking=None)]
    assert rows and all(len(r) == 1 for r in rows)
    assert image_opens[0] == len(rows)


def test_a_member_read_shard_by_shard_gives_the_rows_of_one_held_whole(mixture, epoch0, members, monkeypatch):
    """A member too large to hold (over ``IN_MEMORY``) is read shard by shard, row group by row
    group, one shard open at a time: the same epoch, row for row, as members held whole."""
    from vla0_data.mixture import stream
    from vla0_data.shards.load import shard_paths

    assert any(len(shard_paths(p)) > 1 for p in members.values())  # reads cross shard ends
    stream._cycle.cache_clear()
    monkeypatch.setattr(stream, "IN_MEMORY", 0)
    opened = []
    real = stream._parquet
    monkeypatch.setattr(stream, "_parquet", lambda s: opened.append(s[0]) or real(s))
    try:
        assert list(load_shards(mixture, masking=None)) == epoch0
    finally:
        stream._cycle.cache_clear()
    assert opened and set(opened) <= {f for p in members.values() for f in shard_paths(p)}
