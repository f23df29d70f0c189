"""A trained-policy folder (here: an untrained tiny Qwen2.5-VL with the sample's manifest) as the
model behind `validate --policy` and as the jump-start teacher: the plumbing, not the skill."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert

SPEC = PipelineSpec.load(ROOT / "pipelines" / "so100_ros2.toml").with_overrides(
    fps=5.0, horizon=2, bins=100, image_width=56, image_height=56
)


@pytest.fixture(scope="module")
def policy_and_shards(tmp_path_factory):
    from vla0_data.models.qwen import load_tokenizer, tiny_qwen25_vl

    root = tmp_path_factory.mktemp("policy")
    shards = convert([str(ROOT / "examples/data/sim/ros2/episode_0")], SPEC, root / "shards").out_dir
    run = root / "run"
    tiny_qwen25_vl().save_pretrained(run)
    load_tokenizer().save_pretrained(run)
    shutil.copyfile(shards / "manifest.json", run / "vla0_manifest.json")  # as `vla0-data train` does
    return run, shards


def test_validate_replays_what_a_policy_predicts(policy_and_shards, tmp_path):
    run, shards = policy_and_shards
    r = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "validate",
            shards,
            "--policy",
            run,
            "--report",
            tmp_path / "r.json",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    rep = json.loads((tmp_path / "r.json").read_text())
    # Every frame was predicted and decoded; an untrained model's strings are counted by status.
    assert sum(rep["predicted"]["statuses"].values()) == rep["frames"] > 20
    assert rep["predicted"]["ee_max_mm"] > 0
    # an untrained model's output never passes: its error or its undecoded strings fail it
    assert not rep["predicted"]["pass"] and not rep["passed"]
    assert r.returncode == 1, r.stderr
    assert "validation failed: predictions:" in r.stderr


@pytest.mark.parametrize(("other", "said"), [({"horizon": 4}, "H=4, D=6"), ({"fps": 4.0}, "its stats")])
def test_validate_refuses_a_policy_whose_text_the_shards_would_decode_otherwise(
    policy_and_shards, tmp_path, other, said
):
    """validate decodes the policy's text with the shards' stats: shards of another H, D or
    stats are refused before the weights load, naming the policy."""
    run, _ = policy_and_shards
    shards = convert(
        [str(ROOT / "examples/data/sim/ros2/episode_0")], SPEC.with_overrides(**other), tmp_path / "s"
    ).out_dir
    r = _cli("validate", shards, "--policy", run)
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith(f"vla0-data: error: {shards}: ") and said in line and str(run) in line, line


def _cli(*args):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)], capture_output=True, text=True, cwd=ROOT
    )


def test_predict_writes_the_records_validate_reads(policy_and_shards, tmp_path):
    from vla0_data.io.schemas import validate as check_schema
    from vla0_data.validate.inputs import from_shards

    run, shards = policy_and_shards
    frames = len(from_shards(shards, episodes=[0]).episodes[0].actions)
    preds, report = tmp_path / "new" / "p.jsonl", tmp_path / "r.json"  # a folder not made yet
    r = _cli("predict", run, "--shards", shards, "--episodes", "0", "--out", preds, "--report", report)
    assert r.returncode == 0, r.stderr
    records = [json.loads(line) for line in preds.read_text().splitlines()]
    assert [x["frame"] for x in records] == sorted(x["frame"] for x in records) and len(records) == frames
    for x in records:
        check_schema(x, "predictions", "a record")
        assert np.asarray(x["actions"]).shape == (2, 6)  # H x D, physical units
    rep = json.loads(report.read_text())
    check_schema(rep, "predict_report", "the report")
    assert rep["rows"] == frames and rep["episodes"] == [0] and rep["predictions"] == str(preds)
    assert sum(rep["statuses"].values()) == frames
    # validate replays exactly those strings: the same statuses, counted the same way
    lax = (
        "--max-predicted-ee-error-mm",
        "1e9",
        "--max-undecoded-share",
        "1",
        "--report",
        tmp_path / "v.json",
    )
    v = _cli("validate", shards, "--episodes", "0", "--predictions", preds, *lax)
    assert v.returncode == 0, v.stderr
    assert json.loads((tmp_path / "v.json").read_text())["predicted"]["statuses"] == rep["statuses"]
    # a record that lost its text is named by file and line
    lines = preds.read_text().splitlines()
    broken = json.loads(lines[3])
    del broken["text"]
    lines[3] = json.dumps(broken)
    (tmp_path / "bad.jsonl").write_text("\n".join(lines))
    bad = _cli("validate", shards, "--episodes", "0", "--predictions", tmp_path / "bad.jsonl")
    assert bad.returncode == 2 and f"{tmp_path / 'bad.jsonl'}:4" in bad.stderr and "text" in bad.stderr


def test_policy_teacher_drives_the_guided_run(policy_and_shards):
    from vla0_data.jumpstart.env import ReachEnv
    from vla0_data.jumpstart.experiment import JumpstartConfig, run_one
    from vla0_data.jumpstart.teachers import PolicyTeacher

    run, _ = policy_and_shards
    teacher = PolicyTeacher(run)
    env = ReachEnv(image_size=56)
    env.reset(seed=0)
    chunk = teacher(env.teacher_observation())
    assert chunk.shape == (2, 6) and np.isfinite(chunk).all()
    cfg = JumpstartConfig(steps=2 * 32, n_envs=2, n_steps=32, batch_size=32, n_epochs=1, image=True)
    out = run_one(cfg, 0, teacher)
    assert 0 < out["teacher_queries"] <= 0.2 * 64
    assert out["directional"][0]["coef"] > 0


def test_a_run_folder_without_whole_weights_is_refused_in_one_line(policy_and_shards, tmp_path):
    """A run still training (its manifest, no weights yet), damaged weights, and a --model that
    is no model: each one line naming the folder, exit 2, not an internal error."""
    run, shards = policy_and_shards
    training = tmp_path / "training"
    training.mkdir()
    shutil.copyfile(run / "vla0_manifest.json", training / "vla0_manifest.json")
    cut = shutil.copytree(run, tmp_path / "cut")
    with open(cut / "model.safetensors", "r+b") as f:
        f.truncate(1000)
    for folder, said in ((training, "no model weights"), (cut, "cannot load its model")):
        r = _cli("predict", folder, "--shards", shards, "--n", "1")
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().splitlines()[-1].startswith(f"vla0-data: error: {folder}: {said}"), r.stderr
    r = _cli("train", shards, "--output", tmp_path / "t", "--model", shards, "--max-steps", "1")
    assert r.returncode == 2 and "cannot load model" in r.stderr.strip().splitlines()[-1], r.stderr


def test_a_model_folder_without_a_tokenizer_is_named_as_such(policy_and_shards, tmp_path):
    """transformers builds the tokenizer class the config names with no vocabulary at all: the
    folder is named for what it lacks, for train and for a policy alike, not by the symptom."""
    run, shards = policy_and_shards
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("config.json", "model.safetensors", "vla0_manifest.json"):
        shutil.copyfile(run / name, bare / name)
    said = f"vla0-data: error: {bare} holds no tokenizer (none of tokenizer.json"
    r = _cli("train", shards, "--output", tmp_path / "t", "--model", bare, "--max-steps", "1")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith(said), r.stderr
    r = _cli("predict", bare, "--shards", shards, "--n", "1")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith(said), r.stderr
