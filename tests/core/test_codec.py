import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vla0_data import ActionCodec, ActionStats, CodecError, DecodeStatus, chunk_actions


def reference_encode(chunk, lo, hi, bins):
    """The official formula written as a plain per-value loop."""
    out = []
    for row in np.asarray(chunk).tolist():
        for d, a in enumerate(row):
            span = hi[d] - lo[d]
            flat = span <= 1e-9 * max(1.0, abs(lo[d]), abs(hi[d]))  # rounding noise is no range
            out.append(str(0 if flat else round((a - lo[d]) / span * bins)))
    return " ".join(out)


def reference_official_parse(text, h, d):
    """The official repair rules (strip, split on single spaces, int, cut, repeat), or None."""
    try:
        vals = [int(x) for x in text.strip().split(" ")]
    except ValueError:
        return None
    vals = vals[: len(vals) // d * d]
    if not vals:
        return None
    steps = [vals[i : i + d] for i in range(0, len(vals), d)]
    steps = (steps + [steps[-1]] * h)[:h]
    return np.array([[min(max(v, 0), 1000) for v in step] for step in steps])  # we clip; official doesn't


def make_stats(lo, hi, names=None):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return ActionStats.from_array(np.stack([lo, hi]), names=names)


finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@st.composite
def codec_and_chunk(draw):
    d = draw(st.integers(1, 8))
    h = draw(st.integers(1, 10))
    bins = draw(st.sampled_from([2, 7, 250, 1000, 4000]))
    lo = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
    span = np.array(draw(st.lists(st.floats(1e-3, 1e3), min_size=d, max_size=d)))
    u = draw(hnp.arrays(np.float64, (h, d), elements=st.floats(0, 1)))
    return ActionCodec(make_stats(lo, lo + span), h, bins), lo + u * span


@given(codec_and_chunk())
def test_round_trip_within_bound(cc):
    codec, chunk = cc
    res = codec.decode(codec.encode(chunk))
    assert res.status is DecodeStatus.OK
    err = np.abs(res.actions - chunk)
    assert (err <= codec.bound * (1 + 1e-9) + 1e-9).all(), (err.max(axis=0), codec.bound)


@given(codec_and_chunk())
def test_encode_matches_official_formula(cc):
    codec, chunk = cc
    assert codec.encode(chunk) == reference_encode(chunk, codec.stats.min, codec.stats.max, codec.bins)


@given(codec_and_chunk(), st.integers(1, 5))
def test_batch_equals_single(cc, n):
    codec, chunk = cc
    rng = np.random.default_rng(n)
    chunks = np.clip(
        chunk[None] + rng.normal(0, 1e-2, size=(n, *chunk.shape)), codec.stats.min, codec.stats.max
    )
    texts = codec.encode_batch(chunks)
    assert texts == [codec.encode(c) for c in chunks]
    batch = codec.decode_batch(texts)
    arr, statuses = codec.decode_array(texts)
    for i, t in enumerate(texts):
        assert len(t) <= codec.max_chars
        assert np.array_equal(batch[i].actions, codec.decode(t).actions)
        assert np.array_equal(arr[i], batch[i].actions)
        # The vectorised path and the per-sample path agree exactly.
        assert np.array_equal(codec._decode_one(t).actions, batch[i].actions)
    assert statuses == [DecodeStatus.OK] * n


def test_degenerate_dimension():
    codec = ActionCodec(make_stats([0.0, 2.5], [1.0, 2.5]), horizon=2)
    text = codec.encode(np.array([[0.5, 2.5], [1.0, 2.5]]))
    assert text == "500 0 1000 0"
    assert np.array_equal(codec.decode(text).actions[:, 1], [2.5, 2.5])
    assert codec.bound[1] == 0


def test_a_dimension_of_rounding_noise_encodes_as_flat():
    # A joint held at 0 but computed by IK: values of 1e-17 around 0. Scaled to 0..B they would be
    # digits of noise; they encode as a flat dimension, in the per-chunk and the batched paths.
    roll = np.array([-8.4e-18, -1.1e-17, -1.9e-17, -2.5e-17, 1.0e-17])
    pan = np.linspace(-0.5, 0.5, 5)
    actions = np.stack([pan, roll, 1e6 + roll * 1e13], axis=1)  # a big constant, noise of 1e-4
    codec = ActionCodec(ActionStats.from_array(actions), horizon=1, bins=100)
    texts = codec.encode_batch(actions[:, None, :])
    assert [t.split()[1:] for t in texts] == [["0", "0"]] * 5
    assert [t.split()[0] for t in texts] == ["0", "25", "50", "75", "100"]
    assert texts == [codec.encode(a[None]) for a in actions]
    assert np.abs(codec.decode(texts[2]).actions[0, 1]).max() <= 3e-17
    assert codec.bound[1] == roll.max() - roll.min()  # a flat dimension decodes to its min
    # A narrow dimension that is not noise keeps its range: 1e-6 rad spans 0..B.
    narrow = ActionCodec(make_stats([0.0], [1e-6]), horizon=1, bins=100)
    assert narrow.encode(np.array([[5e-7]])) == "50"


def test_out_of_range_clip_counts_and_error_mode():
    stats = make_stats([0.0, -1.0], [1.0, 1.0], names=["x", "grip"])
    codec = ActionCodec(stats, horizon=2)
    q = codec.quantize(np.array([[1.5, 0.0], [-0.2, -3.0]]))
    assert q.clipped.tolist() == [2, 1]
    assert q.values.tolist() == [[[1000, 500], [0, 0]]]
    strict = ActionCodec(stats, horizon=2, out_of_range="error")
    with pytest.raises(CodecError, match=r"step 0, dimension 0 \('x'\).*outside"):
        strict.encode(np.array([[1.5, 0.0], [0.2, 0.0]]))


def test_non_finite_action_is_named():
    codec = ActionCodec(make_stats([0.0, 0.0], [1.0, 1.0], names=["a", "b"]), horizon=2)
    with pytest.raises(CodecError, match=r"chunk 0, step 1, dimension 1 \('b'\)"):
        codec.encode(np.array([[0.1, 0.1], [0.1, np.nan]]))


def test_shape_checked():
    codec = ActionCodec(make_stats([0.0], [1.0]), horizon=3)
    with pytest.raises(CodecError, match=r"\(N, 3, 1\)"):
        codec.encode_batch(np.zeros((2, 2, 1)))


@pytest.fixture
def codec():
    return ActionCodec(make_stats([0.0, 0.0, -1.0], [1.0, 10.0, 1.0]), horizon=2, bins=1000)


def test_decode_repairs_per_sample(codec):
    good = "1000 0 500 0 1000 500"
    texts = [
        good,
        "",
        "garbage!",
        "1 2",
        "1 2 3 4",
        "1 2 3 4 5 6 7 8 9",
        "-5 2000 3 4 5 6",
        "  1   2 3\n4 5 6 ",
    ]
    res = codec.decode_batch(texts)
    assert [r.status for r in res] == [
        DecodeStatus.OK,
        DecodeStatus.INVALID,
        DecodeStatus.INVALID,
        DecodeStatus.INVALID,
        DecodeStatus.TRUNCATED,  # 4 values: cut to one step, then padded
        DecodeStatus.TRUNCATED,
        DecodeStatus.CLIPPED,
        DecodeStatus.OK,  # extra whitespace is tolerated
    ]
    assert res[4].issues == (DecodeStatus.TRUNCATED, DecodeStatus.PADDED)
    # One bad string never changes another.
    assert np.array_equal(res[0].actions, codec.decode(good).actions)
    assert np.allclose(res[0].actions, [[1.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    # Invalid output decodes to the mid-range action.
    assert np.allclose(res[1].actions, [[0.5, 5.0, 0.0]] * 2)
    # Clipping: -5 -> 0, 2000 -> 1000.
    assert np.allclose(res[6].actions[0], [0.0, 10.0, -1.0 + 3 * 2 / 1000])


def test_decode_padded_repeats_last_step(codec):
    r = codec.decode("1000 0 500")
    assert r.status is DecodeStatus.PADDED
    assert np.array_equal(r.actions[0], r.actions[1])


@given(st.text(max_size=200))
def test_decode_never_raises_on_any_text(text):
    codec = ActionCodec(make_stats([0.0, -2.0], [1.0, 2.0]), horizon=3)
    r = codec.decode(text)
    assert r.actions.shape == (3, 2)
    assert np.isfinite(r.actions).all()
    assert (r.actions >= codec.stats.min - 1e-12).all() and (r.actions <= codec.stats.max + 1e-12).all()


@given(st.text(alphabet="0123456789 -+", max_size=120), st.integers(1, 4), st.integers(1, 4))
def test_decode_agrees_with_official_rules_where_those_succeed(text, h, d):
    codec = ActionCodec(make_stats(np.zeros(d), np.ones(d)), horizon=h)
    ref = reference_official_parse(text, h, d)
    r = codec.decode(text)
    assert r.actions.shape == (h, d)
    if ref is None:
        return
    assume(text == " ".join(text.split()))  # the official split needs single spaces
    if "+" in text:  # int() takes "+5"; valid action text is ASCII digits alone
        assert r.status is DecodeStatus.INVALID
        return
    assert np.allclose(r.actions, ref / 1000)
    assert (r.status is DecodeStatus.OK) == (
        len(text.split()) == h * d and all(0 <= int(v) <= 1000 for v in text.split())
    )


@pytest.mark.parametrize(
    "text",
    [
        "٣٤٥ 1 2 3 4 5",  # Arabic-Indic digits
        "１２３ 1 2 3 4 5",  # full-width digits
        "+5 1 2 3 4 5",
        "5 1 2 3 4 ５",
        "5\u30001 2 3 4 5",  # an ideographic space is no separator
        "5 1 2 3 4 5\u00a0",
    ],
)
def test_decode_takes_ascii_digits_only(text):
    codec = ActionCodec(make_stats([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), horizon=2)
    assert codec.decode("5 1 2 3 4 5").status is DecodeStatus.OK
    single = codec.decode(text)
    assert single.status is DecodeStatus.INVALID
    batch = codec.decode_batch([text, "5 1 2 3 4 5"])  # the fast path must agree
    assert [r.status for r in batch] == [DecodeStatus.INVALID, DecodeStatus.OK]
    _, statuses = codec.decode_array([text] * 3)
    assert statuses == [DecodeStatus.INVALID] * 3


@pytest.mark.parametrize("token", ["0" * 4300 + "5", "9" * 5000, "-" + "1" * 4301, "0" * 33])
def test_a_token_past_the_length_cap_makes_the_sample_invalid(token):
    codec = ActionCodec(make_stats([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), horizon=2)
    text = f"5 1 2 {token} 4 5"
    assert codec.decode(text).status is DecodeStatus.INVALID
    assert [r.status for r in codec.decode_batch([text, "5 1 2 3 4 5"])] == [
        DecodeStatus.INVALID,
        DecodeStatus.OK,
    ]
    assert codec.decode_array([text])[1] == [DecodeStatus.INVALID]


def test_codec_rejects_bad_settings():
    stats = make_stats([0.0], [1.0])
    with pytest.raises(CodecError, match="horizon"):
        ActionCodec(stats, horizon=0)
    with pytest.raises(CodecError, match="bins"):
        ActionCodec(stats, horizon=1, bins=0)
    with pytest.raises(CodecError, match="out_of_range"):
        ActionCodec(stats, horizon=1, out_of_range="wrap")  # type: ignore[arg-type]


def test_chunked_episode_round_trip():
    rng = np.random.default_rng(0)
    actions = np.cumsum(rng.normal(size=(200, 6)), axis=0)
    stats = ActionStats.from_array(actions)
    codec = ActionCodec(stats, horizon=8)
    chunks, _ = chunk_actions(actions, 8)
    decoded, statuses = codec.decode_array(codec.encode_batch(chunks))
    assert set(statuses) == {DecodeStatus.OK}
    assert (np.abs(decoded - chunks) <= codec.bound * (1 + 1e-9)).all()


@pytest.mark.parametrize("bins", [7, 999, 1000, 4000, 123_456])
def test_large_batches_match_the_per_value_formula_across_blocks(bins):
    """Batches span several internal blocks and mix 1..len(str(B))-digit values in one row."""
    rng = np.random.default_rng(bins)
    h, d, n = 3, 4, 2500
    lo, hi = np.array([-1.0, 0.0, 5.0, -3.0]), np.array([1.0, 2.0, 5.5, 3.0])
    codec = ActionCodec(make_stats(lo, hi), horizon=h, bins=bins)
    chunks = lo + rng.uniform(0, 1, (n, h, d)) ** 3 * (hi - lo)  # many small values: short tokens
    chunks[::97, 1, 2] = hi[2]  # rows holding B itself, which has more digits than 999
    texts = codec.encode_batch(chunks)
    assert texts[:300] == [reference_encode(c, lo, hi, bins) for c in chunks[:300]]
    assert texts == codec.text_from_values(codec.quantize(chunks).values)
    assert texts[1::97] == [reference_encode(c, lo, hi, bins) for c in chunks[1::97]]
    decoded, statuses = codec.decode_array(texts)
    assert statuses == [DecodeStatus.OK] * n
    per_sample = np.stack([codec._decode_one(t).actions for t in texts])
    assert np.array_equal(decoded, per_sample)
    assert codec._fast.parse_uniform("\n".join(texts[:512]), 512) is not None  # the fast parse took them


def test_one_bad_string_in_a_large_batch_changes_nothing_else(codec):
    rng = np.random.default_rng(1)
    values = rng.integers(0, 1001, (3000, 2, 3))
    texts = codec.text_from_values(values)
    bad = {5: "", 1500: "1 2 3\n4 5 6", 2999: "0012 7 1000 0 0 0", 2000: "1 2 3 4 5 6 7"}
    for i, t in bad.items():
        texts[i] = t
    decoded, statuses = codec.decode_array(texts)
    keep = np.setdiff1d(np.arange(3000), list(bad))
    assert np.array_equal(decoded[keep], codec.dequantize(values[keep]))
    assert [statuses[i] for i in sorted(bad)] == [
        DecodeStatus.INVALID,
        DecodeStatus.OK,  # a newline is whitespace
        DecodeStatus.TRUNCATED,
        DecodeStatus.OK,  # leading zeros parse as int() does
    ]
    assert np.array_equal(decoded[2999], codec.dequantize(np.array([[12, 7, 1000], [0, 0, 0]])))
    assert all(np.array_equal(decoded[i], codec.decode(t).actions) for i, t in bad.items())


@given(st.lists(st.text(alphabet="0123456789 \n", max_size=20), min_size=1, max_size=40))
def test_fast_and_per_sample_decoding_agree_on_digit_text(texts):
    codec = ActionCodec(make_stats([0.0, 0.0], [1.0, 1.0]), horizon=2, bins=1000)
    decoded, statuses = codec.decode_array(texts)
    for i, t in enumerate(texts):
        r = codec._decode_one(t)
        assert np.array_equal(decoded[i], r.actions), t
        assert statuses[i] is r.status


def test_tokens_out_of_range_are_refused_by_text_from_values(codec):
    with pytest.raises(CodecError, match=r"0\.\.1000"):
        codec.text_from_values(np.full((1, 2, 3), 1001))
    with pytest.raises(CodecError, match="shape"):
        codec.text_from_values(np.zeros((1, 5)))


@pytest.mark.parametrize("bins", [7, 1000, 123_456])
def test_an_episodes_chunks_encode_as_the_per_value_formula(bins):
    """An episode's chunks overlap, and a block of them is written from each action once: the
    text must equal the per-value formula's, also where the overlap is broken, a value is out of
    range (both take the per-chunk path) or a value has more digits than 999 (B itself)."""
    rng = np.random.default_rng(bins)
    actions = np.cumsum(rng.normal(size=(1500, 5)), axis=0)
    stats = ActionStats.from_array(actions[:1000])  # later actions fall outside: clipped
    lo, hi = stats.min, stats.max
    codec = ActionCodec(stats, horizon=6, bins=bins)
    chunks, _ = chunk_actions(actions, 6)
    chunks[700, 2, 1] += 1e-9  # the overlap broken inside the second block
    used = [codec._fast.run_texts(chunks[s : s + 512]) is not None for s in range(0, len(chunks), 512)]
    assert used == [True, False, False]  # the first block was written as one run
    texts = codec.encode_batch(chunks)
    assert texts == [reference_encode(np.clip(c, lo, hi), lo, hi, bins) for c in chunks]
    assert sum(str(bins) in t.split() for t in texts[:512]) > 0  # the run held B itself
    assert codec.text_from_values(codec.quantize(chunks).values) == texts


def test_an_episodes_chunks_with_a_non_finite_action_are_refused_by_name():
    actions = np.cumsum(np.random.default_rng(0).normal(size=(100, 3)), axis=0)
    codec = ActionCodec(ActionStats.from_array(actions, ["a", "b", "c"]), horizon=4)
    for bad in (np.inf, -np.inf, np.nan):
        broken = actions.copy()
        broken[50, 2] = bad
        chunks, _ = chunk_actions(broken, 4)
        with pytest.raises(CodecError, match=r"non-finite action .* chunk 47, step 3, dimension 2 \('c'\)"):
            codec.encode_batch(chunks)
