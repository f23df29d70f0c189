"""The codec's fast paths against its reference (``encode_reference``/``decode_reference``):
equal strings byte for byte and equal actions bit for bit, over random stats, H, B, chunks and
model output. Either side changing alone fails here."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vla0_data.core.codec import (
    MAX_TOKEN_CHARS,
    ActionCodec,
    DecodeStatus,
    decode_reference,
    encode_reference,
)
from vla0_data.core.stats import ActionStats

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def codecs(draw: st.DrawFn) -> ActionCodec:
    d = draw(st.integers(1, 7))
    h = draw(st.integers(1, 6))
    bins = draw(st.sampled_from([2, 7, 10, 255, 999, 1000, 1001, 4096, 99_999, 999_999]))
    lo = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
    width = np.array(
        draw(st.lists(st.sampled_from([0.0, 1e-9, 0.5, 1.0, 3.7, 250.0]), min_size=d, max_size=d))
    )
    stats = ActionStats(
        names=tuple(f"a{i}" for i in range(d)),
        count=10,
        min=lo,
        max=lo + width,
        mean=lo,
        m2=np.zeros(d),
    )
    return ActionCodec(stats, h, bins)


@st.composite
def codec_and_chunks(draw: st.DrawFn) -> tuple[ActionCodec, np.ndarray]:
    codec = draw(codecs())
    n = draw(st.integers(1, 40))
    lo, hi = codec.stats.min, codec.stats.max
    # values inside the range, on its edges, at exact rounding ties, and outside it (clipped)
    u = draw(hnp.arrays(np.float64, (n, codec.horizon, codec.dims), elements=st.floats(-0.2, 1.2)))
    ties = (np.floor(u * codec.bins) + 0.5) / codec.bins
    pick = draw(hnp.arrays(np.int8, u.shape, elements=st.integers(0, 2)))
    u = np.where(pick == 1, ties, np.where(pick == 2, np.clip(u, 0, 1), u))
    chunks = lo + u * (hi - lo)
    if draw(st.booleans()) and n > 1 and codec.horizon > 1:  # an episode's chunks: a sliding window
        run = chunks[:, 0]
        idx = np.arange(n)[:, None] + np.arange(codec.horizon)
        chunks = np.concatenate([run, np.repeat(run[-1:], codec.horizon, axis=0)])[idx]
    return codec, chunks


@given(codec_and_chunks())
def test_encode_batch_equals_the_reference(case):
    codec, chunks = case
    assert codec.encode_batch(chunks) == [encode_reference(c, codec.stats, codec.bins) for c in chunks]


@given(codec_and_chunks())
def test_decode_of_clean_text_equals_the_reference(case):
    codec, chunks = case
    texts = codec.encode_batch(chunks)
    got, statuses = codec.decode_array(texts)
    for t, a, s, r in zip(texts, got, statuses, codec.decode_batch(texts), strict=True):
        ref = decode_reference(t, codec.stats, codec.horizon, codec.bins)
        assert s is ref.status is r.status is DecodeStatus.OK
        assert a.tobytes() == ref.actions.tobytes() == r.actions.tobytes()


token = st.one_of(
    st.integers(-5, 1_000_100).map(str),
    st.sampled_from(["", "-", "007", "1e3", "x", "٣", "1" * 25, "-" + "9" * 30, "+4"]),
)
separator = st.sampled_from([" ", "  ", "\t", "\n", " \r\n", ",", "\u00a0"])


@st.composite
def model_output(draw: st.DrawFn) -> str:
    parts = draw(st.lists(st.tuples(token, separator), max_size=50))
    return "".join(a + b for a, b in parts)[: draw(st.integers(0, 400))]


@given(codecs(), st.lists(model_output(), min_size=1, max_size=30))
def test_decode_of_any_text_equals_the_reference(codec, texts):
    got, statuses = codec.decode_array(texts)
    batch = codec.decode_batch(texts)
    for t, a, s, r in zip(texts, got, statuses, batch, strict=True):
        ref = decode_reference(t, codec.stats, codec.horizon, codec.bins)
        assert (s, r.status, r.issues, r.n_values) == (ref.status, ref.status, ref.issues, ref.n_values)
        assert a.tobytes() == ref.actions.tobytes() == r.actions.tobytes()


edits = st.sampled_from(
    ["zeros", "above", "far", "negative", "drop", "extra", "double", "trailing", "tab", "none"]
)


@given(codec_and_chunks(), st.lists(st.tuples(edits, st.integers(0, 10**6)), min_size=1, max_size=3))
def test_decode_of_nearly_clean_text_equals_the_reference(case, changes):
    """Clean strings with one token or separator changed: the edge the fast parse must refuse."""
    codec, chunks = case
    texts = codec.encode_batch(chunks)
    for edit, where in changes:
        i = where % len(texts)
        tokens = texts[i].split(" ")
        j = where % len(tokens)
        if edit == "zeros":
            tokens[j] = "0" * (where % 9 + 1) + tokens[j]
        elif edit == "above":
            tokens[j] = str(codec.bins + 1)
        elif edit == "far":
            tokens[j] = str(codec.bins * (where % 7 + 2))
        elif edit == "negative":
            tokens[j] = "-" + tokens[j]
        elif edit == "drop" and len(tokens) > 1:
            del tokens[j]
        elif edit == "extra":
            tokens.insert(j, str(where % (codec.bins + 1)))
        sep = {"double": "  ", "tab": "\t"}.get(edit, " ")
        texts[i] = sep.join(tokens) + (" " if edit == "trailing" else "")
    got, statuses = codec.decode_array(texts)
    for t, a, s in zip(texts, got, statuses, strict=True):
        ref = decode_reference(t, codec.stats, codec.horizon, codec.bins)
        assert s == ref.status, t
        assert a.tobytes() == ref.actions.tobytes(), t


# digit runs of any length up to past int()'s 4300-digit limit, leading zeros included
long_token = st.tuples(st.sampled_from(["", "-", "0" * 4300]), st.integers(1, 5000)).map(
    lambda t: t[0] + "7" * t[1]
)


@given(
    codecs(),
    st.lists(st.lists(st.one_of(token, long_token), min_size=1, max_size=12), min_size=1, max_size=8),
)
def test_long_tokens_make_a_sample_invalid_and_never_raise(codec, samples):
    texts = [" ".join(tokens) for tokens in samples]
    got, statuses = codec.decode_array(texts)
    for t, tokens, a, s, r in zip(texts, samples, got, statuses, codec.decode_batch(texts), strict=True):
        ref = decode_reference(t, codec.stats, codec.horizon, codec.bins)
        assert (s, r.status) == (ref.status, ref.status)
        assert a.tobytes() == ref.actions.tobytes() == r.actions.tobytes()
        if any(len(tok) > MAX_TOKEN_CHARS for tok in tokens):
            assert s is DecodeStatus.INVALID
