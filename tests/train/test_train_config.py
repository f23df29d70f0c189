"""The train settings users change: the example configs, flags over the file, bad values refused."""

from __future__ import annotations

import sys

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import SchemaError, Vla0Error
from vla0_data.train.recipe import TrainConfig

EXAMPLES = sorted((ROOT / "examples/train").glob("*.toml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_configs_load_and_keep_the_batch_consistent(path):
    cfg = TrainConfig.load(path)
    assert cfg.effective_batch_size % cfg.per_device_batch_size == 0
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg  # round-trips through the schema


def test_the_examples_are_a_cpu_smoke_run_and_the_paper_on_8_gpus():
    smoke, gpus = (TrainConfig.load(ROOT / "examples/train" / n) for n in ("cpu-smoke.toml", "8xgpu.toml"))
    assert smoke.max_steps and not smoke.bf16 and smoke.dataloader_workers == 0
    paper = TrainConfig()
    assert gpus.effective_batch_size == paper.effective_batch_size == 192
    assert gpus.learning_rate == paper.learning_rate and gpus.max_steps == 0 and gpus.bf16


def test_flags_override_the_file_and_are_checked_like_it():
    base = TrainConfig.load(ROOT / "examples/train/cpu-smoke.toml")
    cfg = base.with_overrides(learning_rate=1e-4, effective_batch_size=8, save_steps=None)
    assert (cfg.learning_rate, cfg.effective_batch_size, cfg.save_steps) == (1e-4, 8, base.save_steps)
    assert cfg.masking == base.masking and cfg.per_device_batch_size == base.per_device_batch_size
    with pytest.raises(SchemaError, match="learning_rate"):
        base.with_overrides(learning_rate=0.0)
    with pytest.raises(SchemaError, match="per_device_batch_size"):
        base.with_overrides(per_device_batch_size=0)
    with pytest.raises(Vla0Error, match="unknown train setting"):
        base.with_overrides(learning_rte=1e-4)


def test_a_bad_flag_is_one_line_before_any_model_loads(tmp_path):
    r = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "train",
            tmp_path,
            "--output",
            tmp_path / "run",
            "--epochs",
            "-2",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "train flags: field 'epochs'" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists()
