import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vla0_data import Vla0Error, chunk_actions


@given(t=st.integers(0, 40), h=st.integers(1, 12), d=st.integers(1, 4))
def test_repeat_policy_matches_direct_loop(t, h, d):
    a = np.arange(t * d, dtype=float).reshape(t, d)
    chunks, pad = chunk_actions(a, h, "repeat")
    assert chunks.shape == (t, h, d) and pad.shape == (t, h)
    for i in range(t):
        for j in range(h):
            src = min(i + j, t - 1)
            assert np.array_equal(chunks[i, j], a[src])
            assert pad[i, j] == (i + j >= t)


@given(t=st.integers(0, 40), h=st.integers(1, 12))
def test_drop_policy_keeps_only_full_chunks(t, h):
    a = np.random.default_rng(t).normal(size=(t, 3))
    chunks, pad = chunk_actions(a, h, "drop")
    assert chunks.shape[0] == max(t - h + 1, 0)
    assert not pad.any()
    for i in range(chunks.shape[0]):
        assert np.array_equal(chunks[i], a[i : i + h])


def test_bad_arguments():
    with pytest.raises(Vla0Error, match="horizon"):
        chunk_actions(np.zeros((3, 2)), 0)
    with pytest.raises(Vla0Error, match="end policy"):
        chunk_actions(np.zeros((3, 2)), 2, "wrap")  # type: ignore[arg-type]
    with pytest.raises(Vla0Error, match=r"\(T, D\)"):
        chunk_actions(np.zeros(3), 2)
