"""Three members with different D, H and B, converted by the project's converter from ROS 2 bags
written by the real writer (rosbags): small bags, tiny images."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tests.conftest import ROOT

# name: (joints, H, B, fps, task prefix)
MEMBERS = {
    "arm6": (6, 4, 100, 10.0, ""),
    "arm7": (7, 3, 256, 15.0, "panda: "),
    "bimanual14": (14, 2, 1000, 10.0, "aloha: "),
}


def convert_member(
    tmp: Path, name: str, joints: int, horizon: int, bins: int, fps: float, size: int = 56
) -> Path:
    from vla0_data.config.pipeline import PipelineSpec
    from vla0_data.convert.run import convert
    from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

    names = tuple(f"{name}_j{k}" for k in range(joints))
    bag = write_ros2_bag(
        tmp / f"{name}_bag", SynthConfig(duration_s=1.5, image_size=(64, 48), joints=names, seed=joints)
    )
    spec = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml")
    spec = replace(
        spec,
        state=replace(spec.state, joints=names),
        action=replace(spec.action, vector=replace(spec.action.vector, joints=names)),
    ).with_overrides(fps=fps, horizon=horizon, bins=bins, image_width=size, image_height=size)
    return convert([bag], spec, tmp / name).out_dir


@pytest.fixture(scope="session")
def members(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("members")
    return {name: convert_member(tmp, name, *cfg[:4]) for name, cfg in MEMBERS.items()}


def mixture_toml(members: dict[str, Path], weights: dict[str, float], extra: str = "", **top) -> str:
    lines = [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"' for k, v in top.items()]
    for name, path in members.items():
        lines += ["", "[[members]]", f'name = "{name}"', f'shards = "{path}"', f"weight = {weights[name]}"]
        if MEMBERS.get(name, ("",) * 5)[4]:
            lines.append(f'task_prefix = "{MEMBERS[name][4]}"')
    return "\n".join(lines) + "\n" + extra


@pytest.fixture(scope="session")
def mixture(members, tmp_path_factory) -> Path:
    """A mixture folder: weights 1:2:3, a fixed epoch of 1200 rows."""
    from vla0_data.mixture.manifest import build_mixture
    from vla0_data.mixture.spec import MixtureSpec

    tmp = tmp_path_factory.mktemp("mix")
    toml = tmp / "mix.toml"
    toml.write_text(
        mixture_toml(members, {"arm6": 1, "arm7": 2, "bimanual14": 3}, name="three", seed=7, epoch=1200)
    )
    build_mixture(MixtureSpec.load(toml)).write(tmp / "out")
    return tmp / "out"


def cli(*args, timeout=900):
    import sys

    from tests import procs

    cmd = [sys.executable, "-m", "vla0_data", *map(str, args)]
    return procs.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def run(mixture, tmp_path_factory):
    from vla0_data.models.qwen import load_tokenizer, tiny_qwen25_vl

    tmp = tmp_path_factory.mktemp("run")
    tiny_qwen25_vl().save_pretrained(tmp / "tiny")
    load_tokenizer().save_pretrained(tmp / "tiny")
    (tmp / "train.toml").write_text(
        f'model = "{tmp / "tiny"}"\nlearning_rate = 1e-3\n'
        "effective_batch_size = 3\nper_device_batch_size = 3\n"
        "save_steps = 100\nlogging_steps = 1\ndataloader_workers = 0\ngradient_checkpointing = false\n"
    )
    proc = cli(
        "train",
        "--shards",
        mixture,
        "--output",
        tmp / "run",
        "--config",
        tmp / "train.toml",
        "--max-steps",
        2,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp / "run"
