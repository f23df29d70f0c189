"""A trained VLA-0 policy: constrained generation, decoding, and temporal ensembling.

As in the official model file, the whole "action head" is the codec's two functions and a
logits processor that allows only the ten digits, the space and end-of-sequence.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vla0_data.core.codec import DecodeStatus
from vla0_data.core.ensemble import TemporalEnsembler, Weighting
from vla0_data.core.prompt import prompt_messages
from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import RUN_MANIFEST, Manifest, read_manifest_file
from vla0_data.shards.tiling import compose
from vla0_data.train.augment import AugmentConfig, augment
from vla0_data.train.tokens import char_token_ids


def action_logits_processor(allowed: Sequence[int]) -> Any:
    import torch
    from transformers import LogitsProcessor

    class ActionTokensOnly(LogitsProcessor):
        def __init__(self) -> None:
            self.mask: Any = None

        def __call__(self, input_ids: Any, scores: Any) -> Any:
            if (
                self.mask is None
                or self.mask.shape[-1] != scores.shape[-1]
                or self.mask.device != scores.device
            ):
                self.mask = torch.full(
                    (scores.shape[-1],), float("-inf"), device=scores.device, dtype=scores.dtype
                )
                self.mask[list(allowed)] = 0.0
            return scores + self.mask

    return ActionTokensOnly()


@dataclass
class Prediction:
    actions: np.ndarray  # (H, D) physical units
    text: str
    status: DecodeStatus


class Vla0Policy:
    def __init__(self, model: Any, processor: Any, manifest: Manifest, device: str | None = None) -> None:
        import torch

        self.model = model.eval()
        self.processor = processor
        self.manifest = manifest
        self.codec = manifest.codec()
        self.system = manifest.action.system_prompt
        self.cameras: list[str] = list(manifest.image.cameras)
        self.tile = manifest.tile
        self.device = device or ("cuda" if torch.cuda.is_available() else "cpu")
        self.model.to(self.device)
        tok = processor.tokenizer
        ends = {tok.convert_tokens_to_ids("<|im_end|>"), tok.eos_token_id, tok.pad_token_id}
        self.end_ids = sorted(i for i in ends if i is not None)
        chars = char_token_ids(tok)  # refuses a tokenizer that merges digits
        self._processor = action_logits_processor((*(chars[c] for c in "0123456789 "), *self.end_ids))
        self.ensembler: TemporalEnsembler | None = None

    def split_tiles(self, image: Any) -> dict[str, np.ndarray]:
        """A shard image (cameras tiled left to right) back into one image per camera."""
        arr = np.asarray(image)
        if not self.cameras:
            return {}
        w = self.tile[0]
        return {c: arr[:, k * w : (k + 1) * w] for k, c in enumerate(self.cameras)}

    @classmethod
    def from_pretrained(cls, path: str | os.PathLike[str], device: str | None = None) -> Vla0Policy:
        """A folder written by ``vla0-data train``: weights, tokenizer, and the shards' manifest."""
        from transformers import AutoModelForImageTextToText

        from vla0_data.models.families import family_of
        from vla0_data.models.qwen import load_tokenizer

        root = Path(path)
        manifest_path = root / RUN_MANIFEST
        if not manifest_path.exists():
            raise Vla0Error(f"{root}: no {RUN_MANIFEST}; not a folder written by vla0-data train")
        manifest = read_manifest_file(manifest_path)
        pixels = max(manifest.image.width * manifest.image.height, 28 * 28)
        model = AutoModelForImageTextToText.from_pretrained(str(root))
        family = family_of(model)
        processor = family.build_processor(load_tokenizer(root, family), pixels, pixels)
        return cls(model, processor, manifest, device)

    def _inputs(self, images: Sequence[Mapping[str, np.ndarray]], instructions: Sequence[str]) -> Any:
        texts, pil = [], []
        for imgs, instr in zip(images, instructions, strict=True):
            missing = [c for c in self.cameras if c not in imgs]
            if missing:
                raise Vla0Error(
                    f"observation lacks camera(s) {missing}; the policy was trained on {self.cameras}"
                )
            if self.cameras:
                tiled = compose(imgs, self.cameras, self.tile)
                pil.append(augment(tiled, len(self.cameras), AugmentConfig(), rng=None))  # centre crop
            messages = prompt_messages(self.system, instr, n_images=1 if self.cameras else 0)
            texts.append(
                self.processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
            )
        self.processor.tokenizer.padding_side = "left"
        return self.processor(text=texts, images=pil or None, return_tensors="pt", padding=True).to(
            self.device
        )

    def predict_batch(
        self, images: Sequence[Mapping[str, np.ndarray]], instructions: Sequence[str], greedy: bool = True
    ) -> list[Prediction]:
        import torch

        inputs = self._inputs(images, instructions)
        with torch.no_grad():
            out = self.model.generate(
                **inputs,
                max_new_tokens=self.codec.max_chars + 1,
                do_sample=not greedy,
                logits_processor=[self._processor],
                eos_token_id=self.end_ids,
                pad_token_id=self.processor.tokenizer.pad_token_id,
            )
        new = out[:, inputs["input_ids"].shape[1] :]
        texts = self.processor.tokenizer.batch_decode(new, skip_special_tokens=True)
        return [
            Prediction(r.actions, t, r.status)
            for t, r in zip(texts, self.codec.decode_batch(texts), strict=True)
        ]

    def predict(self, images: Mapping[str, np.ndarray], instruction: str) -> Prediction:
        return self.predict_batch([images], [instruction])[0]

    def reset(self, weighting: Weighting = "official", execution_horizon: int = 1) -> None:
        """Start a new episode for :meth:`step`."""
        self.ensembler = TemporalEnsembler(
            self.codec.horizon, self.codec.dims, weighting, execution_horizon=execution_horizon
        )

    def step(self, images: Mapping[str, np.ndarray], instruction: str) -> np.ndarray:
        """Closed loop: the (D,) action to execute now (queries the model when the ensembler needs it)."""
        if self.ensembler is None:
            self.reset()
        assert self.ensembler is not None
        chunk = self.predict(images, instruction).actions if self.ensembler.needs_query else None
        return self.ensembler.step(chunk)
