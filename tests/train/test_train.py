"""The VLA-0 collator, the recipe and the policy, on tiny Qwen2.5-VL and Qwen3-VL models built
from a config."""

import numpy as np
import pytest

pytest.importorskip("transformers")  # the train extra; CI installs it

from tests import procs
from vla0_data import Vla0Error
from vla0_data.convert.run import convert
from vla0_data.core.masking import MaskingConfig
from vla0_data.core.prompt import completion_messages
from vla0_data.shards import load_shards, manifest_codec
from vla0_data.sources import open_recording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.train.augment import AugmentConfig, augment

TASKS = ("pick the red cube", "open the drawer", "wipe the table")


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """Three episodes, each its own task: rows a tiny model can memorise from the instruction."""
    root = tmp_path_factory.mktemp("tiny")
    eps = []
    for e, task in enumerate(TASKS):
        img = np.full((1, 56, 56, 3), 60 * e + 30, np.uint8)
        actions = np.array([[e, 1 - e]], float) * [1.0, 0.5]
        eps.append(EpisodeData(actions, actions.copy(), {"observation.images.front": img}, task))
    ds = write_lerobot_v3(root / "lerobot", eps, fps=10, image_mode="image")
    spec = (
        open_recording(ds).default_spec().with_overrides(horizon=2, bins=100, image_width=56, image_height=56)
    )
    return convert([ds], spec, root / "shards").out_dir


FAMILIES = ["qwen2_5_vl", "qwen3_vl"]


@pytest.fixture(scope="module")
def processor():
    from vla0_data.models.qwen import build_processor, load_tokenizer

    return build_processor(load_tokenizer(), 56 * 56, 56 * 56)


@pytest.mark.parametrize("family", FAMILIES)
def test_collator_labels_and_masks_token_by_token(tiny_dataset, family):
    """Each family's labels are exactly the action text and the turn's end, masked positions
    hidden from the input and the loss."""
    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.models.qwen import load_tokenizer
    from vla0_data.train.collator import Vla0Collator

    adapter = ADAPTERS[family]
    processor = adapter.build_processor(load_tokenizer(family=adapter), 56 * 56, 56 * 56)

    rows = list(load_shards(tiny_dataset, masking=MaskingConfig(p_none=0.0, max_fraction=0.4), seed=1))
    col = Vla0Collator(
        processor, cameras=1, masking=MaskingConfig(p_none=0.0, max_fraction=0.4), augmentation=None
    )
    batch = col(rows)
    tok = processor.tokenizer
    q = tok.convert_tokens_to_ids("?")
    assert sum(len(r["mask_positions"]) for r in rows) > 0
    for b, row in enumerate(rows):
        ids, labels = batch["input_ids"][b].tolist(), batch["labels"][b].tolist()
        text = row["action_text"]
        chars = [tok.convert_tokens_to_ids(c if c != " " else "Ġ") for c in text]
        start = next(i + 3 for i in range(len(ids) - 3, -1, -1) if ids[i : i + 3] == [151644, 77091, 198])
        masked = set(row["mask_positions"])
        assert all(lab == -100 for lab in labels[:start])  # nothing of the prompt or the image
        for k, c in enumerate(chars):
            if k in masked:
                assert ids[start + k] == q and labels[start + k] == -100
            else:
                assert ids[start + k] == c and labels[start + k] == c
        end = start + len(text)
        assert labels[end : end + 2] == [
            tok.convert_tokens_to_ids("<|im_end|>"),
            198,
        ]  # official: stays in the loss
        assert all(lab == -100 for lab in labels[end + 2 :])


def test_the_assistant_header_comes_from_the_chat_template(tiny_dataset, processor):
    """No token id is written in the collator: another template's header is found the same way,
    and the labels still cover exactly the action text and the turn's end."""
    from vla0_data.models.qwen import build_processor, load_tokenizer
    from vla0_data.train.collator import Vla0Collator, assistant_header_ids

    tok = processor.tokenizer
    qwen = [
        tok.convert_tokens_to_ids("<|im_start|>"),
        *tok("assistant\n", add_special_tokens=False)["input_ids"],
    ]
    assert list(assistant_header_ids(processor)) == qwen
    other_tok = load_tokenizer()  # a template whose turns open with "<|im_start|> " (a space more)
    other_tok.chat_template = other_tok.chat_template.replace("<|im_start|>", "<|im_start|> ")
    other = build_processor(other_tok, 56 * 56, 56 * 56)
    header = assistant_header_ids(other)
    spaced = tok(" assistant\n", add_special_tokens=False)["input_ids"]
    assert list(header) == [tok.convert_tokens_to_ids("<|im_start|>"), *spaced] and list(header) != qwen
    rows = list(load_shards(tiny_dataset, masking=None))[:3]
    batch = Vla0Collator(other, cameras=1, masking=None, augmentation=None)(rows)
    end = tok.convert_tokens_to_ids("<|im_end|>")
    for b, row in enumerate(rows):
        kept = [i for i in batch["labels"][b].tolist() if i != -100]
        assert tok.decode(kept[:-2]) == row["action_text"] and kept[-2] == end


def test_collator_renders_each_prompt_once_and_the_same_text(tiny_dataset, processor, monkeypatch):
    from vla0_data.train.collator import Vla0Collator

    rows = list(load_shards(tiny_dataset, masking=None))
    rows += [
        dict(r, action_text=t, completion=completion_messages(t))
        for r, t in zip(rows, ["1 2 3 4", "0 0 0 0", "7 7 7 7"], strict=True)
    ]
    col = Vla0Collator(processor, cameras=1, masking=None, augmentation=None)
    calls = []
    real = processor.apply_chat_template
    monkeypatch.setattr(processor, "apply_chat_template", lambda *a, **k: calls.append(1) or real(*a, **k))
    texts = [col._render(r) for r in rows]
    expected = [real(list(r["prompt"]) + list(r["completion"]), tokenize=False) for r in rows]
    assert texts == expected
    assert len(calls) == 2 * len(TASKS)  # a full render and the prompt's, once per distinct prompt

    # A template whose assistant turn does not split around the text is rendered for every row.
    calls.clear()
    backwards = Vla0Collator(processor, cameras=1, masking=None, augmentation=None)
    monkeypatch.setattr(
        processor, "apply_chat_template", lambda m, **k: calls.append(1) or real(m, **k)[::-1]
    )
    assert [backwards._render(r) for r in rows] == [t[::-1] for t in expected]
    assert len(calls) == len(rows) + len(TASKS) + 2  # + two renders that find the assistant header


@pytest.mark.parametrize("family", FAMILIES)
def test_logits_for_the_labels_only_give_the_full_loss_and_gradients(tiny_dataset, family):
    """The collator's ``logits_for_labels_only`` (what ``vla0-data train`` uses) projects onto the
    vocabulary only where the loss reads: the loss and every gradient are the full computation's."""
    import torch

    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.models.qwen import load_tokenizer
    from vla0_data.train.collator import Vla0Collator

    adapter = ADAPTERS[family]
    processor = adapter.build_processor(load_tokenizer(family=adapter), 56 * 56, 56 * 56)
    torch.manual_seed(0)
    model = adapter.tiny_model()
    rows = list(load_shards(tiny_dataset, masking=MaskingConfig(p_none=0.0, max_fraction=0.4), seed=1))
    masking = MaskingConfig(p_none=0.0, max_fraction=0.4)
    runs = []
    for sliced in (False, True):
        col = Vla0Collator(
            processor, cameras=1, masking=masking, augmentation=None, logits_for_labels_only=sliced
        )
        batch = col(rows)
        model.zero_grad()
        out = model(**batch)
        out.loss.backward()
        grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
        runs.append((batch, out, grads))
    (full, full_out, full_grads), (cut, cut_out, cut_grads) = runs
    labelled = (full["labels"][:, 1:] != -100).any(0)
    assert cut_out.logits.shape[1] == int(labelled.sum()) < full_out.logits.shape[1]
    assert torch.equal(cut["logits_to_keep"], labelled.nonzero().squeeze(1))
    torch.testing.assert_close(cut_out.loss, full_out.loss, rtol=1e-5, atol=1e-6)
    assert full_grads.keys() == cut_grads.keys() and len(full_grads) > 10
    for name, g in full_grads.items():
        torch.testing.assert_close(cut_grads[name], g, rtol=1e-4, atol=1e-6, msg=name)


@pytest.mark.parametrize("family", FAMILIES)
def test_decoding_projects_onto_the_allowed_tokens_only_and_chooses_the_same(tiny_dataset, family):
    """Inside ``allowed_logits_only`` the output layer computes the allowed tokens' logits (the
    full layer's, to float rounding) and -inf for the rest; constrained greedy generation picks
    the same tokens as with the full layer; the layer is restored after, even on an error."""
    import torch

    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.models.qwen import load_tokenizer
    from vla0_data.train.policy import action_logits_processor, allowed_logits_only
    from vla0_data.train.tokens import char_token_ids

    adapter = ADAPTERS[family]
    tok = load_tokenizer(family=adapter)
    processor = adapter.build_processor(tok, 56 * 56, 56 * 56)
    model = adapter.tiny_model(seed=3).eval()
    chars = char_token_ids(tok)
    allowed = [chars[c] for c in "0123456789 "] + [tok.convert_tokens_to_ids("<|im_end|>")]
    rows = list(load_shards(tiny_dataset, masking=None))
    texts = [
        processor.apply_chat_template(list(r["prompt"]), tokenize=False, add_generation_prompt=True)
        for r in rows
    ]
    tok.padding_side = "left"
    inputs = processor(text=texts, images=[r["images"][0] for r in rows], return_tensors="pt", padding=True)
    head = model.get_output_embeddings()

    def generate() -> torch.Tensor:
        return model.generate(
            **inputs, max_new_tokens=12, do_sample=False, logits_processor=[action_logits_processor(allowed)]
        )

    with torch.no_grad():
        full_logits = model(**inputs).logits[:, -1]
        full = generate()
        with allowed_logits_only(model, allowed):
            assert model.get_output_embeddings() is not head
            cut_logits = model(**inputs).logits[:, -1]
            cut = generate()
    assert model.get_output_embeddings() is head
    assert cut_logits.shape == full_logits.shape
    others = torch.ones(full_logits.shape[-1], dtype=torch.bool)
    others[allowed] = False
    assert torch.isinf(cut_logits[:, others]).all() and (cut_logits[:, others] < 0).all()
    torch.testing.assert_close(cut_logits[:, allowed], full_logits[:, allowed], rtol=1e-5, atol=1e-5)
    assert torch.equal(cut, full) and cut.shape[1] > inputs["input_ids"].shape[1]
    with pytest.raises(RuntimeError, match="inside"), allowed_logits_only(model, allowed):
        raise RuntimeError("inside")
    assert model.get_output_embeddings() is head


def test_the_policy_frames_images_as_its_training_did(tiny_dataset, processor, tmp_path):
    """The policy's centre crop is that of the augmentation the run trained with: a model trained
    without augmentation sees whole images, one trained with crops the centre crop; the run
    folder's ``vla0_train_config.json`` says which."""
    import json

    import torch
    from PIL import Image

    from vla0_data.models.qwen import tiny_qwen25_vl
    from vla0_data.shards.manifest import read_manifest
    from vla0_data.train.policy import TRAIN_CONFIG, Vla0Policy, trained_augmentation

    manifest = read_manifest(tiny_dataset)
    ramp = np.tile(np.arange(56, dtype=np.uint8)[None, :, None] * 4, (56, 1, 3))
    observation = {manifest.image.cameras[0]: ramp}
    model = tiny_qwen25_vl()

    def pixels(aug):
        policy = Vla0Policy(model, processor, manifest, "cpu", augmentation=aug)
        return policy._inputs([observation], ["pick the red cube"], policy.head())["pixel_values"]

    def processed(img):
        return processor.image_processor(images=[img], return_tensors="pt")["pixel_values"]

    whole = Image.fromarray(ramp)
    centre = augment(whole, 1, AugmentConfig(), rng=None)
    assert not np.array_equal(np.asarray(centre), ramp)
    torch.testing.assert_close(pixels(AugmentConfig(enabled=False)), processed(whole))
    torch.testing.assert_close(pixels(None), processed(centre))  # no config: the default's crop

    assert trained_augmentation(tmp_path) is None
    (tmp_path / TRAIN_CONFIG).write_text(json.dumps({"augmentation": {"enabled": False, "hue": 0.1}}))
    assert trained_augmentation(tmp_path) == AugmentConfig(enabled=False, hue=0.1)


def test_refuses_a_tokenizer_that_merges_digits():
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    from vla0_data.train.tokens import char_token_ids

    vocab = {ch: i for i, ch in enumerate("0123456789?")} | {
        "[UNK]": 11,
        "10": 12,
        "100": 13,
        "1000": 14,
        "99": 15,
    }
    t = Tokenizer(models.WordPiece(vocab, unk_token="[UNK]", max_input_chars_per_word=100))
    t.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    tok = PreTrainedTokenizerFast(tokenizer_object=t, unk_token="[UNK]")
    with pytest.raises(Vla0Error, match=r"encodes ' ' as 0 tokens|one token per character"):
        char_token_ids(tok)


def test_qwen_tokenizer_is_one_token_per_character(processor):
    from vla0_data.train.tokens import char_token_ids

    ids = char_token_ids(processor.tokenizer)
    assert [ids[str(d)] for d in range(10)] == list(range(15, 25)) and ids[" "] == 220 and ids["?"] == 30


def test_augmentation_is_seeded_and_centre_crops_at_evaluation():
    from PIL import Image

    from vla0_data.core.masking import masking_rng

    rng = np.random.default_rng(0)
    img = Image.fromarray(rng.integers(0, 255, (56, 112, 3), dtype=np.uint8))
    a = augment(img, 2, AugmentConfig(), masking_rng(0, 0, 5))
    b = augment(img, 2, AugmentConfig(), masking_rng(0, 0, 5))
    c = augment(img, 2, AugmentConfig(), masking_rng(0, 1, 5))
    assert a.size == img.size and np.array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(a), np.asarray(c))
    centre = augment(img, 2, AugmentConfig(), None)
    want = img.crop((3, 3, 52, 52)).resize((56, 56), Image.BILINEAR)  # left tile: 0.875 of 56 = 49
    assert np.array_equal(np.asarray(centre)[:, :56], np.asarray(want))


@pytest.mark.parametrize("factor", [0.0, 0.37, 0.8, 1.0, 1.2, 1.93, 2.6, -0.4])
def test_brightness_and_contrast_tables_are_pil_enhance_bit_for_bit(factor):
    """The jitter applies brightness and contrast as byte tables built by PIL's own blend; they
    must give exactly what ``ImageEnhance`` gives (extrapolating factors clip)."""
    from PIL import Image, ImageEnhance

    from vla0_data.train.augment import _brightness, _contrast

    rng = np.random.default_rng(int(abs(factor) * 100))
    for shape in ((1, 1, 3), (7, 13, 3), (56, 112, 3)):
        img = Image.fromarray(rng.integers(0, 256, shape, dtype=np.uint8))
        assert _brightness(img, factor).tobytes() == ImageEnhance.Brightness(img).enhance(factor).tobytes()
        assert _contrast(img, factor).tobytes() == ImageEnhance.Contrast(img).enhance(factor).tobytes()


def test_logits_processor_allows_only_digits_space_and_end():
    import torch

    from vla0_data.train.policy import action_logits_processor

    proc = action_logits_processor((*range(15, 25), 220, 151645))
    out = proc(torch.zeros(1, 1, dtype=torch.long), torch.zeros(2, 151936))
    allowed = torch.isfinite(out[0]).nonzero().flatten().tolist()
    assert allowed == [*range(15, 25), 220, 151645]


@pytest.mark.slow
def _tiny_model_folder(folder, family: str):
    """A tiny model of ``family`` saved with its tokenizer, as a --model folder."""
    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.models.qwen import load_tokenizer

    ADAPTERS[family].tiny_model().save_pretrained(folder)
    load_tokenizer(family=ADAPTERS[family]).save_pretrained(folder)
    return folder


@pytest.mark.parametrize("family", FAMILIES)
def test_overfit_then_policy_decodes_the_training_actions(tiny_dataset, tmp_path, family):
    """Train a tiny model of each family until it memorises the rows; the policy (constrained
    decoding) then writes each row's action text."""
    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.train.policy import Vla0Policy
    from vla0_data.train.recipe import TrainConfig, train

    model_dir = _tiny_model_folder(tmp_path / "tiny", family)
    cfg = TrainConfig(
        model=str(model_dir),
        learning_rate=3e-3,
        effective_batch_size=6,
        per_device_batch_size=6,
        max_steps=100,
        gradient_checkpointing=False,
        masking=MaskingConfig(enabled=False),
        augmentation=AugmentConfig(enabled=False),
        logging_steps=25,
        save_steps=10_000,
        dataloader_workers=0,
    )
    out = train(tiny_dataset, tmp_path / "run", cfg)
    assert (out / "vla0_manifest.json").exists()
    import json

    saved = json.loads((out / "processor_config.json").read_text())
    assert saved["processor_class"] == ADAPTERS[family].processor_class
    policy = Vla0Policy.from_pretrained(out)
    assert type(policy.processor).__mro__[1].__name__ == ADAPTERS[family].processor_class
    codec = manifest_codec(tiny_dataset)
    rows = list(load_shards(tiny_dataset, masking=None))
    preds = policy.predict_batch(
        [{"front": np.asarray(r["images"][0])} for r in rows], [r["task"] for r in rows]
    )
    for r, p in zip(rows, preds, strict=True):
        assert p.status.value == "ok", p.text
        truth = np.array(r["actions"])
        assert (np.abs(p.actions - truth) <= codec.bound * (1 + 1e-9) + 1e-12).all(), (
            p.text,
            r["action_text"],
        )
    from vla0_data.train.predict import predict_report

    report = predict_report(out, tiny_dataset, n=3)
    assert report["statuses"] == {"ok": 3} and report["split"] == "train"
    assert all(
        report["max_abs_error"][k] <= b * (1 + 1e-9) + 1e-12 for k, b in report["quantisation_bound"].items()
    )
    policy.reset()
    first = policy.step({"front": np.asarray(rows[0]["images"][0])}, rows[0]["task"])
    assert first.shape == (2,) and np.allclose(first, preds[0].actions[0])


@pytest.mark.parametrize(("launcher", "workers"), [("torchrun", 0), ("torchrun", 2), ("accelerate", 0)])
def test_two_processes_see_each_sample_once_per_epoch(tmp_path, launcher, workers):
    """Two CPU processes (gloo), started by torchrun or by ``accelerate launch --multi_gpu`` (what
    works on CPU: ``--cpu --num_processes 2`` starts one process): the shards split by process,
    nothing dropped or doubled."""
    import json
    import sys

    from tests.conftest import ROOT
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

    bag = write_ros2_bag(tmp_path / "bag", SynthConfig(duration_s=3.0, image_size=(64, 48)))
    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)
    shards = convert([bag], spec, tmp_path / "shards").out_dir
    want = sorted([r["episode"], r["frame"]] for r in load_shards(shards, masking=None))
    port = str(29500 + workers + (10 if launcher == "accelerate" else 0))
    if launcher == "torchrun":
        start = [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            port,
        ]
    else:
        start = [sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu", "--num_processes", "2"]
        start += ["--num_machines", "1", "--mixed_precision", "no", "--dynamo_backend", "no"]
        start += ["--main_process_port", port]
    cmd = [
        *start,
        str(ROOT / "tests/dist_epoch.py"),
        str(shards),
        str(tmp_path),
        str(workers),
    ]
    proc = procs.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = [json.loads((tmp_path / f"rank-{k}.json").read_text()) for k in range(2)]
    assert all(seen) and not {tuple(r) for r in seen[0]} & {tuple(r) for r in seen[1]}
    assert sorted(seen[0] + seen[1]) == want


def test_train_cli_checkpoints_resumes_and_lora(tiny_dataset, tmp_path):
    import json
    import os
    import sys

    from vla0_data.models.qwen import load_tokenizer, tiny_qwen25_vl
    from vla0_data.train.policy import Vla0Policy

    model_dir = tmp_path / "tiny"
    tiny_qwen25_vl().save_pretrained(model_dir)
    load_tokenizer().save_pretrained(model_dir)
    cfg = tmp_path / "train.toml"
    cfg.write_text(
        f'model = "{model_dir}"\nlearning_rate = 1e-3\neffective_batch_size = 3\nper_device_batch_size = 3\n'
        "save_steps = 1\nlogging_steps = 1\ndataloader_workers = 0\ngradient_checkpointing = false\n"
    )

    def run(*extra):
        cmd = [
            sys.executable,
            "-m",
            "vla0_data",
            "train",
            str(tiny_dataset),
            "--output",
            str(tmp_path / "run"),
            "--config",
            str(cfg),
            *extra,
        ]
        env = {**os.environ, "VLA0_PROGRESS_SECONDS": "0"}
        return procs.run(cmd, capture_output=True, text=True, timeout=600, env=env)

    first = run("--max-steps", "2")
    assert first.returncode == 0, first.stderr[-2000:]
    # piped: the steps as lines (the last with its loss), no bar of the trainer's or the loader's
    said = [ln for ln in first.stderr.splitlines() if ln.startswith("train: ")]
    assert said and said[-1].startswith("train: 2/2 steps, 100%, done in") and "loss" in said[-1]
    assert sum(ln.startswith("train: 2/2") for ln in said) == 1, said  # the last step said once
    assert "\r" not in first.stderr and "\x1b[" not in first.stderr, first.stderr[-2000:]
    # stdout is the command's own: the Trainer's log dicts are said in the progress lines
    assert first.stdout.strip().splitlines() == [first.stdout.strip()], first.stdout
    assert first.stdout.startswith("wrote "), first.stdout
    ckpt = tmp_path / "run/checkpoint-2/trainer_state.json"
    state = json.loads(ckpt.read_text())
    assert [h["step"] for h in state["log_history"] if "loss" in h] == [1, 2]
    state["log_history"][0]["loss"] = 123.0  # a mark only a resumed run carries forward
    ckpt.write_text(json.dumps(state))
    second = run("--max-steps", "3")
    assert second.returncode == 0, second.stderr[-2000:]
    resumed = json.loads((tmp_path / "run/checkpoint-3/trainer_state.json").read_text())
    assert resumed["global_step"] == 3 and resumed["log_history"][0]["loss"] == 123.0
    assert Vla0Policy.from_pretrained(tmp_path / "run").codec.horizon == 2
    saved = json.loads((tmp_path / "run/processor_config.json").read_text())  # a self-contained run
    assert saved["processor_class"] == "Qwen2_5_VLProcessor"
    assert saved["image_processor"]["image_processor_type"] == "Qwen2VLImageProcessorPil"
    assert (tmp_path / "run/chat_template.jinja").is_file() and (tmp_path / "run/tokenizer.json").is_file()
    pred = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "predict",
            str(tmp_path / "run"),
            "--shards",
            str(tiny_dataset),
            "--n",
            "3",
            "--report",
            str(tmp_path / "r.json"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert pred.returncode == 0, pred.stderr[-2000:]
    assert "\r" not in pred.stderr and "Loading" not in pred.stderr, pred.stderr[-2000:]  # no weights bar
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["rows"] == 3 and sum(report["statuses"].values()) == 3
    bad = procs.run(
        [sys.executable, "-m", "vla0_data", "train", str(tmp_path), "--output", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no manifest.json" in bad.stderr
    lora = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "train",
            str(tiny_dataset),
            "--output",
            str(tmp_path / "lora"),
            "--config",
            str(cfg),
            "--max-steps",
            "1",
            "--lora",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert lora.returncode == 0, lora.stderr[-2000:]
    assert (tmp_path / "lora/adapter_config.json").exists()


@pytest.mark.parametrize(
    ("family", "size", "warned"),
    [
        (
            "qwen3_vl",
            112,
            "resizes the shards' 112x112 images to 96x96 (its sides are multiples of 32 px); "
            "convert with --image-size 128x128",
        ),
        ("qwen3_vl", 128, None),
        ("qwen2_5_vl", 112, None),
    ],
)
def test_train_warns_where_the_processor_would_resize_the_shards_images(family, size, warned):
    import warnings
    from types import SimpleNamespace

    from vla0_data.errors import Vla0Warning
    from vla0_data.models.families import FAMILIES as ADAPTERS
    from vla0_data.models.qwen import load_tokenizer
    from vla0_data.train.recipe import warn_if_resized

    fam = ADAPTERS[family]
    processor = fam.build_processor(load_tokenizer(family=fam), size * size, size * size)
    manifest = SimpleNamespace(image=SimpleNamespace(width=size, height=size), tile=(size, size))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        warn_if_resized(processor, fam, manifest, "shards/")
    ours = [str(w.message) for w in seen if issubclass(w.category, Vla0Warning)]
    assert ours == (
        []
        if warned is None
        else [f"shards/: {fam.name}'s processor {warned} (a camera's tile) to give the model every pixel"]
    )


def test_a_batch_that_is_no_whole_number_of_steps_is_said_and_recorded_as_run():
    import warnings

    from vla0_data.errors import Vla0Warning
    from vla0_data.train.recipe import TrainConfig, batch_as_run, plan_steps

    cfg = TrainConfig(effective_batch_size=3, per_device_batch_size=2)
    accum, _ = plan_steps(cfg, rows=10)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        ran = batch_as_run(cfg, accum)
        same = batch_as_run(TrainConfig(effective_batch_size=4, per_device_batch_size=2), accum)
    assert accum == 2 and ran.effective_batch_size == 4 and same.effective_batch_size == 4
    (said,) = [str(w.message) for w in seen if issubclass(w.category, Vla0Warning)]
    assert said.startswith("the effective batch is 4, not 3: 2 a device x 1 process(es) x 2 accumulation")


def test_a_run_is_never_written_into_a_folder_that_holds_something_else(tiny_dataset, tmp_path):
    from vla0_data.train.recipe import TrainConfig, train

    cfg = TrainConfig(model=str(tmp_path / "no-model"))
    with pytest.raises(Vla0Error, match="holds no training run; choose an empty or new folder"):
        train(tiny_dataset, tiny_dataset, cfg)  # the shards' own folder
    (tmp_path / "afile").write_text("mine")
    with pytest.raises(Vla0Error, match="afile is a file; give a folder for the run"):
        train(tiny_dataset, tmp_path / "afile", cfg)
    with pytest.raises(Vla0Error, match="no-model: no such folder"):  # an empty folder goes ahead
        train(tiny_dataset, tmp_path / "empty", cfg)


@pytest.mark.parametrize("family", FAMILIES)
def test_a_resumed_run_carries_on_from_its_checkpoints_weights(tiny_dataset, tmp_path, family):
    """A resume loads the checkpoint's weights through the model's own loading: Qwen2.5-VL saves
    ``visual.*`` for its ``model.visual.*``, and the Trainer's unchecked load gave it none of
    them (training went on from the base model). A checkpoint not written whole is passed over."""
    import torch
    from transformers import AutoModelForImageTextToText

    from vla0_data.errors import Vla0Warning
    from vla0_data.train.recipe import TrainConfig, train

    model_dir = _tiny_model_folder(tmp_path / "tiny", family)
    cfg = TrainConfig(
        model=str(model_dir),
        learning_rate=1e-2,
        effective_batch_size=2,
        per_device_batch_size=2,
        max_steps=2,
        gradient_checkpointing=False,
        save_steps=2,
        logging_steps=1,
        dataloader_workers=0,
    )
    run = train(tiny_dataset, tmp_path / "run", cfg)
    reached = AutoModelForImageTextToText.from_pretrained(run / "checkpoint-2").state_dict()
    base = AutoModelForImageTextToText.from_pretrained(model_dir).state_dict()
    assert any(not torch.equal(reached[k], base[k]) for k in base)  # it trained
    (run / "model.safetensors").unlink()
    (run / "checkpoint-3").mkdir()  # what a kill while saving leaves: no state, no weights
    (run / "checkpoint-3" / "config.json").write_text("{}")
    with pytest.warns(Vla0Warning) as said:
        train(tiny_dataset, run, cfg)
    told = [str(w.message) for w in said]
    assert any("checkpoint-3 not written whole" in t and "resuming from checkpoint-2" in t for t in told), (
        told
    )
    assert any("has trained 2 of 2 step(s): nothing is left to train" in t for t in told), told
    written = AutoModelForImageTextToText.from_pretrained(run).state_dict()
    assert written.keys() == reached.keys()
    assert all(torch.equal(written[k], reached[k]) for k in reached)


def test_a_run_is_resumed_only_on_the_shards_it_was_trained_on(tiny_dataset, tmp_path):
    from vla0_data.shards.manifest import RUN_MANIFEST, read_manifest
    from vla0_data.train.resume import check_same_data

    run = tmp_path / "run"
    run.mkdir()
    m = read_manifest(tiny_dataset)
    check_same_data(run, "0" * 64, None, "other")  # a new run: nothing recorded
    m.write(run / RUN_MANIFEST)
    check_same_data(run, m.binding_sha256, None, str(tiny_dataset))  # the same: resumed
    with pytest.raises(
        Vla0Error, match=r"run is a run trained on other shards than other .*give a new --output"
    ):
        check_same_data(run, "0" * 64, None, "other")
    with pytest.raises(Vla0Error, match=r"run is a run trained on one shard set, and mix is a mixture"):
        check_same_data(run, m.binding_sha256, {"a": m.binding_sha256}, "mix")
