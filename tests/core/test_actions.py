import numpy as np
import pytest

from vla0_data.core.actions import derive_actions, derived_names, has_next


def test_next_state_and_delta_from_states():
    s = np.array([[0.0, 1.0], [0.5, 3.0], [2.0, 2.0]])
    nxt = derive_actions(s, "next_state")
    assert np.array_equal(nxt[:2], s[1:]) and np.isnan(nxt[2]).all()
    d = derive_actions(s, "delta")
    assert np.array_equal(d[:2], [[0.5, 2.0], [1.5, -1.0]]) and np.isnan(d[2]).all()
    assert derived_names(("a", "b"), "next_state") == ("a", "b")
    assert derived_names(("a", "b"), "delta") == ("d_a", "d_b")
    with pytest.raises(ValueError, match="next_state or delta"):
        derive_actions(s, "topic")


def test_has_next_needs_the_next_tick_sound():
    assert has_next(np.array([True, False, True, True])).tolist() == [False, True, True, False]
    assert has_next(np.array([], dtype=bool)).tolist() == []
