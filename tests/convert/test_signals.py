"""SIGTERM stops a run as Ctrl-C does: pools shut down (no semaphore left to the resource
tracker, which would warn of it), no process left, one line saying why, exit 143 (130)."""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)


RAY = importlib.util.find_spec("ray") is not None


@pytest.mark.parametrize(
    ("sent", "code", "said", "engine"),
    [
        (signal.SIGTERM, 143, "terminated (SIGTERM)", "local"),
        (signal.SIGINT, 130, "interrupted (SIGINT)", "local"),
        # Ray's own failure handler for SIGTERM (a stack dump, exit 15) is not the command's
        *([(signal.SIGTERM, 143, "terminated (SIGTERM)", "ray")] if RAY else []),
    ],
)
def test_sigterm_shuts_the_pool_down_as_sigint_does(tmp_path, sent, code, said, engine):
    bag = write_ros2_bag(tmp_path / "long", SynthConfig(duration_s=60.0, image_size=(320, 240)))
    again = shutil.copytree(bag, tmp_path / "long-again")  # two sources: work for both workers
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "vla0_data", "convert", bag, again, "-p", spec_path, "--out", out]
    cmd += ["--workers", "2", "--engine", engine]
    env = {**os.environ, "PYTHONFAULTHANDLER": "1"}  # a stuck run shows its stacks (procs.dump_and_kill)
    proc = subprocess.Popen(
        list(map(str, cmd)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
        # a run in the background (nohup, CI) inherits SIGINT ignored, and Python then keeps
        # ignoring it: the run gets the handler a terminal's Ctrl-C meets
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None and not list((out / ".work").glob("ep-*")):
            time.sleep(0.05)
        if proc.poll() is not None:
            _, err = proc.communicate()
            raise AssertionError(f"the run ended (exit {proc.returncode}) before it wrote a part: {err}")
        if not list((out / ".work").glob("ep-*")):
            raise AssertionError(f"no part written in 120 s; the run's stacks:\n{procs.dump_and_kill(proc)}")
        time.sleep(0.1)  # inside the write phase, the pool busy
        assert proc.poll() is None, "the run ended before the signal: it needs more work to stop"
        proc.send_signal(sent)
        _, err = proc.communicate(timeout=60)  # to end-of-file: the resource tracker's stderr too
        deadline = time.time() + 30
        while time.time() < deadline and procs.session_members(proc.pid):
            time.sleep(0.1)
        assert procs.session_members(proc.pid) == [], "a process of the run outlived it"
    finally:
        procs.kill_group(proc.pid)
    assert "leaked semaphore" not in err and "resource_tracker" not in err, err
    assert proc.returncode == code, (proc.returncode, err)
    assert err.strip().splitlines()[-1] == f"vla0-data: error: {said}", err
