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


def test_outside_overlap_counts_each_missing_tick_once_for_the_first_stream_without_a_message():
    s = 10**9  # 10 Hz: a tick every 0.1 s
    # stream 0 from 0 s to 3 s, stream 1 from 1 s to 3 s, stream 2 from 0.5 s to 2 s
    firsts, lasts = np.array([0, s, s // 2]), np.array([3 * s, 3 * s, 2 * s])
    before, after = al.outside_overlap(firsts, lasts, 10.0)
    # the span is 1 s .. 2 s: the 5 ticks before 0.5 s lack streams 1 and 2 (given to 1), the 5
    # from 0.5 s lack stream 1 alone; the 10 ticks after 2 s lack stream 2 alone
    assert before.tolist() == [0, 10, 0] and after.tolist() == [0, 0, 10]
    # streams that start and end together within a tick leave nothing outside
    before, after = al.outside_overlap(np.array([0, 3 * 10**6]), np.array([s, s - 10**6]), 10.0)
    assert before.tolist() == after.tolist() == [0, 0]


@given(st.lists(st.tuples(st.integers(0, 5000), st.integers(0, 5000)), min_size=1, max_size=5))
def test_outside_overlap_counts_the_ticks_of_the_whole_span_that_the_overlap_lacks(spans):
    firsts = np.array([min(a, b) for a, b in spans]) * 10**6
    lasts = np.array([max(a, b) for a, b in spans]) * 10**6
    if firsts.max() > lasts.min():
        return  # no overlap: the recording is refused before this
    before, after = al.outside_overlap(firsts, lasts, 30.0)
    period = 1e9 / 30
    assert before.sum() == int(np.floor((firsts.max() - firsts.min()) / period + 1e-9))
    assert after.sum() == int(np.floor((lasts.max() - lasts.min()) / period + 1e-9))
    assert (before[firsts == firsts.min()] == 0).all() and (after[lasts == lasts.max()] == 0).all()
