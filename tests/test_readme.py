"""The shell and Python blocks of README.md and docs/*.md marked "runs as written" run, unchanged
but for a local model in place of the hub id, offline, in a folder laid out like a checkout."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert

MARK = "<!-- runs as written: tests/test_readme.py -->"


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def blocks(language: str = "python") -> list[tuple[str, str]]:
    """(document, code) of every ``language`` block that follows the mark, in document order."""
    found = [
        (doc.relative_to(ROOT).as_posix(), code)
        for doc in documents()
        for code in re.findall(re.escape(MARK) + rf"\s*```{language}\n(.*?)```", doc.read_text(), flags=re.S)
    ]
    assert found, f"no {language} block in README.md or docs/*.md follows {MARK!r}"
    return found


def _ids(language: str) -> list[str]:
    return [f"{doc}-{k}" for k, (doc, _) in enumerate(blocks(language))]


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
    for folder in ("examples", "pipelines", "schemas"):  # the documents' paths, relative to a checkout
        (root / folder).symlink_to(ROOT / folder)
    return root


@pytest.mark.slow
@pytest.mark.parametrize("k", range(len(blocks())), ids=_ids("python"))
def test_python_block_runs_as_written(workdir, k, monkeypatch):
    doc, code = blocks()[k]
    monkeypatch.chdir(workdir)
    scope: dict = {}
    code = code.replace('"Qwen/Qwen2.5-VL-3B-Instruct"', repr(str(workdir / "tiny")))
    exec(compile(code, doc, "exec"), scope)
    if "trainer" not in scope:  # a block that is not a training run: running to its end is the check
        return
    assert '"shards/"' in code and repr(str(workdir / "tiny")) in code, (
        "it trains the fixture's model on its shards"
    )
    trainer = scope["trainer"]
    losses = [h["train_loss"] for h in trainer.state.log_history if "train_loss" in h]
    assert trainer.state.global_step == 10 and len(losses) == 1 and 0 < losses[0] < float("inf")
    assert (workdir / trainer.args.output_dir).is_dir()


@pytest.mark.slow
@pytest.mark.parametrize("k", range(len(blocks("bash"))), ids=_ids("bash"))
def test_shell_block_runs_as_written(workdir, k):
    import json
    import os
    import sys

    from tests import procs

    doc, code = blocks("bash")[k]
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    r = procs.run(
        [
            "bash",
            "-euo",
            "pipefail",
            "-c",
            code.replace("Qwen/Qwen2.5-VL-3B-Instruct", str(workdir / "tiny")),
        ],
        cwd=workdir,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, f"{doc}: {r.stderr[-3000:]}"
    if "accelerate launch" in code:
        wrote = [line for line in r.stdout.splitlines() if line.startswith("wrote ")]
        assert len(wrote) == 1 and wrote[0].endswith("2 process(es)"), r.stdout  # one writer of two
        assert (workdir / "runs/ddp/vla0_manifest.json").is_file()
    elif "--predictions loop/preds.jsonl" in code:  # the quickstart: predictions made, read back and judged
        spec = PipelineSpec.load(workdir / "my_robot.toml")  # the suggested spec, as written
        assert spec.cameras and spec.action.vector.topic == "/leader/joint_states"
        preds = (workdir / "loop/preds.jsonl").read_text().splitlines()
        report = json.loads((workdir / "loop/validation.json").read_text())
        assert report["passed"] and report["episodes"] == [1] and len(preds) == report["frames"] > 0
        assert sum(report["predicted"]["statuses"].values()) == len(preds)
        assert json.loads((workdir / "loop/predict.json").read_text())["rows"] == len(preds)
    elif "vla0-data mix" in code:  # docs/mixtures.md: two members of the sample, one mixture
        doc = json.loads((workdir / "mix/arms/mixture.json").read_text())
        assert [m["name"] for m in doc["members"]] == ["fast", "slow"] and doc["epoch_rows"] == 260
    elif "vla0-data export" in code:  # the sample's LeRobot copy, as examples/ holds it
        made, committed = workdir / "build/readme/lerobot", ROOT / "examples/data/sim/lerobot"
        assert json.loads((made / "meta/info.json").read_text())["total_frames"] == 585
        for rel in ("data/chunk-000/file-000.parquet", "meta/tasks.parquet", "meta/stats.json"):
            assert (made / rel).read_bytes() == (committed / rel).read_bytes(), rel
    elif "vla0_data.storage.local_server" in code:  # docs/storage.md: the sample from S3 into S3
        assert "s3://demo/shards" in r.stdout and "episode_0 0 " in r.stdout, r.stdout[-3000:]
        assert "datasets: episode_0 0 " in r.stdout, r.stdout[-3000:]  # load_dataset + storage_options
    # Any other block: exiting 0 with no traceback (asserted above) is its check.


def test_without_the_shard_settings_the_collator_names_the_missing_one(workdir):
    from vla0_data.models.qwen import build_processor, load_tokenizer
    from vla0_data.shards import load_shards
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


def test_a_run_folder_carries_its_processor(workdir, tmp_path):
    """Tokenizer, chat template and image-processor config saved beside the weights, naming stock
    classes: the folder loads without this project's code paths guessing anything."""
    from transformers import AutoImageProcessor, AutoTokenizer

    from vla0_data.models.qwen import build_processor, load_tokenizer, processor_from_folder, save_processor

    processor = build_processor(load_tokenizer(), 56 * 56, 56 * 56)
    save_processor(processor, tmp_path)
    image = AutoImageProcessor.from_pretrained(tmp_path)
    assert type(image).__name__ == "Qwen2VLImageProcessorPil"
    assert (image.size["shortest_edge"], image.size["longest_edge"]) == (56 * 56, 56 * 56)
    assert (
        AutoTokenizer.from_pretrained(tmp_path)("1 2")["input_ids"] == processor.tokenizer("1 2")["input_ids"]
    )
    again = processor_from_folder(tmp_path)
    msgs = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "go"}]}]
    assert again.apply_chat_template(msgs, tokenize=False) == processor.apply_chat_template(
        msgs, tokenize=False
    )
    img = np.random.default_rng(0).integers(0, 256, (56, 56, 3), dtype=np.uint8)
    a = again(text=["<|vision_start|><|image_pad|><|vision_end|>"], images=[img], return_tensors="np")
    b = processor(text=["<|vision_start|><|image_pad|><|vision_end|>"], images=[img], return_tensors="np")
    assert np.array_equal(a["pixel_values"], b["pixel_values"])
    from transformers import AutoProcessor

    try:
        import torchvision  # noqa: F401
    except Exception:  # AutoProcessor needs it for the video processor; without it, only that fails
        with pytest.raises(ImportError, match=r"[Tt]orchvision"):
            AutoProcessor.from_pretrained(tmp_path)
    else:
        stock = AutoProcessor.from_pretrained(tmp_path)
        assert type(stock).__name__ == "Qwen2_5_VLProcessor"
        assert np.array_equal(
            stock(text=["<|vision_start|><|image_pad|><|vision_end|>"], images=[img], return_tensors="np")[
                "pixel_values"
            ],
            b["pixel_values"],
        )
