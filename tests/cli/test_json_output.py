"""``--json``: stdout holds the command's one JSON object, whatever else writes there while the
command runs (a library's print, Ray's notices from its own threads, C code at the descriptor)."""

from __future__ import annotations

import json
import sys

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

# The console script, with a conversion that writes on stdout the two ways a library can.
NOISY = """
import os, sys
import vla0_data.convert.run as run
given = run.convert
def noisy(*args, **kwargs):
    print("a library's print")
    os.write(1, b"C code's line\\n")
    return given(*args, **kwargs)
run.convert = noisy
from vla0_data.cli.entry import main
sys.argv = ["vla0-data", *sys.argv[1:]]
main()
"""


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return write_ros2_bag(
        tmp_path_factory.mktemp("bag") / "b", SynthConfig(duration_s=1.0, image_size=(64, 48))
    )


def _run(*args: object) -> procs.subprocess.CompletedProcess:
    return procs.run(
        [sys.executable, "-c", NOISY, *map(str, args)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )


def test_a_json_report_is_stdout_alone_and_what_else_was_written_goes_to_stderr(bag, tmp_path):
    spec = ROOT / "pipelines/so100_ros2.toml"
    proc = _run("convert", bag, "--pipeline", spec, "--out", tmp_path / "o", "-w", "1", "--json")
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout)  # the report, and nothing else
    assert doc["horizon"] == 8 and doc["workers"] == 1
    assert "a library's print" in proc.stderr and "C code's line" in proc.stderr


def test_without_json_stdout_is_left_as_it_is(bag, tmp_path):
    spec = ROOT / "pipelines/so100_ros2.toml"
    proc = _run("convert", bag, "--pipeline", spec, "--out", tmp_path / "o", "-w", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "a library's print" in proc.stdout and "C code's line" in proc.stdout


def test_a_refused_json_command_prints_its_error_on_stderr_and_nothing_on_stdout(bag, tmp_path):
    proc = _run("convert", bag, "--out", tmp_path / "o", "-w", "1", "--json")  # no pipeline, no topics
    assert proc.returncode == 2 and proc.stdout == "", proc.stdout
    assert proc.stderr.strip().splitlines()[-1].startswith("vla0-data: error:")


def test_the_fork_server_and_its_workers_write_to_stderr_too(bag, tmp_path):
    """The fork server is started before the command line is read, and its workers inherit its
    stdout: with --json that is stderr already."""
    import os

    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import os, sys\n"
        "if any('forkserver' in a for a in getattr(sys, 'orig_argv', [])):\n"
        "    os.write(1, b'the fork server says hello\\n')\n"
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])),
    }
    spec = ROOT / "pipelines/so100_ros2.toml"
    args = ["convert", bag, "--pipeline", spec, "--out", tmp_path / "o", "-w", "2", "--json"]
    proc = procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["workers"] == 2
    assert "the fork server says hello" in proc.stderr
