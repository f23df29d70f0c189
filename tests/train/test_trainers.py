"""The shards plug into TRL's SFTTrainer with no custom code: a tiny Qwen2.5-VL from a config."""

import numpy as np
import pytest

from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.shards import load_shards
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

pytest.importorskip("trl")  # the train extra; CI installs it


def _sft_args(tmp_path, **kw):
    """A few CPU steps of SFTTrainer, nothing saved or reported."""
    from trl import SFTConfig

    base = dict(
        output_dir=str(tmp_path / "run"),
        per_device_train_batch_size=2,
        learning_rate=1e-3,
        logging_steps=1,
        report_to=[],
        save_strategy="no",
        use_cpu=True,
        max_length=None,
        dataloader_num_workers=0,
    )
    return SFTConfig(**(base | kw))


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("trl")
    bag = write_ros2_bag(root / "bag", SynthConfig(duration_s=1.0, image_size=(128, 96)))
    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=10.0, horizon=4)
    return convert([bag], spec, root / "out").out_dir


def test_sft_trainer_trains_on_the_action_text_only(shards, tmp_path):
    from trl import SFTTrainer

    from vla0_data.models.qwen import build_processor, load_tokenizer, tiny_qwen25_vl

    tok = load_tokenizer()
    processor = build_processor(tok)
    dataset = load_shards(shards, masking=None)  # streaming; TRL reads images/prompt/completion
    args = _sft_args(tmp_path, max_steps=3)
    trainer = SFTTrainer(model=tiny_qwen25_vl(), args=args, train_dataset=dataset, processing_class=processor)
    batch = trainer.data_collator([next(iter(dataset)), next(iter(dataset))])
    row = next(iter(dataset))
    labels, ids = batch["labels"][0], batch["input_ids"][0]
    supervised = ids[labels != -100].tolist()
    text = tok.decode(supervised)
    # Loss covers the action string (and the closing <|im_end|>), nothing of the prompt or image.
    assert text.startswith(row["action_text"]) and text[len(row["action_text"]) :].strip() in (
        "<|im_end|>",
        "",
    )
    assert 151655 in ids.tolist() and 151655 not in supervised
    out = trainer.train()
    assert out.global_step == 3 and np.isfinite(out.training_loss)
    losses = [h["loss"] for h in trainer.state.log_history if "loss" in h]
    assert len(losses) == 3 and losses[-1] < losses[0]


def test_sft_trainer_with_the_vla0_collator(shards, tmp_path):
    """The VLA-0 collator (masking, official labels) drops into SFTTrainer as data_collator=."""
    from trl import SFTTrainer

    from vla0_data.core.masking import MaskingConfig
    from vla0_data.models.qwen import build_processor, load_tokenizer, tiny_qwen25_vl
    from vla0_data.train.collator import Vla0Collator

    processor = build_processor(load_tokenizer())
    collator = Vla0Collator(processor, cameras=1, masking=MaskingConfig(p_none=0.0))
    args = _sft_args(
        tmp_path, max_steps=2, remove_unused_columns=False, dataset_kwargs={"skip_prepare_dataset": True}
    )
    trainer = SFTTrainer(
        model=tiny_qwen25_vl(),
        args=args,
        train_dataset=load_shards(shards, masking=None),
        data_collator=collator,
        processing_class=processor,
    )
    out = trainer.train()
    assert out.global_step == 2 and np.isfinite(out.training_loss)
