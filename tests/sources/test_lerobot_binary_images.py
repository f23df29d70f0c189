"""LeRobot image features stored as plain binary (the encoded PNG/JPEG bytes themselves) instead of
LeRobot's struct of bytes and path: read like the struct."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vla0_data.sources import open_recording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import camera_image, camera_index


def _dataset(root):
    n = 12
    images = np.stack([camera_image(i, (64, 48)) for i in range(n)])
    ep = EpisodeData(
        actions=np.linspace(0, 1, n * 3).reshape(n, 3),
        states=np.linspace(1, 2, n * 3).reshape(n, 3),
        images={"observation.images.front": images},
        task="pick",
    )
    return write_lerobot_v3(root, [ep], fps=10, image_mode="image")


def _as_binary(root):
    """Rewrite every data file with each image column as its bytes (binary), nothing else changed."""
    for f in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(f)
        for i, field in enumerate(table.schema):
            if pa.types.is_struct(field.type):
                column = table.column(i).combine_chunks().field("bytes")
                table = table.set_column(i, pa.field(field.name, pa.binary()), column)
        pq.write_table(table, f)


def _frames(root):
    rec = open_recording(root)
    try:
        (ep,) = rec.episodes(rec.default_spec())
        return [
            (f.index, {k: camera_index(v) for k, v in f.images.items()}, f.action) for f in ep.frames()
        ], rec
    finally:
        rec.close()


def test_binary_image_columns_read_like_structs(tmp_path):
    struct_root = _dataset(tmp_path / "struct")
    binary_root = _dataset(tmp_path / "binary")
    _as_binary(binary_root)
    assert pa.types.is_binary(
        pq.read_schema(next((binary_root / "data").rglob("*.parquet"))).field("observation.images.front").type
    )
    want, _ = _frames(struct_root)
    got, rec = _frames(binary_root)
    assert len(got) == len(want) == 12
    for (i, imgs, a), (j, imgs2, a2) in zip(got, want, strict=True):
        assert i == j and imgs == imgs2 and np.array_equal(a, a2)
    assert [f[1]["front"] for f in got] == list(range(12))
    assert not any("stored as binary" in p for p in rec.problems())
