"""Bad mixtures: one line naming the member and the field, exit 2, nothing written."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

from tests import procs
from tests.mixture.conftest import convert_member, mixture_toml


def _mix(tmp_path, toml: str):
    (tmp_path / "m.toml").write_text(toml)
    out = tmp_path / "out"
    proc = procs.run(
        [sys.executable, "-m", "vla0_data", "mix", str(tmp_path / "m.toml"), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    return proc, out


def _refused(proc, out, *words):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists()


@pytest.fixture
def two(members):
    return {k: members[k] for k in ("arm6", "arm7")}


@pytest.mark.parametrize(
    ("weight", "shown"), [("0", "0"), ("-1.5", "-1.5"), ("nan", "nan"), ("inf", "inf"), ('"x"', "'x'")]
)
def test_a_weight_not_above_zero_or_not_a_number(tmp_path, two, weight, shown):
    toml = mixture_toml(two, {"arm6": 1, "arm7": 1}).replace("weight = 1\n", f"weight = {weight}\n", 1)
    _refused(*_mix(tmp_path, toml), "member 'arm6'", "'weight'", shown)


def test_two_members_with_one_name(tmp_path, two):
    toml = mixture_toml(two, {"arm6": 1, "arm7": 1}).replace('name = "arm7"', 'name = "arm6"')
    _refused(*_mix(tmp_path, toml), "member 'arm6'", "'name'", "unique")


def test_a_misspelt_name_is_named_beside_the_missing_one(tmp_path, two):
    toml = mixture_toml(two, {"arm6": 1, "arm7": 1}).replace('name = "arm7"', 'nmae = "arm7"')
    _refused(
        *_mix(tmp_path, toml), "member 1: field 'name' is missing or empty", "'nmae': no field of a member"
    )


def test_a_mixture_is_never_written_into_a_folder_that_holds_something_else(tmp_path, two):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    proc, out = _mix(tmp_path, mixture_toml(two, {"arm6": 1, "arm7": 1}))
    assert proc.returncode == 2 and "out is not empty and holds no mixture" in proc.stderr, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_an_empty_mixture(tmp_path):
    _refused(*_mix(tmp_path, 'name = "none"\nmembers = []\n'), "'members'", "no members")
    _refused(*_mix(tmp_path, 'name = "none"\n'), "'members'", "no members")


def test_a_member_that_does_not_exist(tmp_path, two):
    toml = mixture_toml(two | {"ghost": tmp_path / "nowhere"}, {"arm6": 1, "arm7": 1, "ghost": 1})
    _refused(*_mix(tmp_path, toml), "member 'ghost'", "'shards'", "does not exist")


def test_a_member_that_is_not_a_conversion(tmp_path, two):
    (tmp_path / "empty").mkdir()
    toml = mixture_toml(two | {"empty": tmp_path / "empty"}, {"arm6": 1, "arm7": 1, "empty": 1})
    _refused(*_mix(tmp_path, toml), "member 'empty'", "'shards'", "no manifest.json")


def test_a_member_whose_manifest_fails_its_integrity_check(tmp_path, two):
    bad = tmp_path / "edited"
    shutil.copytree(two["arm7"], bad)
    doc = json.loads((bad / "manifest.json").read_text())
    doc["stats"]["max"][0] += 1.0  # as if someone edited the stats by hand
    (bad / "manifest.json").write_text(json.dumps(doc))
    toml = mixture_toml({"arm6": two["arm6"], "edited": bad}, {"arm6": 1, "edited": 1})
    _refused(*_mix(tmp_path, toml), "member 'edited'", "'shards'", "'stats' do not match")


def test_a_member_whose_shard_was_changed(tmp_path, two):
    bad = tmp_path / "changed"
    shutil.copytree(two["arm7"], bad)
    shard = sorted(bad.glob("**/*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    toml = mixture_toml({"arm6": two["arm6"], "changed": bad}, {"arm6": 1, "changed": 1})
    _refused(*_mix(tmp_path, toml), "member 'changed'", "'shards'")


def test_a_split_the_member_does_not_have(tmp_path, two):
    toml = mixture_toml(two, {"arm6": 1, "arm7": 1}).replace("weight = 1\n", 'weight = 1\nsplit = "val"\n', 1)
    _refused(*_mix(tmp_path, toml), "member 'arm6'", "no split 'val'")


def test_incompatible_image_layouts_name_the_remedy(tmp_path, two):
    big = convert_member(tmp_path, "big", 6, 2, 100, 10.0, size=84)
    toml = mixture_toml(two | {"big": big}, {"arm6": 1, "arm7": 1, "big": 1})
    _refused(*_mix(tmp_path, toml), "member 'big'", "'image'", "84x84", "re-convert", "--image-size 56x56")


def test_a_member_changed_after_mix_is_refused_by_name(tmp_path, members):
    from vla0_data import Vla0Error
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MixtureSpec
    from vla0_data.shards import load_shards

    copy = tmp_path / "arm6"
    shutil.copytree(members["arm6"], copy)
    (tmp_path / "m.toml").write_text(
        mixture_toml({"arm6": copy, "arm7": members["arm7"]}, {"arm6": 1, "arm7": 1})
    )
    build_mixture(MixtureSpec.load(tmp_path / "m.toml")).write(tmp_path / "out")
    assert sum(1 for _ in load_shards(tmp_path / "out", masking=None)) > 0
    # the member converted again with other settings, in place
    shutil.rmtree(copy)
    convert_member(tmp_path, "arm6", 6, 3, 100, 10.0)
    with pytest.raises(Vla0Error, match=r"member 'arm6': its shards .* changed since vla0-data mix"):
        load_shards(tmp_path / "out", masking=None)
    proc = procs.run(
        [sys.executable, "-m", "vla0_data", "inspect", str(tmp_path / "out")], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "member 'arm6'" in proc.stderr
