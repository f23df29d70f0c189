"""validate on a mixture: a report per member, each in its own units and stats."""

from __future__ import annotations

import json

import numpy as np

from tests.mixture.conftest import cli
from vla0_data.shards import read_manifest


def test_validate_reports_each_member_with_its_own_stats(mixture, members, tmp_path):
    proc = cli("validate", mixture, "--report", tmp_path / "r.json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((tmp_path / "r.json").read_text())
    assert [m["name"] for m in rep["members"]] == list(members) and rep["passed"]
    for m in rep["members"]:
        man = read_manifest(members[m["name"]])
        assert list(m["codec"]["max_abs_error"]) == list(man.action.names)
        assert np.allclose(list(m["codec"]["quantisation_bound"].values()), man.codec().bound)
        assert m["codec"]["pass"] and (m["dims"], m["horizon"], m["bins"]) == (
            man.action.dims,
            man.action.horizon,
            man.action.bins,
        )
    by = {m["name"]: m for m in rep["members"]}
    # the embedded arm takes six joints: the 6-D member is replayed, the others say why not
    assert by["arm6"]["simulation"]["rows"][0]["pass"] and "simulation_skipped" not in by["arm6"]
    assert "simulation" not in by["arm7"] and by["arm7"]["simulation_skipped"]
    assert "simulation" not in by["bimanual14"] and by["bimanual14"]["simulation_skipped"]
    assert "arm7: no simulation" in proc.stdout


def test_validate_a_mixture_run_predicts_each_member_with_its_own_stats(mixture, members, run):
    from vla0_data.validate.mixture import validate_mixture

    rep = validate_mixture(mixture, episodes=None, policy_dir=run, max_undecoded_share=1.0)
    for m in rep["members"]:
        man = read_manifest(members[m["name"]])
        assert sum(m["predicted"]["statuses"].values()) == m["frames"] == man.split("train").rows
        assert list(m["predicted"]["max_abs_error"]) == list(man.action.names)
    assert "predicted" in rep["members"][0]["simulation"]


def test_flags_for_one_folder_are_refused_on_a_mixture(mixture):
    proc = cli("validate", mixture, "--bins-sweep", "100,200")
    assert proc.returncode == 2 and "--bins-sweep" in proc.stderr and "member by member" in proc.stderr


def test_the_thresholds_given_apply_to_every_member(mixture, tmp_path):
    """--max-ee-error-mm reaches each member's replay: a bound no replay meets fails the one that
    is replayed, naming the bound, where the default passes it."""
    proc = cli("validate", mixture, "--max-ee-error-mm", "1e-9", "--report", tmp_path / "r.json")
    assert proc.returncode == 1, proc.stderr[-3000:]
    rep = json.loads((tmp_path / "r.json").read_text())
    by = {m["name"]: m for m in rep["members"]}
    assert not by["arm6"]["passed"] and by["arm6"]["simulation"]["rows"][0]["threshold_mm"] == 1e-9
    assert any(f.startswith("member 'arm6': ") for f in rep["failures"])
