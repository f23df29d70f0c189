"""LeRobot v3.0 datasets written in the on-disk format, and every mismatch reported by name."""

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vla0_data import Vla0Error
from vla0_data.config.pipeline import ActionSpec, PipelineSpec, VectorSpec
from vla0_data.sources import open_recording
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import camera_image, camera_index

LENGTHS = (30, 37, 25)


def episodes(size=(96, 64)):
    rng = np.random.default_rng(0)
    out, base = [], 0
    for e, n in enumerate(LENGTHS):
        imgs = {
            "observation.images.front": np.stack([camera_image(base + i, size) for i in range(n)]),
            "observation.images.wrist": np.stack([camera_image(base + i, size, 1) for i in range(n)]),
        }
        out.append(EpisodeData(rng.normal(size=(n, 6)), rng.normal(size=(n, 6)), imgs, f"task {e % 2}"))
        base += n
    return out


@pytest.fixture(scope="module")
def source_episodes():
    return episodes()


@pytest.mark.parametrize(
    ("codec", "mode"), [("h264", "video"), ("mpeg4", "video"), ("av1", "video"), ("png", "image")]
)
def test_v30_round_trip(tmp_path, source_episodes, codec, mode):
    root = write_lerobot_v3(
        tmp_path / "ds", source_episodes, codec=codec if mode == "video" else "h264", image_mode=mode
    )
    rec = open_recording(root)
    assert rec.problems() == []
    eps = rec.episodes()
    assert [e.n_frames for e in eps] == list(LENGTHS)
    base = 0
    for ep, src in zip(eps, source_episodes, strict=True):
        frames = list(ep.frames())
        assert [camera_index(f.images["front"]) for f in frames] == list(range(base, base + len(frames)))
        assert [camera_index(f.images["wrist"]) for f in frames] == list(range(base, base + len(frames)))
        assert np.allclose(np.stack([f.action for f in frames]), src.actions.astype(np.float32))
        assert ep.task == src.task
        base += len(frames)


def test_next_state_and_delta_actions(tmp_path, source_episodes):
    root = write_lerobot_v3(tmp_path / "ds", source_episodes)
    rec = open_recording(root)
    spec = PipelineSpec(state=VectorSpec("observation.state"), action=ActionSpec("delta"))
    ep = rec.episodes(spec)[0]
    s = source_episodes[0].states.astype(np.float32).astype(np.float64)
    assert np.allclose(ep.actions(), s[1:] - s[:-1])
    assert ep.drops.to_dict() == {"action": {"no_next_state": 1}}
    assert ep.action_names[0] == "d_s0"


def _mutate(root, fn):
    p = root / "data/chunk-000/file-000.parquet"
    pq.write_table(fn(pq.read_table(p)), p)


def test_mismatches_are_reported_by_name(tmp_path, source_episodes):
    root = write_lerobot_v3(tmp_path / "ds", source_episodes)

    def to_float64(t):
        col = t.column("observation.state").combine_chunks()
        f64 = pa.FixedSizeListArray.from_arrays(col.values.cast(pa.float64()), 6)
        return t.set_column(t.schema.get_field_index("observation.state"), "observation.state", f64)

    _mutate(root, to_float64)
    _mutate(root, lambda t: t.drop_columns(["action"]).slice(0, t.num_rows - 2))
    info = json.loads((root / "meta/info.json").read_text())
    info["total_episodes"] = 5
    (root / "meta/info.json").write_text(json.dumps(info))
    (root / "videos/observation.images.wrist/chunk-000/file-000.mp4").unlink()
    problems = open_recording(root).problems()
    text = "\n".join(problems)
    assert "declares total_episodes=5, meta lists 3 episodes" in text
    assert "feature 'observation.state': declared float32, stored as double" in text
    assert "feature 'action' declared in info.json is not a column" in text
    assert "declares total_frames=92, the data files hold 90 rows" in text
    assert "video for 'observation.images.wrist' is missing" in text


def test_strict_refuses_and_lenient_skips(tmp_path, source_episodes):
    root = write_lerobot_v3(tmp_path / "ds", source_episodes)
    (root / "videos/observation.images.wrist/chunk-000/file-000.mp4").unlink()
    rec = open_recording(root)
    with pytest.raises(Vla0Error, match=r"video for 'observation\.images\.wrist' is missing"):
        rec.episodes()
    spec = rec.default_spec()
    only_front = PipelineSpec(
        cameras=tuple(c for c in spec.cameras if c.name == "front"), state=spec.state, action=spec.action
    )
    assert [e.n_frames for e in rec.episodes(only_front)] == list(LENGTHS)


def test_missing_metadata_is_named(tmp_path, source_episodes):
    root = write_lerobot_v3(tmp_path / "ds", source_episodes)
    shutil.rmtree(root / "meta/episodes")
    with pytest.raises(Vla0Error, match="no episode metadata under meta/episodes"):
        open_recording(root)
    (root / "meta/info.json").write_text("{")
    with pytest.raises(Vla0Error, match=r"info\.json: not valid JSON"):
        open_recording(root)
    (root / "meta/info.json").write_text(json.dumps({"codebase_version": "v1.6", "fps": 30, "features": {}}))
    with pytest.raises(Vla0Error, match=r"codebase_version 'v1\.6' is not supported"):
        open_recording(root)


def test_unknown_feature_lists_what_exists(tmp_path, source_episodes):
    rec = open_recording(write_lerobot_v3(tmp_path / "ds", source_episodes))
    with pytest.raises(
        Vla0Error, match=r"feature\(s\) \['observation.joints'\] not in info.json; it has \['action'"
    ):
        rec.episodes(PipelineSpec(state=VectorSpec("observation.joints")))


@pytest.mark.parametrize("declared", [30, 15])
def test_timestamps_at_another_rate_than_fps_are_named_and_read_row_by_row(
    tmp_path, source_episodes, declared
):
    """The rows were written at 15 Hz under a declared 30 fps (they would read as every other tick
    dropped: no whole chunk) or at 30 Hz under a declared 15: inspect names the file, reading
    warns once and takes each row as one frame at the declared fps."""
    from vla0_data.errors import Vla0Warning

    recorded = 15 if declared == 30 else 30
    root = write_lerobot_v3(tmp_path / "ds", source_episodes, fps=recorded, image_mode="image")
    info = json.loads((root / "meta/info.json").read_text())
    (root / "meta/info.json").write_text(json.dumps({**info, "fps": declared}))
    rec = open_recording(root)
    assert rec.problems() == [
        f"data/chunk-000/file-000.parquet: the first episode's timestamps advance at {recorded} Hz, "
        f"info.json declares fps {declared} (its rows are read as frames at {declared} fps)"
    ]
    with pytest.warns(
        Vla0Warning, match=f"advance at {recorded} Hz, info.json declares fps {declared}"
    ) as told:
        eps = rec.episodes()
        assert [e.n_frames for e in eps] == list(LENGTHS)
        assert all(np.array_equal(e.ticks(), np.arange(e.n_frames)) for e in eps)
        assert [len(list(e.frames())) for e in eps] == list(LENGTHS)
    assert sum("advance at" in str(w.message) for w in told) == 1
    assert all(not e.drops.to_dict() for e in eps)
