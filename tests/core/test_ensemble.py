import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vla0_data import TemporalEnsembler, Vla0Error


def direct(chunks, t, k, weighting, decay):
    """The ensembled action at step t, computed from scratch over all chunks issued so far."""
    h = chunks[0].shape[0]
    preds, weights = [], []
    issued = [s for s in range(0, t + 1, k) if t - s < h]
    newest = max(issued)
    for s in issued:
        age = t - s
        preds.append(chunks[s // k][age])
        if weighting == "official":
            weights.append(1.0 if s == newest else 0.5)
        elif weighting == "mean":
            weights.append(1.0)
        else:
            weights.append(decay**age)
    w = np.array(weights)
    return (w[:, None] * np.array(preds)).sum(0) / w.sum()


@given(
    h=st.integers(1, 8),
    d=st.integers(1, 3),
    steps=st.integers(1, 30),
    weighting=st.sampled_from(["official", "mean", "exp"]),
    decay=st.floats(0.1, 1.0),
    k_frac=st.floats(0, 1),
    seed=st.integers(0, 1000),
)
def test_streaming_equals_direct(h, d, steps, weighting, decay, k_frac, seed):
    k = 1 + int(k_frac * (h - 1))
    rng = np.random.default_rng(seed)
    chunks = [rng.normal(size=(h, d)) for _ in range(steps // k + 1)]
    ens = TemporalEnsembler(h, d, weighting=weighting, decay=decay, execution_horizon=k)
    for t in range(steps):
        assert ens.needs_query == (t % k == 0)
        got = ens.step(chunks[t // k] if t % k == 0 else None)
        assert np.allclose(got, direct(chunks, t, k, weighting, decay))


def test_official_weights_newest_one_older_half():
    ens = TemporalEnsembler(3, 1)
    ens.step(np.array([[0.0], [10.0], [20.0]]))
    out = ens.step(np.array([[100.0], [0.0], [0.0]]))
    assert out[0] == pytest.approx((100 * 1.0 + 10 * 0.5) / 1.5)


def test_execution_horizon_equal_to_h_is_open_loop_and_reset_forgets():
    ens = TemporalEnsembler(4, 2, execution_horizon=4)
    c1, c2 = np.arange(8.0).reshape(4, 2), -np.arange(8.0).reshape(4, 2)
    got = [ens.step(c1 if t == 0 else None) for t in range(4)] + [ens.step(c2)]
    assert np.array_equal(np.array(got[:4]), c1) and np.array_equal(got[4], c2[0])
    ens.reset()
    assert ens.needs_query and np.array_equal(ens.step(c2), c2[0])


def test_misuse_is_a_clear_error():
    with pytest.raises(Vla0Error, match="execution_horizon"):
        TemporalEnsembler(4, 2, execution_horizon=5)
    with pytest.raises(Vla0Error, match="weighting"):
        TemporalEnsembler(4, 2, weighting="median")  # type: ignore[arg-type]
    ens = TemporalEnsembler(4, 2, execution_horizon=2)
    with pytest.raises(Vla0Error, match="needs a new chunk"):
        ens.step()
    with pytest.raises(Vla0Error, match=r"\(4, 2\) chunk"):
        ens.step(np.zeros((3, 2)))
    ens.step(np.zeros((4, 2)))
    with pytest.raises(Vla0Error, match="not a query step"):
        ens.step(np.zeros((4, 2)))
