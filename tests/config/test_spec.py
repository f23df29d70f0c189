import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import ROOT
from vla0_data import SchemaError, Vla0Error
from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, EpisodeSpec, PipelineSpec, VectorSpec

names = st.text(alphabet="abcdefgh_/", min_size=1, max_size=12)
aligns = st.builds(
    AlignSpec,
    method=st.sampled_from(["hold", "nearest", "interp"]),
    max_age_ms=st.floats(0, 500),
    tolerance_ms=st.floats(0, 100),
    max_gap_ms=st.floats(0, 500),
)
vectors = st.builds(
    VectorSpec,
    topic=names,
    kind=st.sampled_from(["auto", "joint_state", "fields"]),
    joints=st.lists(names, max_size=4, unique=True).map(tuple),
    paths=st.lists(names, max_size=3).map(tuple),
    align=aligns,
)
specs = st.builds(
    PipelineSpec,
    name=names,
    fps=st.floats(1, 500),
    task=st.text(max_size=30),
    timeline=st.sampled_from(["log", "header"]),
    cameras=st.lists(
        st.builds(
            CameraSpec, name=names, topic=names, align=aligns.map(lambda a: AlignSpec("hold", a.max_age_ms))
        ),
        max_size=3,
    ).map(tuple),
    state=st.one_of(st.none(), vectors),
    action=st.one_of(st.just(ActionSpec()), st.builds(ActionSpec, source=st.just("topic"), vector=vectors)),
    episodes=st.builds(EpisodeSpec, split=st.sampled_from(["file", "gap"]), gap_s=st.floats(0.1, 10)),
)


@given(specs)
def test_toml_round_trip(spec):
    assert PipelineSpec.from_dict(tomllib.loads(spec.dumps())) == spec


@pytest.mark.parametrize("path", sorted((ROOT / "pipelines").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_pipelines_are_valid(path):
    spec = PipelineSpec.load(path)
    assert spec.name and (spec.state is not None or spec.action.source == "topic")


@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("fps = -1", "field 'fps'"),
        ("bogus = 1", "Additional properties are not allowed"),
        ("[action]\nsource = 'topic'", "'vector' is a required property"),
        ("[episodes]\nsplit = 'marker'", "'marker_topic' is a required property"),
        (
            "[[cameras]]\nname = 'a'\ntopic = '/c'\nalign = { method = 'interp' }",
            "field 'cameras/0/align/method'",
        ),
        ("[state]\ntopic = '/j'\nfield = 'torque'", "field 'state/field'"),
    ],
)
def test_bad_specs_name_the_field(tmp_path, toml, message):
    p = tmp_path / "spec.toml"
    p.write_text(toml)
    with pytest.raises(SchemaError, match=message):
        PipelineSpec.load(p)


def test_unreadable_spec_files(tmp_path):
    with pytest.raises(Vla0Error, match="no such pipeline spec"):
        PipelineSpec.load(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("fps = = 3")
    with pytest.raises(Vla0Error, match="not valid TOML"):
        PipelineSpec.load(tmp_path / "bad.toml")


def test_msg_files_resolve_relative_to_the_spec(tmp_path):
    (tmp_path / "spec.toml").write_text("msg_files = ['msgs/my_pkg/msg/Grip.msg']")
    spec = PipelineSpec.load(tmp_path / "spec.toml")
    assert spec.msg_files == (str(tmp_path / "msgs/my_pkg/msg/Grip.msg"),)


def test_overrides_are_typed_fields_routed_to_the_spec_or_its_output():
    from dataclasses import replace

    from vla0_data.config.pipeline import Overrides

    base = PipelineSpec()
    spec = Overrides(fps=15.0, task="pick", horizon=4, bins=100, image_width=64).apply(base)
    assert (spec.fps, spec.task) == (15.0, "pick")
    assert (spec.output.horizon, spec.output.bins, spec.output.image_width) == (4, 100, 64)
    assert spec.output == replace(base.output, horizon=4, bins=100, image_width=64)
    assert Overrides().apply(base) == base  # None keeps the spec's
    assert base.with_overrides(horizon=4, fps=15.0) == Overrides(horizon=4, fps=15.0).apply(base)
    with pytest.raises(TypeError, match="horizn"):
        base.with_overrides(horizn=4)


def test_resolve_spec_takes_its_overrides_typed(tmp_path):
    from vla0_data.config.pipeline import Overrides
    from vla0_data.sources.resolve import resolve_spec

    path = ROOT / "pipelines" / "so100_ros2.toml"
    spec = resolve_spec([tmp_path], path, fps=10.0, overrides=Overrides(fps=20.0, bins=256, val_fraction=0.5))
    assert spec.fps == 10.0  # the fps argument wins over the overrides' own
    assert (spec.output.bins, spec.output.val_fraction) == (256, 0.5)
    assert spec.output.horizon == PipelineSpec.load(path).output.horizon
