import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vla0_data import ActionStats, SchemaError, StatsError, load_stats, save_stats

values = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
arrays = st.integers(1, 5).flatmap(
    lambda d: hnp.arrays(np.float64, st.tuples(st.integers(1, 60), st.just(d)), elements=values)
)


@given(arrays)
def test_from_array_matches_numpy(x):
    s = ActionStats.from_array(x)
    assert s.count == len(x)
    assert np.array_equal(s.min, x.min(axis=0)) and np.array_equal(s.max, x.max(axis=0))
    assert np.allclose(s.mean, x.mean(axis=0), rtol=1e-9, atol=1e-6)
    assert np.allclose(s.std, x.std(axis=0), rtol=1e-7, atol=1e-6)


@given(arrays, st.lists(st.integers(0, 60), max_size=6))
def test_merge_of_any_split_equals_one_pass(x, cuts):
    cuts = sorted({c % (len(x) + 1) for c in cuts})
    parts = [p for p in np.split(x, cuts) if len(p)]
    merged = ActionStats.merge_all([ActionStats.from_array(p) for p in parts])
    one = ActionStats.from_array(x)
    assert merged.count == one.count
    assert np.array_equal(merged.min, one.min) and np.array_equal(merged.max, one.max)
    assert np.allclose(merged.mean, one.mean, rtol=1e-9, atol=1e-6)
    assert np.allclose(merged.std, one.std, rtol=1e-6, atol=1e-6)
    # Merge order does not matter.
    rev = ActionStats.merge_all([ActionStats.from_array(p) for p in reversed(parts)])
    assert rev.allclose(merged, rtol=1e-9, atol=1e-6)


def test_incremental_update_is_stable_for_large_offsets():
    rng = np.random.default_rng(0)
    x = 1e8 + rng.normal(size=(10_000, 3))
    s = ActionStats.empty(3)
    for chunk in np.array_split(x, 97):
        s = s.update(chunk)
    assert s.count == len(x)
    assert np.allclose(s.std, x.std(axis=0), rtol=1e-6)


@given(arrays, st.lists(st.integers(0, 60), max_size=4))
def test_quantile_sketch_bound_and_split_invariance(x, cuts):
    one = ActionStats.from_array(x, quantiles=True)
    alpha, band = one.sketch.alpha, one.sketch.zero_band
    for p in (0.0, 0.01, 0.5, 0.99, 1.0):
        true = np.quantile(x, p, axis=0, method="lower")
        est = one.quantile(p)
        assert (np.abs(est - true) <= alpha * np.abs(true) * (1 + 1e-9) + band).all(), (p, est, true)
    cuts = sorted({c % (len(x) + 1) for c in cuts})
    parts = [ActionStats.from_array(p, quantiles=True) for p in np.split(x, cuts) if len(p)]
    merged = ActionStats.merge_all(parts)
    assert merged.sketch.to_dict() == one.sketch.to_dict()


def test_non_finite_input_says_where():
    x = np.zeros((5, 3))
    x[3, 2] = np.inf
    with pytest.raises(StatsError, match=r"row 3, dimension 2 \('c'\)"):
        ActionStats.from_array(x, names=["a", "b", "c"], where="ep7.parquet")
    with pytest.raises(StatsError, match=r"ep7\.parquet"):
        ActionStats.from_array(x, names=["a", "b", "c"], where="ep7.parquet")


def test_merge_refuses_different_dimensions():
    a = ActionStats.from_array(np.zeros((2, 2)), names=["x", "y"])
    b = ActionStats.from_array(np.zeros((2, 2)), names=["y", "x"])
    with pytest.raises(StatsError, match="different dimensions"):
        a.merge(b)
    with pytest.raises(StatsError, match="quantiles"):
        a.merge(ActionStats.from_array(np.zeros((2, 2)), names=["x", "y"], quantiles=True))


def test_json_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 4))
    s = ActionStats.from_array(x, names=["j0", "j1", "j2", "grip"], quantiles=True)
    path = save_stats(s, tmp_path / "stats.json", sources=["a.parquet"])
    back = load_stats(path)
    assert back.allclose(s, rtol=1e-12)
    assert back.sketch.to_dict() == s.sketch.to_dict()
    doc = json.loads(path.read_text())
    assert doc["source"] == ["a.parquet"]
    assert doc["min"] == x.min(axis=0).tolist()
    assert np.allclose(doc["q99"], np.quantile(x, 0.99, axis=0, method="lower"), rtol=0.01)
    # Loaded stats still merge with fresh ones.
    assert back.merge(s).count == 1000


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("max"), "'max' is a required property"),
        (lambda d: d.__setitem__("count", 0), "field 'count'"),
        (lambda d: d.__setitem__("std", [-1.0, 0.0]), "field 'std/0'"),
        (lambda d: d.__setitem__("format", "lerobot"), "field 'format'"),
        (lambda d: d.__setitem__("min", [0.0]), "field 'min' has 1 values for 2 names"),
        (lambda d: d.__setitem__("min", [5.0, 0.0]), r"dimension 0 \('a'\) has min 5.0 > max"),
    ],
)
def test_schema_violations_are_named(tmp_path, mutate, message):
    s = ActionStats.from_array(np.array([[0.0, 1.0], [1.0, 2.0]]), names=["a", "b"])
    doc = s.to_dict()
    mutate(doc)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match=message):
        load_stats(p)


def test_not_json_is_a_clear_error(tmp_path):
    p = tmp_path / "s.json"
    p.write_text("{nope")
    with pytest.raises(Exception, match=r"s.json: not valid JSON"):
        load_stats(p)
