"""Numbers of the right type that make no sense (an fps of 1e-9, B = 1, stats of +-1e308, a 2 MB
task): one line saying which bound and why, exit 2, before any work."""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np
import pytest

from tests import procs
from tests.cli.test_cli import assert_one_line_error
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.core.codec import ActionCodec
from vla0_data.core.prompt import MAX_TASK_CHARS, check_instruction
from vla0_data.core.stats import ActionStats
from vla0_data.io.stats_file import load_stats, save_stats

SAMPLE = ROOT / "examples/data/sim/ros2/episode_0"
SPEC = ROOT / "pipelines/so100_ros2.toml"


def convert(tmp_path, *extra):
    return procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "convert",
            SAMPLE,
            "-p",
            SPEC,
            "-o",
            tmp_path / "out",
            "-w",
            "1",
            *extra,
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--fps", "1e-9"], ["'fps'", "minimum of 0.1", "handful of frames"]),
        (["--fps", "5000"], ["'fps'", "maximum of 1000"]),
        (["-B", "1"], ["'output/bins'", "B = 1 leaves each value only its min or max"]),
        (["-H", "1e9"], ["'-H'", "'1e9' is not a valid int", "--help"]),
        (["-H", "1000000000"], ["'output/horizon'", "maximum of 512", "one model output"]),
    ],
    ids=["fps-tiny", "fps-huge", "B-1", "H-not-int", "H-huge"],
)
def test_nonsense_options_are_one_line(tmp_path, args, fragments):
    proc = convert(tmp_path, *args)
    assert_one_line_error(proc, *fragments)
    assert not (tmp_path / "out").exists()


def test_a_2mb_task_is_one_line_naming_the_field(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(replace(PipelineSpec.load(SPEC), task="x" * 2_000_000).dumps())
    proc = convert(tmp_path, "-p", path)
    assert_one_line_error(
        proc, str(path), "'task'", "2000000 characters, more than 4096", "every row's prompt"
    )
    assert len(proc.stderr) < 1000


def test_a_dataset_task_past_the_bound_is_refused_by_episode(tmp_path):
    from vla0_data.convert.run import convert as convert_api
    from vla0_data.sources.resolve import resolve_spec
    from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
    from vla0_data.testing.recordings import camera_image

    check_instruction("x" * MAX_TASK_CHARS, "ok")
    imgs = {"observation.images.front": np.stack([camera_image(i, (32, 24)) for i in range(12)])}
    data = EpisodeData(np.zeros((12, 2)), np.zeros((12, 2)), imgs, "x" * (MAX_TASK_CHARS + 1))
    root = write_lerobot_v3(tmp_path / "ds", [data], fps=10, image_mode="image")
    spec = resolve_spec([str(root)])
    with pytest.raises(Vla0Error, match=r"ds episode 0: the task is 4097 characters, more than 4096"):
        convert_api([root], spec, tmp_path / "out")


def test_stats_of_1e308_are_refused_with_the_reason(tmp_path):
    stats = ActionStats.from_array(np.random.default_rng(0).normal(size=(20, 6)))
    path = save_stats(stats, tmp_path / "stats.json")
    doc = json.loads(path.read_text())
    doc["min"][2], doc["max"][2] = -1e308, 1e308
    path.write_text(json.dumps(doc))
    with pytest.raises(
        Vla0Error, match=r"stats\.json: min of dimension 2 \('a2'\) is -1e\+308, past \+-1e\+12"
    ):
        load_stats(path)
    proc = convert(tmp_path, "--stats", path)
    assert_one_line_error(proc, str(path), "past +-1e+12", "would overflow")
    # stats made in code get the same refusal from the codec, and actions that large from the stats
    huge = ActionStats.from_dict({**stats.to_dict(), "min": doc["min"], "max": doc["max"]})
    with pytest.raises(Vla0Error, match="past"):
        ActionCodec(huge, horizon=8)
    with pytest.raises(Vla0Error, match=r"value 1e\+300 at row 1, dimension 0"):
        ActionStats.from_array(np.array([[0.0], [1e300]]))
