"""The console script's entry: the pool it starts early, the exit it takes, warnings in workers."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import __version__
from vla0_data.cli.entry import pool_size
from vla0_data.runner.engine import usable_cpus
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SCRIPT = Path(sys.executable).with_name("vla0-data")


def py(code: str) -> procs.subprocess.CompletedProcess:
    return procs.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize(
    "argv,size",
    [
        (["convert", "bag", "--out", "o"], "all"),
        (["export", "bag", "--out", "o"], "all"),
        (["convert", "bag", "--workers", "1"], 0),
        (["convert", "bag", "--workers", "3"], 3),
        (["convert", "bag", "--workers=4"], 4),
        (["convert", "bag", "--workers=1"], 0),
        (["export", "bag", "-w", "2"], 2),
        (["convert", "bag", "--workers", "two"], 0),  # the parser's to refuse, not a pool's
        (["convert", "--help"], 0),
        (["convert", "bag", "--engine", "ray"], 0),
        (["stats", "bag"], 0),
        ([], 0),
    ],
)
def test_the_pool_started_before_parsing_is_the_one_the_command_will_ask_for(argv, size):
    expected = (usable_cpus() if usable_cpus() > 1 else 0) if size == "all" else size
    assert pool_size(argv) == expected


WATCHED = (
    "av",
    "pyarrow.parquet",
    "vla0_data.convert.assemble",
    "vla0_data.convert.tasks",
    "vla0_data.export.episode",
    "vla0_data.export.run",
)


@pytest.mark.parametrize(
    "command,preloaded",
    [
        ("export", ["av", "pyarrow.parquet", "vla0_data.export.episode"]),
        ("convert", ["pyarrow.parquet", "vla0_data.convert.assemble", "vla0_data.convert.tasks"]),
    ],
)
def test_each_commands_workers_start_with_its_own_task_modules_and_not_the_others(command, preloaded):
    """Export's workers encode with PyAV: imported once in the fork server, not in each worker's
    first episode. Neither pipeline's fork server imports the other's modules (nor export's
    planning, which its workers never run): each of them delays the first worker."""
    proc = py(
        "from vla0_data.cli.entry import start_server_for\n"
        "from vla0_data.runner.engine import new_pool\n"
        "if __name__ == '__main__':\n"
        f"    start_server_for([{command!r}, 'bag', '--workers', '2'])\n"
        "    pool = new_pool(1)\n"
        f'    print(pool.submit(eval, "sorted(m for m in {WATCHED!r} '
        "if m in __import__('sys').modules)\").result())\n"
        "    pool.shutdown()\n"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == str(preloaded)


def test_the_export_package_loads_its_run_on_first_use():
    proc = py(
        "import sys, vla0_data.export as e\n"
        "print('vla0_data.export.run' in sys.modules, e.export.__module__, e.ExportOptions().crf)"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "vla0_data.export.run", "30"]


def test_the_exit_keeps_the_code_and_the_output_and_runs_every_later_handler():
    proc = py(
        "import atexit\n"
        "from vla0_data.cli import entry\n"
        "state = entry._exit_after_handlers()\n"
        "atexit.register(print, 'a later handler ran')\n"
        "print('buffered output', end='')\n"
        "state.code = 3\n"
    )
    assert proc.returncode == 3, proc.stderr
    assert proc.stdout == "buffered outputa later handler ran\n"


def test_an_exit_handler_registered_before_the_command_is_not_skipped():
    proc = py(
        "import atexit, sys\n"
        "atexit.register(print, 'registered at start-up')\n"
        "sys.argv = ['vla0-data', '--version']\n"
        "from vla0_data.cli.entry import main\n"
        "main()\n"
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [f"vla0-data {__version__}", "registered at start-up"]


def test_the_console_script_exits_with_the_commands_code(tmp_path):
    ok = procs.run([SCRIPT, "--version"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and ok.stdout.startswith("vla0-data "), ok.stderr
    bad = procs.run(
        [SCRIPT, "convert", tmp_path / "missing", "--out", tmp_path / "o"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and bad.stderr.startswith("vla0-data: error: "), bad.stderr


@pytest.mark.parametrize("how", ["script", "module"])
def test_warnings_from_workers_read_as_ours(tmp_path, how):
    bag = write_ros2_bag(tmp_path / "whole" / "rec", SynthConfig(duration_s=12.0, image_size=(32, 24)))
    killed = tmp_path / "killed" / "rec"
    shutil.copytree(bag, killed)
    (killed / "metadata.yaml").unlink()  # every process that opens it warns
    cmd = [SCRIPT] if how == "script" else [sys.executable, "-m", "vla0_data"]
    proc = procs.run(
        [
            *cmd,
            "convert",
            killed,
            "-p",
            ROOT / "pipelines/so100_ros2.toml",
            "--out",
            tmp_path / "o",
            "-w",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "metadata.yaml" in ln]
    # said once, though the command and both workers open the bag
    assert len(lines) == 1 and lines[0].startswith("vla0-data: warning: "), proc.stderr
    assert "Vla0Warning" not in proc.stderr


def test_a_command_started_with_its_standard_streams_closed_runs(tmp_path):
    """``2>&-`` (or a bare daemon) leaves Python a None stream: the first progress line or
    warning ended the command in an AttributeError. The stream is opened on the null device."""
    import json
    import shlex

    bag = write_ros2_bag(tmp_path / "b", SynthConfig(duration_s=1.0, image_size=(64, 48)))
    base = f"{shlex.quote(str(SCRIPT))} convert {bag} -p {ROOT / 'pipelines/so100_ros2.toml'} -w 1"
    no_stderr = procs.run(
        ["bash", "-c", f"{base} --out {tmp_path / 'a'} --json 2>&- <&-"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert no_stderr.returncode == 0 and json.loads(no_stderr.stdout)["workers"] == 1
    neither = procs.run(["bash", "-c", f"{base} --out {tmp_path / 'c'} >&- 2>&-"], timeout=300)
    assert neither.returncode == 0 and (tmp_path / "c" / "manifest.json").is_file()
