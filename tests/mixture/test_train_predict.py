"""A tiny model trained on a three-member mixture, then predictions for two members, each
decoded with its own member's stats."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("transformers")

from tests.mixture.conftest import cli
from vla0_data import Vla0Error
from vla0_data.shards import read_manifest


def test_the_run_keeps_every_members_manifest(run, members):
    doc = json.loads((run / "vla0_mixture.json").read_text())
    assert [m["name"] for m in doc["members"]] == list(members)
    for name, path in members.items():
        kept = json.loads((run / "vla0_members" / f"{name}.json").read_text())
        assert kept["stats"] == json.loads((path / "manifest.json").read_text())["stats"]
    assert not (run / "vla0_manifest.json").exists()
    state = (
        json.loads(next(run.glob("checkpoint-*/trainer_state.json")).read_text())
        if list(run.glob("checkpoint-*"))
        else None
    )
    assert state is None or state["global_step"] == 2


@pytest.mark.parametrize(
    ("flag", "value", "member"), [("--member", "arm7", "arm7"), ("--robot", "bimanual14", "bimanual14")]
)
def test_predict_decodes_each_member_with_its_own_stats(run, mixture, members, tmp_path, flag, value, member):
    from vla0_data.core.codec import DecodeStatus

    proc = cli(
        "predict",
        run,
        "--shards",
        mixture,
        flag,
        value,
        "--n",
        3,
        "--out",
        tmp_path / "p.jsonl",
        "--report",
        tmp_path / "r.json",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = read_manifest(members[member])
    codec = m.codec()
    report = json.loads((tmp_path / "r.json").read_text())
    assert list(report["quantisation_bound"]) == list(m.action.names)
    assert np.allclose(list(report["quantisation_bound"].values()), codec.bound)
    for rec in map(json.loads, (tmp_path / "p.jsonl").read_text().splitlines()):
        assert np.asarray(rec["actions"]).shape == (m.action.horizon, m.action.dims)
        decoded = codec.decode(rec["text"])
        if decoded.status == DecodeStatus.OK:
            assert np.allclose(decoded.actions, rec["actions"])


def test_the_policy_refuses_an_unknown_robot_or_no_choice(run, members):
    from vla0_data.train.policy import Vla0Policy

    policy = Vla0Policy.from_pretrained(run, device="cpu")
    with pytest.raises(Vla0Error, match="unknown robot 'ur5'"):
        policy.head(robot="ur5")
    with pytest.raises(Vla0Error, match="unknown member 'ur5'"):
        policy.head(member="ur5")
    with pytest.raises(Vla0Error, match="trained on a mixture"):
        _ = policy.codec
    img = np.zeros((56, 56, 3), np.uint8)
    a = policy.predict({"front": img}, "pick", member="arm6")
    b = policy.predict({"front": img}, "pick", robot="bimanual14")
    assert a.actions.shape == (4, 6) and b.actions.shape == (2, 14)
    from vla0_data.train.predict import resolve_member

    with pytest.raises(Vla0Error, match="unknown robot 'ur5'"):
        resolve_member(policy, members["arm6"], robot="ur5")
    with pytest.raises(Vla0Error, match="not member 'arm7'"):
        resolve_member(policy, members["arm6"], member="arm7")
    # a member's own folder is matched to its member by binding when nothing says which
    assert resolve_member(policy, members["arm6"]) == ("arm6", str(members["arm6"]))


def test_a_policy_of_one_shard_set_is_refused_a_mixture_by_name(mixture, members, tmp_path):
    """predict of a one-shard-set policy on a mixture folder says so (it said the mixture had no
    manifest.json, as if it were no conversion)."""
    import shutil

    from tests.mixture.conftest import cli
    from vla0_data.models.qwen import load_tokenizer, tiny_qwen25_vl

    single = tmp_path / "single"
    tiny_qwen25_vl().save_pretrained(single)
    load_tokenizer().save_pretrained(single)
    shutil.copyfile(members["arm6"] / "manifest.json", single / "vla0_manifest.json")
    proc = cli("predict", single, "--shards", mixture, "--n", "1")
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert f"{mixture} is a mixture" in line and "one of its members" in line, line


def test_a_mixture_run_is_resumed_only_on_its_own_mixture(run, mixture, members, tmp_path):
    """The run's mixture is recorded when it starts: resuming it on another mixture (here two of
    its three members), or on one shard set, is refused before the model loads; resuming it on
    its own mixture is not."""
    import shutil

    from tests.mixture.conftest import cli, mixture_toml
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MixtureSpec

    toml = tmp_path / "two.toml"
    two = {k: members[k] for k in ("arm6", "arm7")}
    toml.write_text(mixture_toml(two, {"arm6": 1, "arm7": 1}, name="two", seed=7, epoch=60))
    build_mixture(MixtureSpec.load(toml)).write(tmp_path / "two")
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    config = run.parent / "train.toml"
    for shards, said in (
        (tmp_path / "two", "is a run trained on another mixture than"),
        (members["arm6"], "is a run trained on a mixture, and"),
    ):
        proc = cli("train", "--shards", shards, "--output", copy, "--config", config, "--max-steps", 2)
        assert proc.returncode == 2, proc.stderr[-2000:]
        line = proc.stderr.strip().splitlines()[-1]
        assert said in line and "give a new --output" in line, line
    proc = cli("train", "--shards", mixture, "--output", copy, "--config", config, "--max-steps", 2)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "nothing is left to train" in proc.stderr or not list(run.glob("checkpoint-*"))
