"""A message that carries a dataset row: the state array, the action array and bookkeeping
columns (episode, frame and global indices, task index, timestamp) side by side, one message per
frame, as some MCAP writers log a dataset. The suggestion splits it by field name, and the
conversion gives the vectors the same data gives when stored as a LeRobot dataset."""

import base64
import json

import numpy as np
import pyarrow.parquet as pq
from mcap.writer import Writer

from vla0_data.convert.run import convert
from vla0_data.sources import open_recording
from vla0_data.sources.suggest import suggest_spec
from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3
from vla0_data.testing.recordings import START_NS, _encode_image, camera_image

N, FPS = 40, 10


def _data():
    t = np.arange(N) / FPS
    state = np.stack([np.sin(t + k) for k in range(4)], axis=1)
    action = np.stack([np.cos(2 * t + k) for k in range(4)], axis=1)
    images = np.stack([camera_image(i, (32, 24)) for i in range(N)])
    return state, action, images


def _write_mcap(path, state, action, images):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        obj = json.dumps({"type": "object"}).encode()
        row = w.register_channel(
            "/dataset/row", "json", w.register_schema("lerobot.Frame", "jsonschema", obj)
        )
        cam = w.register_channel(
            "/camera/front", "json", w.register_schema("foxglove.CompressedImage", "jsonschema", obj)
        )
        for i in range(N):
            ns = START_NS + i * 10**9 // FPS
            stamp = {"sec": ns // 10**9, "nsec": ns % 10**9}
            body = {
                "episode_index": 0,
                "frame_index": i,
                "index": i,
                "task_index": 0,
                "timestamp": i / FPS,
                "observation.state": state[i].tolist(),
                "action": action[i].tolist(),
            }
            w.add_message(row, log_time=ns, publish_time=ns, data=json.dumps(body).encode(), sequence=2 * i)
            data, fmt, _ = _encode_image(images[i], "png")
            img = {
                "timestamp": stamp,
                "frame_id": "cam",
                "format": fmt,
                "data": base64.b64encode(data).decode(),
            }
            w.add_message(
                cam, log_time=ns + 1, publish_time=ns + 1, data=json.dumps(img).encode(), sequence=2 * i + 1
            )
        w.finish()
    return path


def _rows(out):
    t = pq.read_table(out / "data", columns=["frame", "state", "actions", "action_pad"]).to_pylist()
    return {r["frame"]: r for r in t}


def test_a_table_message_is_split_by_field_name(tmp_path):
    state, action, images = _data()
    mcap = _write_mcap(tmp_path / "rows.mcap", state, action, images)
    s = suggest_spec(mcap)
    assert s.spec.state.topic == "/dataset/row" and s.spec.state.paths == ("observation.state",)
    assert s.spec.action.source == "topic" and s.spec.action.vector.paths == ("action",)
    note = next(n for n in s.notes if "side by side" in n)
    for counter in ("episode_index", "frame_index", "index", "task_index"):
        assert counter in note.split("left out")[1]
    assert "timestamp" not in s.spec.state.paths + s.spec.action.vector.paths

    spec = s.spec.with_overrides(task="reach", val_fraction=0.0, image_width=16, image_height=16, horizon=2)
    convert([mcap], spec, tmp_path / "from_mcap")
    lerobot = write_lerobot_v3(
        tmp_path / "ds", [EpisodeData(action, state, {"observation.images.front": images}, "reach")], fps=FPS
    )
    own = open_recording(lerobot).default_spec()
    convert(
        [lerobot],
        own.with_overrides(val_fraction=0.0, image_width=16, image_height=16, horizon=2),
        tmp_path / "from_lerobot",
    )
    a, b = _rows(tmp_path / "from_mcap"), _rows(tmp_path / "from_lerobot")
    assert len(a) >= N - 2
    for row in a.values():
        k = int(np.argmin(np.abs(state - np.asarray(row["state"])).sum(axis=1)))
        assert np.allclose(row["state"], state[k])
        assert np.allclose(row["actions"][0], action[k])
        assert np.allclose(b[k]["state"], row["state"], atol=1e-6)
        if not any(row["action_pad"]):  # the two timelines end at different ticks
            assert np.allclose(b[k]["actions"], row["actions"], atol=1e-6)
