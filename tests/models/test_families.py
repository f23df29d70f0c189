"""The model-family adapters: each builds its processor offline, names itself in a run folder,
and an unknown family is refused by name."""

import numpy as np
import pytest

pytest.importorskip("transformers")

from vla0_data import Vla0Error
from vla0_data.models.families import FAMILIES, family_named, family_of, family_of_processor
from vla0_data.models.qwen import load_tokenizer, processor_from_folder, save_processor


@pytest.mark.parametrize("model_type", sorted(FAMILIES))
def test_each_family_builds_its_processor_and_finds_itself_again(model_type, tmp_path):
    family = FAMILIES[model_type]
    side = 4 * family.patch_size  # on the family's grid (patches merged 2x2): no resize
    proc = family.build_processor(load_tokenizer(family=family), side * side, side * side)
    assert proc.image_processor.patch_size == family.patch_size
    assert family_of_processor(proc) is family
    model = family.tiny_model()
    assert family_of(model) is family
    model.save_pretrained(tmp_path / "m")
    assert family_of(tmp_path / "m") is family
    save_processor(proc, tmp_path / "m")
    again = processor_from_folder(tmp_path / "m")
    assert family_of_processor(again) is family
    img = np.full((side, side, 3), 100, np.uint8)
    msgs = [
        {"role": "system", "content": [{"type": "text", "text": "sys"}]},
        {"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "go"}]},
    ]
    text = again.apply_chat_template(msgs, add_generation_prompt=True)
    batch = again(text=[text], images=[img], return_tensors="pt")
    grid = batch["image_grid_thw"][0].tolist()
    assert grid == [1, 4, 4]
    n_image = int((batch["input_ids"][0] == again.tokenizer.convert_tokens_to_ids("<|image_pad|>")).sum())
    assert n_image == grid[1] * grid[2] // 4  # one token per 2x2 merged patches
    logits = model(**batch).logits
    assert logits.shape[:2] == batch["input_ids"].shape


def test_an_unknown_family_is_refused_by_name():
    with pytest.raises(Vla0Error, match="model type 'llava' has no adapter; supported: qwen2_5_vl"):
        family_named("llava")
    with pytest.raises(Vla0Error, match="processor 'LlavaProcessor' has no adapter"):
        family_of_processor("LlavaProcessor")


def test_the_tiny_model_command_writes_a_folder_or_fails_in_one_line(tmp_path):
    import sys

    from tests import procs

    cmd = [sys.executable, "-m", "vla0_data.models.tiny"]
    r = procs.run([*cmd, tmp_path / "t", "--family", "qwen3_vl"], capture_output=True, text=True)
    assert r.returncode == 0 and family_of(tmp_path / "t").name == "Qwen3-VL"
    bad = tmp_path / "file"
    bad.write_text("not a folder")
    r = procs.run([*cmd, bad / "t"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
