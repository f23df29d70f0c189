import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vla0_data import MaskingConfig, Vla0Error, apply_mask, mask_positions, masking_rng


@given(st.integers(0, 2**32), st.integers(0, 100), st.integers(0, 10**6), st.integers(0, 300))
def test_positions_are_a_pure_function_of_seed_epoch_sample(seed, epoch, sample, length):
    a = mask_positions(length, masking_rng(seed, epoch, sample))
    b = mask_positions(length, masking_rng(seed, epoch, sample))
    assert np.array_equal(a, b)
    assert len(np.unique(a)) == len(a) and (np.diff(a) > 0).all()
    assert len(a) <= int(length * 0.4)
    assert ((a >= 0) & (a < max(length, 1))).all()


def test_epochs_and_samples_draw_differently():
    draws = {tuple(mask_positions(200, masking_rng(0, e, s))) for e in range(5) for s in range(20)}
    assert len(draws) > 85  # ~10 % are unmasked (all equal to ()), the rest distinct


def test_fraction_distribution_matches_official_rule():
    n, length = 20_000, 500
    cfg = MaskingConfig()
    fracs = np.array([len(mask_positions(length, masking_rng(7, 0, i), cfg)) / length for i in range(n)])
    # P(no mask) = p_none + (1 - p_none) * P(int(L * U(0, 0.4)) == 0) = 0.1 + 0.9 / 200.
    expected_none = 0.1 + 0.9 * (1 / (length * 0.4))
    sd = np.sqrt(expected_none * (1 - expected_none) / n)
    assert abs((fracs == 0).mean() - expected_none) < 4 * sd
    masked = fracs[fracs > 0]
    # Conditional on masking, the fraction is uniform on (0, 0.4) up to the floor: check deciles.
    deciles = np.quantile(masked, np.linspace(0.1, 0.9, 9))
    assert np.allclose(deciles, np.linspace(0.04, 0.36, 9), atol=0.01)
    assert masked.max() <= 0.4


def test_disabled_and_degenerate_configs():
    assert len(mask_positions(100, masking_rng(0, 0, 0), MaskingConfig(enabled=False))) == 0
    always = MaskingConfig(p_none=0.0, max_fraction=1.0)
    assert sum(len(mask_positions(50, masking_rng(1, 0, i), always)) for i in range(50)) > 0
    never = MaskingConfig(p_none=1.0)
    assert all(len(mask_positions(50, masking_rng(1, 0, i), never)) == 0 for i in range(50))
    with pytest.raises(Vla0Error, match="max_fraction"):
        MaskingConfig(max_fraction=1.5)
    with pytest.raises(Vla0Error, match="one character"):
        MaskingConfig(mask_char="??")


@given(st.text(min_size=1, max_size=80), st.integers(0, 1000))
def test_apply_mask_replaces_exactly_the_positions(text, seed):
    pos = mask_positions(len(text), masking_rng(seed, 0, 0), MaskingConfig(p_none=0.0, max_fraction=1.0))
    out = apply_mask(text, pos, "?")
    assert len(out) == len(text)
    for i, (a, b) in enumerate(zip(text, out, strict=True)):
        assert b == ("?" if i in set(pos.tolist()) else a)
