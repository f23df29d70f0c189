"""What shards claim about their actions rests on the spec, the names, or is said to be assumed."""

import pytest

from vla0_data.core.claims import action_claims, describe, unit_of_name

SO100 = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")


def test_defaults_that_nothing_confirms_are_assumed():
    c = action_claims(SO100, "absolute", ("rad",))
    assert c == {
        "kind": {"value": "absolute", "basis": "assumed"},
        "units": {"value": ["rad"], "basis": "assumed"},
    }
    assert describe(c) == "action kind absolute (assumed: the defaults); units rad (assumed: the defaults)"


def test_what_the_spec_says_is_stated():
    c = action_claims(SO100, "delta", ("deg",))
    assert c["kind"] == {"value": "delta", "basis": "spec"} and c["units"] == {
        "value": ["deg"],
        "basis": "spec",
    }


@pytest.mark.parametrize(
    "names", [("j0_vel", "j1_vel"), ("joint.velocity[0]",), ("x_dot", "y_dot"), ("qd_1",)]
)
def test_velocity_names_tell_the_kind(names):
    assert action_claims(names, "absolute", ("rad",))["kind"] == {"value": "velocity", "basis": "names"}


def test_mixed_unit_names_tell_the_units():
    c = action_claims(("x_mm", "y_mm", "yaw_deg", "gripper"), "absolute", ("rad",))
    assert c["units"] == {"value": ["mm", "mm", "deg", "unknown"], "basis": "names"}
    assert "units mm, deg, unknown (from the dimension names)" in describe(c)


@pytest.mark.parametrize(
    ("name", "unit"), [("elbow_deg", "deg"), ("x.m", "m"), ("shoulder.pos", None), ("arm", None)]
)
def test_unit_of_name(name, unit):
    assert unit_of_name(name) == unit
