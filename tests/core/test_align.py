import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vla0_data.core import align as al
from vla0_data.core.segments import split_on_gaps, split_on_markers

times_st = st.lists(st.integers(0, 10_000), min_size=0, max_size=40).map(
    lambda x: np.array(sorted(x), np.int64)
)
ticks_st = st.lists(st.integers(-100, 10_100), min_size=1, max_size=40).map(
    lambda x: np.array(sorted(x), np.int64)
)


@given(ticks_st, times_st, st.integers(0, 3000))
def test_hold_is_last_at_or_before_within_age(ticks, times, max_age):
    idx, reason = al.align_indices(ticks, times, al.AlignPolicy("hold", max_age_ns=max_age))
    for k, t in enumerate(ticks):
        past = [i for i, m in enumerate(times) if m <= t]
        if not past:
            assert idx[k] == -1 and reason[k] == al.BEFORE_FIRST
            continue
        j = past[-1]
        if t - times[j] > max_age:
            assert idx[k] == -1 and reason[k] == al.STALE
        else:
            assert reason[k] == al.OK and times[idx[k]] == times[j] and times[idx[k]] <= t  # never the future


@given(ticks_st, times_st, st.integers(0, 3000))
def test_nearest_within_tolerance(ticks, times, tol):
    idx, reason = al.align_indices(ticks, times, al.AlignPolicy("nearest", tolerance_ns=tol))
    for k, t in enumerate(ticks):
        best = min((abs(int(m) - int(t)) for m in times), default=None)
        if best is None or best > tol:
            assert idx[k] == -1 and reason[k] != al.OK
        else:
            assert reason[k] == al.OK and abs(int(times[idx[k]]) - int(t)) == best


@given(ticks_st, times_st, st.integers(1, 3000))
def test_interp_matches_direct_formula(ticks, times, gap):
    times = np.unique(times)
    values = np.stack([times * 2.0 + 1, -times * 0.5], axis=1)
    out, reason = al.sample(ticks, times, values, al.AlignPolicy("interp", max_gap_ns=gap))
    for k, t in enumerate(ticks):
        if len(times) and t in times:
            assert reason[k] == al.OK and np.allclose(out[k], values[list(times).index(t)])
            continue
        before = [m for m in times if m < t]
        after = [m for m in times if m > t]
        if not before or not after or after[0] - before[-1] > gap:
            assert reason[k] != al.OK and np.isnan(out[k]).all()
        else:
            assert reason[k] == al.OK
            assert np.allclose(out[k], [t * 2.0 + 1, -t * 0.5])  # linear data is reproduced exactly


def test_make_ticks_exact_grid():
    ticks = al.make_ticks(1_000, 1_000 + 1_000_000_000, 30.0)
    assert len(ticks) == 31 and ticks[0] == 1_000 and ticks[-1] == 1_000 + 1_000_000_000
    assert len(al.make_ticks(5, 4, 10.0)) == 0
    with pytest.raises(Exception, match="fps"):
        al.make_ticks(0, 1, 0)


def test_segments():
    t = np.array([0, 1, 2, 10, 11, 30])
    assert split_on_gaps(t, 3) == [(0, 2), (10, 11), (30, 30)]
    assert split_on_markers(np.array([5, 20]), 0, 40) == [(5, 19), (20, 40)]
    assert split_on_markers(np.array([]), 0, 40) == []
