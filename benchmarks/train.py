"""The collator against the official style, and the whole loader against the official pipeline."""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.timing import Row, best_in_turn, best_of, reachable_target


def _official_collate(processor, rows, masking, mask_id: int):
    """Per sample: one processor call for the whole chat, a second one for the prompt alone to
    find where the answer starts (as the official code does), then pad."""
    import torch

    from vla0_data.core.masking import mask_positions, masking_rng

    seqs, labs, pixels, grids = [], [], [], []
    for k, row in enumerate(rows):
        full = processor.apply_chat_template(list(row["prompt"]) + list(row["completion"]), tokenize=False)
        prompt = processor.apply_chat_template(
            list(row["prompt"]), tokenize=False, add_generation_prompt=True
        )
        a = processor(text=[full], images=list(row["images"]), return_tensors="pt")
        b = processor(text=[prompt], images=list(row["images"]), return_tensors="pt")
        ids = a["input_ids"][0].clone()
        lab = ids.clone()
        n = b["input_ids"].shape[1]
        lab[:n] = -100
        pos = torch.as_tensor(mask_positions(len(row["action_text"]), masking_rng(0, 0, k), masking)) + n
        ids[pos], lab[pos] = mask_id, -100
        seqs.append(ids)
        labs.append(lab)
        pixels.append(a["pixel_values"])
        grids.append(a["image_grid_thw"])
    pad = processor.tokenizer.pad_token_id
    return {
        "input_ids": torch.nn.utils.rnn.pad_sequence(seqs, batch_first=True, padding_value=pad),
        "labels": torch.nn.utils.rnn.pad_sequence(labs, batch_first=True, padding_value=-100),
        "pixel_values": torch.cat(pixels),
        "image_grid_thw": torch.cat(grids),
    }


def run(frames: int = 256, batch: int = 8) -> list[Row]:
    import av
    from PIL import Image

    from vla0_data.convert.run import convert
    from vla0_data.core.masking import MaskingConfig
    from vla0_data.models.qwen import build_processor, load_tokenizer
    from vla0_data.shards import load_shards
    from vla0_data.sources import open_recording
    from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
    from vla0_data.testing.recordings import camera_image
    from vla0_data.train.augment import AugmentConfig, augment
    from vla0_data.train.collator import Vla0Collator

    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        rng = np.random.default_rng(0)
        imgs = np.stack([camera_image(i, (256, 256)) for i in range(frames)])
        ep = EpisodeData(
            rng.normal(size=(frames, 6)),
            rng.normal(size=(frames, 6)),
            {"observation.images.front": imgs},
            "pick up the cube",
        )
        root = write_lerobot_v3(tmp / "lerobot", [ep], fps=30, codec="h264")
        convert([str(root)], open_recording(root).default_spec(), tmp / "shards")
        tokenizer = load_tokenizer()
        processor = build_processor(tokenizer, 224 * 224, 224 * 224)
        stock = build_processor(tokenizer, 224 * 224, 224 * 224, batched=False)  # as the official code
        masking = MaskingConfig()
        rows = list(load_shards(tmp / "shards", masking=None))
        collator = Vla0Collator(processor, cameras=1, masking=masking, augmentation=None)
        mask_id = processor.tokenizer.convert_tokens_to_ids("?")
        batches = [rows[i : i + batch] for i in range(0, len(rows), batch)]

        def ours():
            for b in batches:
                collator(b)

        def official():
            for b in batches:
                _official_collate(stock, b, masking, mask_id)

        ours()
        t_ours, t_off = best_of(ours, 2), best_of(official, 2)
        rows_out = [
            Row(
                "collator",
                len(rows) / t_ours,
                len(rows) / t_off,
                "samples/s",
                1.8,
                f"batch {batch}, 224x224, H=8 D=6; official: two stock processor calls per sample",
            )
        ]

        aug = AugmentConfig()
        full = Vla0Collator(processor, cameras=1, masking=masking, augmentation=aug)

        def our_loader():
            ds = load_shards(tmp / "shards", masking=None, verify=False)
            it = iter(ds)
            while chunk := list(itertools.islice(it, batch)):
                full(chunk)

        video = root / "videos/observation.images.front/chunk-000/file-000.mp4"
        meta = rows  # the same frames, tasks and action strings

        def official_loader():
            order = np.random.default_rng(0).permutation(len(meta))
            with av.open(str(video)) as c:
                s = c.streams.video[0]
                for i in range(0, len(order), batch):
                    chunk = []
                    for j in order[i : i + batch]:
                        t = j / 30
                        c.seek(int(t / s.time_base), stream=s, backward=True)
                        frame = next(f for f in c.decode(s) if f.time is not None and f.time >= t - 1 / 60)
                        img = Image.fromarray(frame.to_ndarray(format="rgb24")).resize(
                            (224, 224), Image.BILINEAR
                        )
                        img = augment(img, 1, aug, np.random.default_rng(int(j)))
                        chunk.append(dict(meta[j], images=[img]))
                    _official_collate(stock, chunk, masking, mask_id)

        decoded = [row["images"][0] for row in rows]

        def augment_alone():
            for j, img in enumerate(decoded):
                augment(img.resize((224, 224), Image.BILINEAR), 1, aug, np.random.default_rng(j))

        import io

        from benchmarks.convert import stored_images

        stored = list(stored_images(tmp / "shards"))  # each sample's image as the shards hold it
        texts = [full._render(row) for row in rows]  # and its text as the collator renders it

        def unavoidable():
            """What any loader of these samples does: decode each image (PIL), augment it, and
            make the model's inputs of each batch (the processor's one batched call: pixel
            values, token ids with the image tokens expanded, the modality ids the model's rope
            index reads); no reading, no masking, no labels."""
            for i in range(0, len(stored), batch):
                images = [
                    augment(Image.open(io.BytesIO(data)).convert("RGB"), 1, aug, np.random.default_rng(j))
                    for j, data in enumerate(stored[i : i + batch], start=i)
                ]
                processor(
                    text=texts[i : i + batch],
                    images=images,
                    do_resize=False,
                    return_tensors="np",
                    padding=True,
                )

        # the ceiling in turn with both loaders: the target is measured against it
        sides = {"ours": our_loader, "official": official_loader, "need": unavoidable}
        t = best_in_turn({name: lambda k, fn=fn: fn() for name, fn in sides.items()}, 5)
        t_ours, t_off, t_need = t["ours"], t["official"], t["need"]
        t_aug = best_of(augment_alone, 2)
        ceiling = t_off / t_need
        target, why = reachable_target(LOADER_TARGET, ceiling)
        rows_out.append(
            Row(
                "loader: shards -> augmented, masked, collated batch",
                len(rows) / t_ours,
                len(rows) / t_off,
                "samples/s",
                target,
                "official: per-frame video seek + decode from a LeRobot dataset, double stock processing; "
                f"both sides augment alike ({t_aug / len(rows) * 1e3:.1f} ms a sample), so even a loader "
                f"whose reading and collation cost nothing reaches {t_off / t_aug:.1f}x; one that only "
                f"decodes each image (PIL), augments it and makes the model's inputs in one processor call "
                f"({t_need / len(rows) * 1e3:.1f} ms a sample) reaches {ceiling:.2f}x"
                f"{'; ' + why if why else ''}; ours is at {t_need / t_ours:.2f} of it",
            )
        )
        rate = len(rows) / t_ours
        rows_out.append(
            Row(
                "loader, one worker vs one GPU's demand",
                rate,
                GPU_DEMAND,
                "samples/s",
                10.0,
                f"demand: {GPU_DEMAND:.1f} samples/s per H100 for a Qwen2.5-VL-3B fine-tune (VLA-0's TRL "
                f"reimplementation: 80k steps x 64 samples in ~18 h on 8 H100); one loader worker "
                f"(one core) feeds {rate / GPU_DEMAND:.0f} such GPUs",
            )
        )
        return rows_out


# Asked of the loader against the official pipeline; the work no loader of these samples can
# skip caps it lower (docs/benchmarks.md), and the row then asks a share of that ceiling.
LOADER_TARGET = 5.0

# Samples a second one H100 consumes fine-tuning Qwen2.5-VL-3B the VLA-0 way: the public TRL
# reimplementation trains 80,000 steps of 64 samples in about 18 hours on 8 H100s.
GPU_DEMAND = 80_000 * 64 / (18 * 3600) / 8
