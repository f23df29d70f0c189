"""Paths that are not plain files: a FIFO where a recording or one of its files should be (opening
it would block forever), a NUL byte in a path, a symlink loop. Each is one line, exit 2; the
commands run under a timeout that fails the test instead of hanging the suite."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from tests import procs
from tests.cli.test_cli import assert_one_line_error
from vla0_data import Vla0Error
from vla0_data.io.paths import check_readable
from vla0_data.sources import open_recording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import SynthConfig, camera_image, write_ros2_bag

TIMEOUT = 90.0  # a command that blocks on a FIFO never ends: this fails the test instead


def cli(*args, cwd):
    try:
        return procs.run(
            [sys.executable, "-m", "vla0_data", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=cwd,
            timeout=TIMEOUT,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"vla0-data {' '.join(map(str, args))} hung for {TIMEOUT:.0f} s (killed)")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    imgs = {"observation.images.front": np.stack([camera_image(i, (32, 24)) for i in range(6)])}
    data = EpisodeData(np.zeros((6, 2)), np.zeros((6, 2)), imgs, "pick")
    return write_lerobot_v3(tmp_path_factory.mktemp("lr") / "ds", [data], fps=10, image_mode="image")


def commands(src, out):
    return {"inspect": ["inspect", src], "convert": ["convert", src, "-o", out, "-w", "1"]}


def fifo_recording(tmp_path, dataset, where):
    """A FIFO (with no writer: opening it to read blocks) as the recording or one of its files."""
    if where in ("bag", "mcap"):
        path = tmp_path / f"rec.{where}"
        os.mkfifo(path)
        return path, path
    if where == "bag folder storage":
        bag = write_ros2_bag(tmp_path / "bag", SynthConfig(duration_s=0.5, image_size=(32, 24)))
        store = next(bag.glob("*.mcap"))
        store.unlink()
        os.mkfifo(store)
        return bag, store
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    rel = {
        "lerobot data": "data/chunk-000/file-000.parquet",
        "lerobot tasks": "meta/tasks.parquet",
        "lerobot episodes": "meta/episodes/chunk-000/file-000.parquet",
        "lerobot info.json": "meta/info.json",
    }[where]
    (root / rel).unlink()
    os.mkfifo(root / rel)
    return root, root / rel


WHERE = [
    "bag",
    "mcap",
    "bag folder storage",
    "lerobot data",
    "lerobot tasks",
    "lerobot episodes",
    "lerobot info.json",
]


@pytest.mark.parametrize("command", ["inspect", "convert"])
@pytest.mark.parametrize("where", WHERE)
def test_a_fifo_is_refused_and_never_hangs(tmp_path, dataset, command, where):
    src, fifo = fifo_recording(tmp_path, dataset, where)
    proc = cli(*commands(src, tmp_path / "out")[command], cwd=tmp_path)
    assert_one_line_error(proc, str(fifo), "a FIFO, not a regular file")


def test_a_symlink_loop_is_one_line(tmp_path, dataset):
    loop = tmp_path / "loop.bag"
    loop.symlink_to(tmp_path / "loop.bag")
    for command in ("inspect", "convert"):
        proc = cli(*commands(loop, tmp_path / "out")[command], cwd=tmp_path)
        assert_one_line_error(proc, str(loop), "symlink loop")
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    data = root / "data/chunk-000/file-000.parquet"
    data.unlink()
    data.symlink_to(data)
    proc = cli("inspect", root, cwd=tmp_path)
    assert_one_line_error(proc, "symlink loop")


def test_a_nul_byte_in_a_path_template_is_one_line(tmp_path, dataset):
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    info = json.loads((root / "meta/info.json").read_text())
    info["data_path"] = "data/chunk-{chunk_index:03d}/file\u0000-{file_index:03d}.parquet"
    (root / "meta/info.json").write_text(json.dumps(info))
    for command in ("inspect", "convert"):
        proc = cli(*commands(root, tmp_path / "out")[command], cwd=tmp_path)
        assert_one_line_error(proc, "info.json", "'data_path'", "NUL byte")


def test_a_nul_byte_in_a_recording_path_is_one_error(tmp_path):
    with pytest.raises(Vla0Error, match="NUL byte"):
        open_recording(f"{tmp_path}/a\0b.bag")
    with pytest.raises(Vla0Error, match="NUL byte"):
        check_readable(f"{tmp_path}/a\0b.json")
