"""An export killed in any phase resumes from the episodes it had encoded, to the dataset an
uninterrupted run writes, byte for byte; no file is ever left half-written under its final name."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.errors import Vla0Error
from vla0_data.export import ExportOptions, export
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0)
OPTIONS = ExportOptions(video="libx264")


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> list[str]:
    root = tmp_path_factory.mktemp("rec")
    return [
        str(write_ros2_bag(root / "a", SynthConfig(duration_s=1.0, image_size=(96, 64), seed=1))),
        str(write_ros1_bag(root / "b.bag", SynthConfig(duration_s=1.5, image_size=(96, 64), seed=2))),
        str(write_ros2_bag(root / "c", SynthConfig(duration_s=1.0, image_size=(96, 64), seed=3))),
    ]


@pytest.fixture(scope="module")
def reference(bags, tmp_path_factory) -> Path:
    return export(bags, SPEC, tmp_path_factory.mktemp("ref") / "ds", OPTIONS, workers=1).out_dir


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# An export that stops for two minutes at one point of one phase (the test kills it there):
# after its second episode is encoded; after the second episode is added to the dataset files
# (open, so under their temporary names); just before the report, written last, is renamed.
_STOPPING = """
import json, sys, time
from pathlib import Path
phase = sys.argv[1]

def stop():
    print("stopped", flush=True)
    time.sleep(120)

if phase == "encode":
    import vla0_data.export.run as run
    real, done = run.export_episode, []
    def export_episode(task):
        doc = real(task)
        done.append(task)
        if len(done) == 2:
            stop()
        return doc
    run.export_episode = export_episode
elif phase == "assemble":
    from vla0_data.export.lerobot_v3_writer import DatasetWriter
    real = DatasetWriter.add
    def add(self, *args, **kwargs):
        real(self, *args, **kwargs)
        if len(self._episodes) == 2:
            stop()
    DatasetWriter.add = add
else:
    import vla0_data.io.durable as durable
    real = durable.replace_durably
    def replace_durably(tmp, dst):
        if Path(dst).name == "vla0_export.json":
            stop()
        real(tmp, dst)
    durable.replace_durably = replace_durably
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.export import ExportOptions, export
spec = PipelineSpec.load(sys.argv[2])
export(sys.argv[4:], spec, sys.argv[3], ExportOptions(video="libx264"), workers=1)
"""


def _killed_in(phase: str, bags: list[str], out: Path, tmp_path: Path) -> None:
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    cmd = [sys.executable, "-c", _STOPPING, phase, str(spec_path), str(out), *bags]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, start_new_session=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        procs.kill_group(proc.pid)
    assert line == "stopped", f"the export ended before the {phase} phase's stop"


@pytest.mark.parametrize(("phase", "kept"), [("encode", 2), ("assemble", 3), ("report", 3)])
def test_an_export_killed_in_each_phase_resumes_to_the_same_dataset(bags, reference, tmp_path, phase, kept):
    out = tmp_path / "ds"
    _killed_in(phase, bags, out, tmp_path)
    assert not (out / "meta/vla0_export.json").exists()
    if phase == "assemble":  # the files being filled lie under temporary names only
        assert list((out / "data").rglob(".*.tmp")) and list((out / "videos").rglob(".*.tmp"))
        assert not list((out / "data").rglob("*.parquet")) and not list((out / "videos").rglob("*.mp4"))
    r = export(bags, SPEC, out, OPTIONS, workers=1)
    assert r.resumed == kept
    assert _files(out) == _files(reference)


def test_a_damaged_episode_file_is_encoded_again(bags, reference, tmp_path):
    out = tmp_path / "ds"
    _killed_in("assemble", bags, out, tmp_path)
    video = sorted((out / ".work").glob("ep-*.cam0.mp4"))[0]
    video.write_bytes(video.read_bytes()[:-50])
    r = export(bags, SPEC, out, OPTIONS, workers=1)
    assert r.resumed == 2
    assert _files(out) == _files(reference)


def test_an_unfinished_export_of_other_options_is_not_resumed(bags, tmp_path):
    out = tmp_path / "ds"
    _killed_in("encode", bags, out, tmp_path)
    with pytest.raises(Vla0Error, match="unfinished export of other sources or options"):
        export(bags, SPEC, out, ExportOptions(video="libx264", crf=20), workers=1)
    assert json.loads(sorted((out / ".work").glob("ep-*.json"))[0].read_text())["rows"] > 0  # kept


# A file-size limit (``ulimit -f``: every write past it fails, as on a full disk) set when the
# assembly starts, just above the largest episode video or part: the dataset's video, which joins
# them, cannot be written.
_FULL_AT_ASSEMBLY = """
import resource, sys
from pathlib import Path
from vla0_data.export.lerobot_v3_writer import DatasetWriter
real = DatasetWriter.__post_init__
def full(self):
    work = Path(sys.argv[2]) / ".work"
    biggest = max(p.stat().st_size for p in work.iterdir() if p.suffix in (".mp4", ".parquet"))
    resource.setrlimit(resource.RLIMIT_FSIZE, (biggest + 1, resource.RLIM_INFINITY))
    real(self)
DatasetWriter.__post_init__ = full
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.export import ExportOptions, export
export(sys.argv[3:], PipelineSpec.load(sys.argv[1]), sys.argv[2], ExportOptions(video="libx264"), workers=1)
"""


def test_a_full_disk_during_assembly_leaves_no_file_half_written(bags, reference, tmp_path):
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "ds"
    cmd = [sys.executable, "-c", _FULL_AT_ASSEMBLY, spec_path, out, *bags]
    r = procs.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode != 0 and "File too large" in r.stderr, r.stderr[-2000:]
    outside_work = [p for p in out.rglob("*") if p.is_file() and ".work" not in p.parts]
    assert not [p for p in outside_work if p.suffix in (".mp4", ".parquet", ".tmp")], outside_work
    assert export(bags, SPEC, out, OPTIONS, workers=1).resumed == 3
    assert _files(out) == _files(reference)
