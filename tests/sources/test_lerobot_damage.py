"""Damaged LeRobot files (truncated, bytes flipped, page checksums that fail): one line naming
the file, exit 2, in every command that reads a dataset."""

from __future__ import annotations

import shutil
import struct
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests import procs
from tests.cli.test_cli import assert_one_line_error
from vla0_data import Vla0Error
from vla0_data.sources import open_recording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import camera_image

TASKS = "meta/tasks.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
DATA = "data/chunk-000/file-000.parquet"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    rng = np.random.default_rng(0)
    imgs = {"observation.images.front": np.stack([camera_image(i, (32, 24)) for i in range(12)])}
    data = EpisodeData(rng.normal(size=(12, 2)), rng.normal(size=(12, 2)), imgs, "pick")
    return write_lerobot_v3(tmp_path_factory.mktemp("lr") / "ds", [data, data], fps=10, image_mode="image")


def truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def flip_footer(path):
    """16 bytes flipped at the start of the footer (the file's thrift-encoded metadata: its
    version and schema; a flip among the column statistics further on can go unnoticed)."""
    b = bytearray(path.read_bytes())
    n = struct.unpack("<I", b[-8:-4])[0]
    start = len(b) - 8 - n
    for i in range(start, start + 16):
        b[i] ^= 0xFF
    path.write_bytes(bytes(b))


def flip_page_header(path):
    """Bytes flipped in the first page header, just after the leading magic."""
    b = bytearray(path.read_bytes())
    for i in range(4, 12):
        b[i] ^= 0xFF
    path.write_bytes(bytes(b))


def damaged(dataset, tmp_path, rel, damage):
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    damage(root / rel)
    return root


def read_everything(root):
    """Every frame of every episode; a damaged data file's episodes are left out and named in
    ``problems()`` (``strict`` refuses them), as for any unreadable episode: raised here too."""
    rec = open_recording(root)
    for ep in rec.episodes():
        list(ep.frames())
    if rec.problems():
        raise Vla0Error("; ".join(rec.problems()))
    return rec


CASES = [
    (TASKS, truncate),
    (TASKS, flip_footer),
    (EPISODES, truncate),
    (EPISODES, flip_footer),
    (DATA, truncate),
    (DATA, flip_footer),
    (DATA, flip_page_header),
]


@pytest.mark.parametrize(("rel", "damage"), CASES, ids=lambda c: getattr(c, "__name__", c))
def test_damaged_parquet_is_one_error_naming_the_file(dataset, tmp_path, rel, damage):
    root = damaged(dataset, tmp_path, rel, damage)
    with pytest.raises(Vla0Error) as e:
        read_everything(root)
    msg = str(e.value)
    assert str(root / rel) in msg and "damaged" in msg and "\n" not in msg, msg


def test_page_checksums_are_verified(dataset, tmp_path):
    """A data file written with page checksums and one value byte flipped: the flip is found
    (without checksums it would read as another number)."""
    root = tmp_path / "ds"
    shutil.copytree(dataset, root)
    path = root / DATA
    table = pq.read_table(path)
    pq.write_table(table, path, write_page_checksum=True, compression="none")
    read_everything(root)  # sound as written
    meta = pq.ParquetFile(path).metadata
    col = next(
        meta.row_group(0).column(i)
        for i in range(meta.num_columns)
        if meta.row_group(0).column(i).path_in_schema == "timestamp"
    )
    b = bytearray(path.read_bytes())
    b[col.data_page_offset + col.total_compressed_size - 3] ^= 0x10  # inside the last value
    path.write_bytes(bytes(b))
    with pytest.raises(Vla0Error, match=r"data/chunk-000/file-000\.parquet: damaged data file.*CRC"):
        read_everything(root)


def cli(*args, cwd):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


COMMANDS = {
    "inspect": lambda root, out: ["inspect", root],
    "stats": lambda root, out: ["stats", root, "-w", "1"],
    "convert": lambda root, out: ["convert", root, "-o", out, "-w", "1"],
    "export": lambda root, out: ["export", root, "-o", out, "-w", "1"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize(
    ("rel", "damage"), [(TASKS, truncate), (EPISODES, flip_footer)], ids=["tasks", "episodes"]
)
def test_every_command_names_the_damaged_meta_file(dataset, tmp_path, command, rel, damage):
    root = damaged(dataset, tmp_path, rel, damage)
    proc = cli(*COMMANDS[command](root, tmp_path / "out"), cwd=tmp_path)
    assert_one_line_error(proc, str(root / rel), "damaged")
