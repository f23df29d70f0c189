"""``inspect`` groups problems that differ only in names and numbers into one line per class;
``--json`` keeps every instance."""

import json
import shutil
import sys

from tests import procs
from tests.conftest import ROOT
from vla0_data.sources.inspect import problem_classes


def test_problems_differing_in_names_and_numbers_are_one_class():
    problems = [
        "episode 0: video for 'cam_a' is missing (videos/a/episode_000000.mp4)",
        "feature 'x': declared float32, stored as double in data/chunk-000/file-000.parquet",
        "episode 1: video for 'cam_b' is missing (videos/b/episode_000001.mp4)",
        "feature 'y': declared float32, stored as double in data/chunk-000/file-001.parquet",
        "info.json declares total_episodes=3, meta lists 2 episodes",
    ]
    assert problem_classes(problems) == [(problems[0], 2), (problems[1], 2), (problems[4], 1)]
    assert problem_classes([]) == []


def test_inspect_prints_one_line_per_class(tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(ROOT / "examples" / "data" / "sim" / "lerobot", root)
    shutil.rmtree(root / "videos")
    cli = [sys.executable, "-m", "vla0_data", "inspect", root]
    text = procs.run(cli, capture_output=True, text=True).stdout
    lines = [ln for ln in text.splitlines() if ln.startswith("problem: ")]
    assert len(lines) == 1 and lines[0].endswith("(and 2 more like it)"), text
    assert "3 problem(s) in all" in text
    every = json.loads(procs.run([*cli, "--json"], capture_output=True, text=True).stdout)["problems"]
    assert len(every) == 3 and len({p.split(":")[0] for p in every}) == 3
