"""The README's Python blocks marked "runs as written" run, unchanged but for a local model."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.jobs.convert import convert

MARK = "<!-- runs as written: tests/test_readme.py -->"


def blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    found = re.findall(re.escape(MARK) + r"\s*```python\n(.*?)```", text, flags=re.S)
    assert found, f"no block in README.md follows {MARK!r}"
    return found


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    from vla0_data.models.qwen import load_tokenizer, tiny_qwen25_vl

    root = tmp_path_factory.mktemp("readme")
    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(
        fps=5.0, horizon=2, bins=100, image_width=56, image_height=56
    )
    convert([str(ROOT / "examples/data/sim/ros2/episode_0")], spec, root / "shards")
    tiny_qwen25_vl().save_pretrained(root / "tiny")
    load_tokenizer().save_pretrained(root / "tiny")
    return root


@pytest.mark.parametrize("k", range(len(blocks())))
def test_readme_block_runs_as_written(workdir, k, monkeypatch):
    code = blocks()[k]
    assert '"Qwen/Qwen2.5-VL-3B-Instruct"' in code and '"shards/"' in code
    monkeypatch.chdir(workdir)
    scope: dict = {}
    exec(
        compile(
            code.replace('"Qwen/Qwen2.5-VL-3B-Instruct"', repr(str(workdir / "tiny"))), "README.md", "exec"
        ),
        scope,
    )
    state = scope["trainer"].state
    losses = [h["train_loss"] for h in state.log_history if "train_loss" in h]
    assert state.global_step == 10 and len(losses) == 1 and 0 < losses[0] < float("inf")
    assert (workdir / "runs/plain").is_dir()


def test_without_the_shard_settings_the_collator_names_the_missing_one(workdir):
    from vla0_data.data import load_shards
    from vla0_data.models.qwen import build_processor, load_tokenizer
    from vla0_data.train.arguments import shard_training_arguments
    from vla0_data.train.collator import Vla0Collator

    row = next(iter(load_shards(workdir / "shards", masking=None)))
    stripped = {k: v for k, v in row.items() if k in ("input_ids", "labels", "images")}
    collator = Vla0Collator(build_processor(load_tokenizer(workdir / "tiny")))
    with pytest.raises(Vla0Error, match="remove_unused_columns=False") as e:
        collator([stripped])
    assert "'prompt'" in str(e.value) and "\n" not in str(e.value)
    args = shard_training_arguments(workdir / "args")
    assert args.remove_unused_columns is False and args.accelerator_config.dispatch_batches is False
    with pytest.raises(Vla0Error, match="remove_unused_columns=True"):
        shard_training_arguments(workdir / "args", remove_unused_columns=True)
    with pytest.raises(Vla0Error, match="dispatch_batches"):
        shard_training_arguments(workdir / "args", accelerator_config={"dispatch_batches": True})
