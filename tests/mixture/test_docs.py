"""docs/mixtures.md: its copy-paste example runs as written, offline, on the embedded sample."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

from tests import procs
from tests.conftest import ROOT

MARK = "<!-- runs as written: tests/test_readme.py -->"


def test_the_example_runs_as_written(tmp_path):
    text = (ROOT / "docs/mixtures.md").read_text()
    (code,) = re.findall(re.escape(MARK) + r"\s*```bash\n(.*?)```", text, flags=re.S)
    for folder in ("examples", "pipelines"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    r = procs.run(
        ["bash", "-euo", "pipefail", "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    doc = json.loads((tmp_path / "mix/arms.json").read_text())
    by = {m["name"]: m for m in doc["members"]}
    assert (by["fast"]["horizon"], by["fast"]["bins"], by["fast"]["fps"]) == (4, 256, 10.0)
    assert (by["slow"]["horizon"], by["slow"]["bins"], by["slow"]["fps"]) == (2, 1000, 5.0)
    # the numbers the text under the example states
    assert (by["fast"]["rows"], by["slow"]["rows"], doc["epoch_rows"]) == (130, 33, 260)
    assert by["fast"]["repeats"] == 1.0 and round(by["slow"]["repeats"], 2) == 3.94
    assert "slow" in r.stdout and "3.94" in r.stdout
