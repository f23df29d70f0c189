"""Assembly: parts (rows without the stats-dependent columns) into shards of equal row counts."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vla0_data import ActionCodec, ActionStats
from vla0_data.convert.assemble import ROW_GROUP, plan_shards, write_shard
from vla0_data.core.prompt import completion_messages, prompt_messages
from vla0_data.shards.schema import LATE, part_schema, row_schema

H, D = 4, 3


def _part(path, rows: int, seed: int) -> np.ndarray:
    """A part file of ``rows`` rows in 64-row groups, as write_episode writes them; its chunks."""
    rng = np.random.default_rng(seed)
    chunks = rng.uniform(-1, 1, (rows, H, D))
    schema = part_schema(H, D)
    table = pa.Table.from_pylist(
        [
            {
                "images": [],
                "prompt": prompt_messages("sys", "task", n_images=0),
                "actions": c.tolist(),
                "action_pad": [False] * H,
                "state": [],
                "frame": i,
                "timestamp": i / 10,
                "log_time_ns": 1_700_000_000_000_000_000 + i,
                "task": "task",
                "source": f"src{seed}",
            }
            for i, c in enumerate(chunks)
        ],
        schema=schema,
    )
    pq.write_table(table, path, row_group_size=64)
    return chunks


def _datasets_features(horizon: int, dims: int):
    """The shard row as ``datasets.Features``, written out independently of ``row_schema``."""
    from datasets import Features, Image, List, Value

    messages = List(
        {"role": Value("string"), "content": List({"type": Value("string"), "text": Value("string")})}
    )
    return Features(
        {
            "images": List(Image()),
            "prompt": messages,
            "completion": messages,
            "action_text": Value("string"),
            "actions": List(List(Value("float64"), length=dims), length=horizon),
            "action_pad": List(Value("bool"), length=horizon),
            "state": List(Value("float64")),
            "episode": Value("int64"),
            "frame": Value("int64"),
            "timestamp": Value("float64"),
            "log_time_ns": Value("int64"),
            "task": Value("string"),
            "source": Value("string"),
        }
    )


@pytest.mark.parametrize(("horizon", "dims"), [(1, 1), (4, 3), (16, 6), (50, 14)])
def test_row_schema_is_what_datasets_builds_without_importing_it(horizon, dims):
    ours, theirs = row_schema(horizon, dims), _datasets_features(horizon, dims).arrow_schema
    assert ours.equals(theirs, check_metadata=True)
    assert ours.metadata == theirs.metadata  # byte for byte: it is written into every shard


def test_shards_add_the_late_columns_and_come_in_full_row_groups(tmp_path):
    assert set(LATE) <= set(row_schema(H, D).names)
    assert not set(LATE) & set(part_schema(H, D).names)
    sizes, ids = [1500, 1700, 1400], [7, 3, 11]  # episode ids need not follow the part order
    chunks = [_part(tmp_path / f"p{k}.parquet", n, k) for k, n in enumerate(sizes)]
    stats = ActionStats.from_array(np.concatenate(chunks).reshape(-1, D))
    codec = ActionCodec(stats, H, 1000)
    schema = row_schema(H, D)
    parts = [(tmp_path / f"p{k}.parquet", ids[k]) for k in range(3)]
    jobs = plan_shards(parts, tmp_path / "out", "train", schema, 1e9, stats.to_dict(), H, 1000)
    infos = [write_shard(j) for j in jobs]
    assert len(infos) == 16 and sum(i.rows for i in infos) == sum(sizes)
    assert max(i.rows for i in infos) - min(i.rows for i in infos) <= 1
    tables = []
    for info in infos:
        f = pq.ParquetFile(tmp_path / "out" / info.path)
        groups = [f.metadata.row_group(g).num_rows for g in range(f.num_row_groups)]
        assert groups[:-1] == [ROW_GROUP] * (len(groups) - 1) and 0 < groups[-1] <= ROW_GROUP
        tables.append(f.read())
    rows = pa.concat_tables(tables)
    assert rows.schema.names == schema.names
    all_chunks = np.concatenate(chunks)
    got = np.asarray(rows.column("actions").to_pylist())
    assert np.array_equal(got, all_chunks)  # every row once, in part order
    texts = rows.column("action_text").to_pylist()
    assert texts == codec.encode_batch(all_chunks)
    assert rows.column("completion").to_pylist() == [completion_messages(t) for t in texts]
    expected_ids = [i for i, n in zip(ids, sizes, strict=True) for _ in range(n)]
    assert rows.column("episode").to_pylist() == expected_ids
    assert rows.column("frame").to_pylist() == [f for n in sizes for f in range(n)]


def test_columns_built_from_buffers_are_pyarrows_own(tmp_path):
    """The writer's columns equal pyarrow's conversion of the same values, nulls included, and
    so write the same parquet bytes."""
    import io

    from vla0_data.io.arrow import array, table, to_numpy

    rng = np.random.default_rng(3)
    schema = row_schema(H, D)
    rows = []
    for i in range(70):
        n_img = i % 3
        rows.append(
            {
                "images": [{"bytes": rng.bytes(i), "path": None if i % 2 else f"p{i}"}] * n_img,
                "prompt": prompt_messages("sys", "tâche ✓" * (i % 4), n_images=n_img),
                "completion": completion_messages(" ".join(map(str, range(i)))),
                "action_text": None if i == 5 else str(i),
                "actions": rng.normal(size=(H, D)).tolist(),
                "action_pad": [bool(b) for b in rng.integers(0, 2, H)],
                "state": rng.normal(size=i % 5).tolist(),
                "episode": None if i == 9 else i,
                "frame": i,
                "timestamp": i / 7,
                "log_time_ns": None if i % 3 else i * 10**15,
                "task": "",
                "source": None if i == 3 else "s",
            }
        )
    ours = table({f.name: [r[f.name] for r in rows] for f in schema}, schema)
    theirs = pa.Table.from_pylist(rows, schema=schema)
    for f in schema:
        col = ours.column(f.name).chunk(0)
        col.validate(full=True)
        assert col.equals(theirs.column(f.name).chunk(0)), f.name
        assert col.null_count == theirs.column(f.name).null_count, f.name
    a, b = io.BytesIO(), io.BytesIO()
    pq.write_table(ours, a)
    pq.write_table(theirs, b)
    assert a.getvalue() == b.getvalue()
    chunks = rng.normal(size=(70, H, D))
    from_numpy = array(chunks, schema.field("actions").type)
    assert from_numpy.equals(pa.array(chunks.tolist(), type=schema.field("actions").type))
    sliced = pa.chunked_array([from_numpy.slice(3, 10), from_numpy.slice(40, 5)])
    assert np.array_equal(to_numpy(sliced), np.concatenate([chunks[3:13], chunks[40:45]]))


def test_a_conversion_imports_neither_pandas_nor_datasets(tmp_path):
    """0.6 s and 0.8 s of start-up that no step of the writer needs (pyarrow imports pandas
    on its first ``pa.array`` call)."""
    from tests import procs
    from tests.conftest import ROOT

    code = (
        "from vla0_data.config.pipeline import PipelineSpec\n"
        "from vla0_data.convert.run import convert\n"
        f"spec = PipelineSpec.load({str(ROOT / 'pipelines/so100_ros2.toml')!r})\n"
        f"convert([{str(ROOT / 'examples/data/sim/ros2/episode_0')!r}], spec, {str(tmp_path / 'o')!r})\n"
    )
    assert procs.imported_after(code, ("pandas", "datasets", "pyarrow.compute")) == []
