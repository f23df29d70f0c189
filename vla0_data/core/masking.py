"""Masked action augmentation: which characters of the target string the model does not see.

Official rule: with probability ``p_none`` nothing is masked; otherwise draw
``p ~ U(0, max_fraction)`` and mask ``int(len(text) * p)`` positions chosen uniformly without
replacement, digits and spaces alike. Masked positions become ``mask_char`` in the input and are
ignored in the loss. Positions depend only on (seed, epoch, sample id), never on worker layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vla0_data.errors import Vla0Error


@dataclass(frozen=True)
class MaskingConfig:
    p_none: float = 0.1
    max_fraction: float = 0.4
    mask_char: str = "?"
    enabled: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.p_none <= 1.0:
            raise Vla0Error(f"masking p_none must lie in [0, 1], got {self.p_none}")
        if not 0.0 <= self.max_fraction <= 1.0:
            raise Vla0Error(f"masking max_fraction must lie in [0, 1], got {self.max_fraction}")
        if len(self.mask_char) != 1:
            raise Vla0Error(f"mask_char must be one character, got {self.mask_char!r}")


def masking_rng(seed: int, epoch: int, sample_id: int) -> np.random.Generator:
    """A generator that is a pure function of (seed, epoch, sample id)."""
    return np.random.Generator(np.random.Philox(np.random.SeedSequence([seed, epoch, sample_id])))


def mask_positions(
    text_len: int, rng: np.random.Generator, config: MaskingConfig = MaskingConfig()
) -> np.ndarray:
    """Sorted character positions to mask in a string of ``text_len`` characters."""
    if not config.enabled or text_len <= 0:
        return np.zeros(0, dtype=np.int64)
    # Draw both numbers always, so the stream of draws does not depend on the branch taken.
    skip = rng.random() < config.p_none
    frac = rng.uniform(0.0, config.max_fraction)
    if skip:
        return np.zeros(0, dtype=np.int64)
    k = int(text_len * frac)
    return np.sort(rng.choice(text_len, size=k, replace=False)).astype(np.int64)


def apply_mask(text: str, positions: np.ndarray, mask_char: str = "?") -> str:
    if len(positions) == 0:
        return text
    chars = np.frombuffer(text.encode("utf-32-le"), dtype=np.uint32).copy()
    chars[positions] = ord(mask_char)
    return chars.tobytes().decode("utf-32-le")
