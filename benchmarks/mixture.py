"""A 3-member mixture streamed against its largest member alone, and against a GPU's demand."""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.timing import Row, best_of_pair
from benchmarks.train import GPU_DEMAND

# (D, frames): a 6-joint arm, a 7-joint arm and a bimanual rig; the largest is streamed alone
MEMBERS = {"arm6": (6, 768), "arm7": (7, 384), "bimanual14": (14, 256)}


def _member(tmp: Path, name: str, dims: int, frames: int, horizon: int) -> Path:
    from vla0_data.convert.run import convert
    from vla0_data.sources import open_recording
    from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
    from vla0_data.testing.recordings import camera_image

    rng = np.random.default_rng(dims)
    imgs = np.stack([camera_image(i, (256, 256)) for i in range(frames)])
    ep = EpisodeData(
        rng.normal(size=(frames, dims)),
        rng.normal(size=(frames, dims)),
        {"observation.images.front": imgs},
        "go",
    )
    root = write_lerobot_v3(tmp / f"{name}_src", [ep], fps=30, codec="h264")
    spec = open_recording(root).default_spec().with_overrides(horizon=horizon)
    return convert([str(root)], spec, tmp / name).out_dir


def run(batch: int = 8) -> list[Row]:
    from vla0_data.core.masking import MaskingConfig
    from vla0_data.mixture import stream
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MemberSpec, MixtureSpec
    from vla0_data.models.qwen import build_processor, load_tokenizer
    from vla0_data.shards import load_shards
    from vla0_data.train.augment import AugmentConfig
    from vla0_data.train.collator import Vla0Collator

    stream.IN_MEMORY = 0  # read every member from disk row group by row group, as large ones are
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        paths = {
            n: _member(tmp, n, d, f, h) for (n, (d, f)), h in zip(MEMBERS.items(), (8, 4, 2), strict=True)
        }
        largest = max(MEMBERS, key=lambda n: MEMBERS[n][1])
        rows = MEMBERS[largest][1]
        spec = MixtureSpec(
            tuple(MemberSpec(n, str(p), w) for (n, p), w in zip(paths.items(), (2, 1, 1), strict=True)),
            epoch=rows,
        )
        build_mixture(spec).write(tmp / "mix")

        def single():
            assert sum(1 for _ in load_shards(paths[largest], masking=MaskingConfig(), verify=False)) == rows

        def mixed():
            assert sum(1 for _ in load_shards(tmp / "mix", masking=MaskingConfig(), verify=False)) == rows

        mixed()  # warm: imports, page cache
        t_mix, t_one = best_of_pair(mixed, single, 5)
        out = [
            Row(
                "mixture: 3 members streamed vs the largest member alone",
                rows / t_mix,
                rows / t_one,
                "rows/s",
                0.9,
                f"D 6/7/14, H 8/4/2, weights 2:1:1, {rows} rows an epoch either way, 224x224 JPEG decoded, "
                "masks drawn; members read from disk (no in-memory cache)",
            )
        ]
        processor = build_processor(load_tokenizer(), 224 * 224, 224 * 224)
        collator = Vla0Collator(processor, cameras=1, masking=MaskingConfig(), augmentation=AugmentConfig())

        def loader():
            it = iter(load_shards(tmp / "mix", masking=MaskingConfig(), verify=False))
            while chunk := list(itertools.islice(it, batch)):
                collator(chunk)

        t_load, _ = best_of_pair(loader, lambda: None, 2)
        rate = rows / t_load
        out.append(
            Row(
                "mixture loader, one worker vs one GPU's demand",
                rate,
                GPU_DEMAND,
                "samples/s",
                10.0,
                f"3-member mixture -> augmented, masked, collated batches of {batch}; demand "
                f"{GPU_DEMAND:.1f} samples/s per H100 (Qwen2.5-VL-3B); one worker feeds "
                f"{rate / GPU_DEMAND:.0f} such GPUs",
            )
        )
        return out
