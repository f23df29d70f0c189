"""Shard rows to model inputs, the VLA-0 way, with one processor call per batch.

The chat (system prompt, user image + instruction, assistant action text) goes through the
model's own chat template and processor once. The action text starts right after the last
``<|im_start|>assistant\\n`` and is one token per character, so its labels are placed by position,
without a second processor call to measure the prompt (the official code makes one per sample).
Labels are -100 except the action text and the closing ``<|im_end|>`` and newline (official).
Masked characters become ``?`` in the input and -100 in the labels: positions a row carries
(``load_shards(masking=...)``) are used as they are; otherwise the collator draws them from
(seed, epoch, sample), with ``epoch`` kept current by :class:`EpochCallback`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from vla0_data.core.masking import MaskingConfig, mask_positions, masking_rng
from vla0_data.errors import Vla0Error
from vla0_data.shards.load import sample_key
from vla0_data.train.augment import AugmentConfig, augment
from vla0_data.train.tokens import char_token_ids

IGNORE = -100
NEEDED = ("prompt", "completion", "action_text", "images", "episode", "frame")  # columns a row must have


@dataclass
class Vla0Collator:
    """``data_collator=`` for ``transformers.Trainer`` (and TRL's ``SFTTrainer``)."""

    processor: Any
    cameras: int = 1
    masking: MaskingConfig | None = field(default_factory=MaskingConfig)
    augmentation: AugmentConfig | None = field(default_factory=AugmentConfig)
    train: bool = True
    seed: int = 0
    epoch: int = 0
    end_in_loss: Literal["im_end+newline", "im_end", "none"] = "im_end+newline"
    # Project onto the vocabulary only where the loss looks (see _loss_positions): the stock
    # ``logits_to_keep`` and ``shift_labels`` of transformers' causal-LM loss. Off by default:
    # a trainer that reads ``outputs.logits`` against ``labels`` itself (TRL's token accuracy)
    # needs every position's logits. ``vla0-data train`` turns it on.
    logits_for_labels_only: bool = False

    _chat: dict[str, tuple[str, str] | None] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        tok = self.processor.tokenizer
        if self.masking is not None and self.masking.enabled:
            self._mask_id = char_token_ids(tok, self.masking.mask_char)[self.masking.mask_char]
        self._im_end = tok.convert_tokens_to_ids("<|im_end|>")
        self._assistant = assistant_header_ids(self.processor)

    def _rng(self, row: dict[str, Any], salt: int) -> np.random.Generator:
        return masking_rng(self.seed + salt, self.epoch, sample_key(row["episode"], row["frame"]))

    def __call__(self, rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
        missing = [c for c in NEEDED if rows and c not in rows[0]]
        if missing:
            raise Vla0Error(
                f"the collator got rows without {missing} (they have {sorted(rows[0])}): the Trainer "
                "dropped the shards' columns; set remove_unused_columns=False "
                "(vla0_data.train.arguments.shard_training_arguments sets what shards need)"
            )
        texts, images = [], []
        for row in rows:
            texts.append(self._render(row))
            for img in row["images"]:
                rng = self._rng(row, 1) if self.train else None
                images.append(
                    augment(img, self.cameras, self.augmentation, rng) if self.augmentation else img
                )
        kwargs = {}
        ip = self.processor.image_processor
        grid = int(getattr(ip, "patch_size", 14)) * int(getattr(ip, "merge_size", 2))
        if images and all(im.size[0] % grid == 0 and im.size[1] % grid == 0 for im in images):
            kwargs["do_resize"] = False  # already on the patch grid (the manifest's fixed size)
        # numpy out, torch after: the tokenizer's own "pt" makes its tensors from Python lists
        batch = self.processor(text=texts, images=images or None, return_tensors="np", padding=True, **kwargs)
        ids_np = np.array(batch["input_ids"], dtype=np.int64)
        labels = np.full(ids_np.shape, IGNORE, dtype=np.int64)
        for b, row in enumerate(rows):
            text = row["action_text"]
            start = _after_last(ids_np[b], self._assistant)
            n = len(text)
            if start < 0 or start + n > ids_np.shape[1]:
                raise Vla0Error(
                    f"row (episode {row['episode']}, frame {row['frame']}): no assistant turn in the input"
                )
            labels[b, start : start + n] = ids_np[b, start : start + n]
            end = start + n
            if self.end_in_loss != "none" and end < ids_np.shape[1] and ids_np[b, end] == self._im_end:
                k = 2 if self.end_in_loss == "im_end+newline" else 1
                labels[b, end : min(end + k, ids_np.shape[1])] = ids_np[
                    b, end : min(end + k, ids_np.shape[1])
                ]
            if self.masking is not None and self.masking.enabled:
                pos = row.get("mask_positions")  # from load_shards(masking=...), when it drew them
                if pos is None:
                    pos = mask_positions(n, self._rng(row, 0), self.masking)
                pos = np.asarray(pos, dtype=np.int64)
                ids_np[b, start + pos] = self._mask_id
                labels[b, start + pos] = IGNORE
        import torch

        out = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch.items()}
        out["input_ids"] = torch.from_numpy(ids_np)
        out["labels"] = torch.from_numpy(labels)
        if self.logits_for_labels_only:
            keep, shifted = _loss_positions(labels)
            out["logits_to_keep"] = torch.from_numpy(keep)
            out["shift_labels"] = torch.from_numpy(shifted)
        return out

    def _render(self, row: dict[str, Any]) -> str:
        """The chat template's text for a row, rendered once per distinct prompt.

        A row's text is then the prompt's render up to the assistant turn, the action text, and
        the turn's closing, as the first full render of that prompt showed; a template whose
        render does not split so is applied to every row.
        """
        prompt, text = list(row["prompt"]), row["action_text"]
        key = repr(prompt)
        if key in self._chat:
            parts = self._chat[key]
            if parts is not None:
                return parts[0] + text + parts[1]
        template = self.processor.apply_chat_template
        full = template(prompt + list(row["completion"]), tokenize=False, add_generation_prompt=False)
        if key not in self._chat:
            if len(self._chat) >= 4096:  # bounded: one entry per instruction seen
                self._chat.clear()
            head = template(prompt, tokenize=False, add_generation_prompt=True)
            ok = full.startswith(head) and full[len(head) :].startswith(text)
            self._chat[key] = (head, full[len(head) + len(text) :]) if ok else None
        return full


def _loss_positions(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positions whose next token is a label in any row, those next tokens per row).

    The vocabulary-wide projection (151 k outputs for Qwen) of every position, and its softmax,
    is most of a small VLM's training step, yet the loss reads only the action text's positions,
    under half of a VLA-0 row. The loss over these positions is the full loss, term for term."""
    shifted = np.full_like(labels, IGNORE)
    shifted[:, :-1] = labels[:, 1:]
    keep = np.flatnonzero((shifted != IGNORE).any(axis=0))
    return keep, np.ascontiguousarray(shifted[:, keep])


def assistant_header_ids(processor: Any) -> tuple[int, ...]:
    """The tokens that open the assistant's turn, from the model's own chat template: what a
    generation prompt adds to a conversation (``<|im_start|>assistant\n`` for Qwen), so no
    model family's token ids are written here."""
    msgs = [{"role": "user", "content": [{"type": "text", "text": "x"}]}]
    template = processor.apply_chat_template
    closed = template(msgs, tokenize=False, add_generation_prompt=False)
    opened = template(msgs, tokenize=False, add_generation_prompt=True)
    header = opened[len(closed) :]
    if not opened.startswith(closed) or not header:
        raise Vla0Error(
            "the chat template's generation prompt does not extend the conversation; cannot find "
            "where the assistant's turn starts"
        )
    ids = processor.tokenizer(header, add_special_tokens=False)["input_ids"]
    return tuple(int(i) for i in ids)


def _after_last(seq: np.ndarray, pattern: tuple[int, ...]) -> int:
    k = len(pattern)
    hits = np.flatnonzero(
        np.all(np.lib.stride_tricks.sliding_window_view(seq, k) == np.asarray(pattern), axis=1)
    )
    return int(hits[-1]) + k if len(hits) else -1


def epoch_callback(collator: Vla0Collator) -> Any:
    """A ``TrainerCallback`` that tells the collator the epoch, so masks and crops change with it."""
    from transformers import TrainerCallback

    class EpochCallback(TrainerCallback):
        def on_epoch_begin(self, args: Any, state: Any, control: Any, **kw: Any) -> None:
            collator.epoch = int(state.epoch or 0)

        def on_step_begin(self, args: Any, state: Any, control: Any, **kw: Any) -> None:
            collator.epoch = int(state.epoch or 0)

    return EpochCallback()
