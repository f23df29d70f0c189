"""Masked action augmentation needs one token per character of the action text; check it."""

from __future__ import annotations

from typing import Any

from vla0_data.errors import Vla0Error

PROBE = "0 1 2 3 4 5 6 7 8 9 10 99 100 512 999 1000 4000 123456"


_CHECKED: dict[int, dict[str, int]] = {}


def char_token_ids(tokenizer: Any, mask_char: str = "?") -> dict[str, int]:
    """The token id of every digit, the space and the mask character, after checking that the
    tokenizer encodes action text one character per token (true for Qwen's digit splitting).

    A tokenizer that merges digits ("423" as one token) is refused: masking characters by token
    position would then hide the wrong text.
    """
    key = id(tokenizer) ^ hash(mask_char)
    if key in _CHECKED:
        return _CHECKED[key]
    ids = tokenizer(PROBE, add_special_tokens=False)["input_ids"]
    single = {}
    for ch in "0123456789 " + mask_char:
        t = tokenizer(ch, add_special_tokens=False)["input_ids"]
        if len(t) != 1:
            raise Vla0Error(
                f"tokenizer {type(tokenizer).__name__} encodes {ch!r} as {len(t)} tokens, not one"
            )
        single[ch] = t[0]
    expected = [single[c] for c in PROBE]
    if list(ids) != expected:
        raise Vla0Error(
            f"tokenizer {type(tokenizer).__name__} does not encode action text one token per character "
            f"({len(PROBE)} characters became {len(ids)} tokens); masked action augmentation needs that, "
            "so this tokenizer cannot be used with masking (set masking off, or use a Qwen tokenizer)"
        )
    _CHECKED[key] = single
    return single
