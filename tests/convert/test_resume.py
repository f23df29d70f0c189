"""What an interrupted or damaged conversion leaves, and how the next run picks it up: killed while
writing the manifest, parts damaged in ``.work``, a disk that fills, ``--overwrite`` on a folder
that is not a conversion's."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert import run as convert_run
from vla0_data.convert.run import convert
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.5)
CLI = [sys.executable, "-m", "vla0_data"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> list[str]:
    root = tmp_path_factory.mktemp("rec")
    cfg = SynthConfig(duration_s=1.5, image_size=(64, 48))
    return [str(write_ros2_bag(root / "ep0", cfg)), str(write_ros1_bag(root / "ep1.bag", cfg))]


@pytest.fixture(scope="module")
def reference(bags, tmp_path_factory) -> Path:
    return convert(bags, SPEC, tmp_path_factory.mktemp("ref") / "out").out_dir


def _same_output(out: Path, reference: Path) -> None:
    assert (out / "manifest.json").read_bytes() == (reference / "manifest.json").read_bytes()
    names = sorted(p.name for p in (reference / "data").iterdir())
    assert sorted(p.name for p in (out / "data").iterdir()) == names
    for name in names:
        assert (out / "data" / name).read_bytes() == (reference / "data" / name).read_bytes(), name
    top = sorted(p.name for p in reference.iterdir())
    assert sorted(p.name for p in out.iterdir()) == top  # nothing else: no .work, no .tmp, no lock
    for name in top:
        if name != "data":
            assert (out / name).read_bytes() == (reference / name).read_bytes(), name


# A conversion that stops for a minute just before its manifest's temporary file is renamed: the
# test kills it there, as a kill -9 during the write would.
_SLOW_MANIFEST = """
import sys, time
from pathlib import Path
import vla0_data.io.durable as durable
real = durable.replace_durably
def slow(tmp, dst):
    if Path(dst).name == "manifest.json":
        print("writing", Path(tmp).name, flush=True)
        time.sleep(120)
    real(tmp, dst)
durable.replace_durably = slow
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
convert(sys.argv[3:], PipelineSpec.load(sys.argv[1]), sys.argv[2])
"""


def test_kill_9_while_the_manifest_is_written_leaves_a_folder_the_rerun_finishes(bags, reference, tmp_path):
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", _SLOW_MANIFEST, str(spec_path), str(out), *bags]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, start_new_session=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        said = proc.stdout.readline().split()
        deadline = time.time() + 60
        temps = []
        while time.time() < deadline and not temps:  # poll for the temporary manifest
            temps = list(out.glob(".manifest.json.*.tmp"))
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        procs.kill_group(proc.pid)
    assert said[:1] == ["writing"], said
    # the name the folder check knows: .NAME.HOST.PID.tmp, PID the writer's
    name = f".manifest.json.{socket.gethostname().replace(os.sep, '_')}.{proc.pid}.tmp"
    assert [t.name for t in temps] == [name] == said[1:]
    assert not (out / "manifest.json").exists() and (out / ".work").is_dir()
    r = procs.run([*CLI, "convert", *bags, "-p", spec_path, "--out", out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "resumed:" in r.stdout
    _same_output(out, reference)


def test_overwrite_deletes_nothing_in_a_folder_it_refuses(bags, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _stop_before_assembly(monkeypatch)
    with pytest.raises(_Stop):
        convert(bags, SPEC, out)
    monkeypatch.undo()
    parts = sorted(p.name for p in (out / ".work").iterdir())
    (out / "notes.txt").write_text("mine")
    with pytest.raises(Vla0Error, match="not empty and holds no vla0-data conversion"):
        convert(bags, SPEC, out, overwrite=True)
    assert sorted(p.name for p in (out / ".work").iterdir()) == parts
    assert (out / "notes.txt").read_text() == "mine"


class _Stop(Exception):
    """Raised where the test stops a conversion."""


def _stop_before_assembly(monkeypatch) -> None:
    def stop(*args, **kwargs):
        raise _Stop

    monkeypatch.setattr(convert_run, "_assemble", stop)


def test_a_damaged_part_is_made_again_and_counted(bags, reference, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _stop_before_assembly(monkeypatch)
    with pytest.raises(_Stop):
        convert(bags, SPEC, out)
    monkeypatch.undo()
    parts = sorted((out / ".work").glob("ep-*.parquet"))
    assert len(parts) == 2
    flipped = bytearray(parts[0].read_bytes())
    flipped[len(flipped) // 2] ^= 0x10  # one bit, inside the rows
    parts[0].write_bytes(bytes(flipped))
    parts[1].write_bytes(parts[1].read_bytes()[:-100])  # cut short
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    r = procs.run([*CLI, "convert", *bags, "-p", spec_path, "--out", out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "re-made: 2 part(s)" in r.stdout, r.stdout
    _same_output(out, reference)


# A file-size limit (``ulimit -f``) that every write past it fails with EFBIG, as on a full disk:
# set from the start (the parts fail) or once the parts are written (the shards fail).
_FULL_DISK = """
import resource, sys
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert import run
spec = PipelineSpec.load(sys.argv[1])
def full():
    resource.setrlimit(resource.RLIMIT_FSIZE, (5000, resource.RLIM_INFINITY))
if sys.argv[3] == "parts":
    full()
else:
    assemble = run._assemble
    run._assemble = lambda *a: (full(), assemble(*a))[1]
run.convert(sys.argv[4:], spec, sys.argv[2])
"""


@pytest.mark.parametrize("phase", ["parts", "shards"])
def test_a_full_disk_leaves_no_temporary_file(bags, tmp_path, phase):
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", _FULL_DISK, spec_path, out, phase, *bags]
    r = procs.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode != 0 and "File too large" in r.stderr, r.stderr[-2000:]
    assert (out / ".work" / "fingerprint").is_file()  # it got as far as writing
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
