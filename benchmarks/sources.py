"""Recording reader: read + align + decode against raw rosbags iteration + reduced-size decode,
and peak memory of a long recording against a short one."""

from __future__ import annotations

import io
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image

from benchmarks.timing import PRINT_PEAK_MB, Row, best_of_pair
from vla0_data.config.pipeline import ActionSpec, AlignSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import SynthConfig, write_ros2_bag

TARGET = (224, 224)
SPEC = PipelineSpec(
    fps=30.0,
    cameras=(CameraSpec("front", "/camera/front/image/compressed", AlignSpec("hold", max_age_ms=70)),),
    state=VectorSpec("/follower/joint_states", align=AlignSpec("hold", max_age_ms=20)),
    action=ActionSpec("topic", VectorSpec("/leader/joint_states", align=AlignSpec("hold", max_age_ms=20))),
)


def read_ours(bag: Path) -> int:
    n = 0
    for ep in open_recording(bag).episodes(SPEC, decode_size=TARGET):
        for f in ep.frames():
            Image.fromarray(f.images["front"]).resize(TARGET, Image.BILINEAR)
            n += 1
    return n


def read_raw(bag: Path) -> int:
    """The floor: every message deserialised once, every image decoded at reduced size."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for conn, _, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            if conn.msgtype.endswith("CompressedImage"):
                img = Image.open(io.BytesIO(msg.data.tobytes()))
                img.draft("RGB", TARGET)
                img.convert("RGB").resize(TARGET, Image.BILINEAR)
                n += 1
    return n


def _peak_rss_mb(bag: Path) -> float:
    code = (
        "import sys; from pathlib import Path; from benchmarks.sources import read_ours; "
        "read_ours(Path(sys.argv[1])); " + PRINT_PEAK_MB
    )
    out = subprocess.run([sys.executable, "-c", code, str(bag)], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def run(short_s: float = 30.0, long_s: float = 300.0) -> list[Row]:
    with tempfile.TemporaryDirectory() as tmp:
        short = write_ros2_bag(Path(tmp) / "short", SynthConfig(duration_s=short_s, image_size=(640, 480)))
        n_raw = read_raw(short)  # warms the page cache for both
        n_ours = read_ours(short)
        t_ours, t_raw = best_of_pair(lambda: read_ours(short), lambda: read_raw(short), 3)
        rows = [
            Row(
                "read+align+decode ROS 2 bag",
                n_ours / t_ours,
                n_raw / t_raw,
                "frames/s",
                0.9,
                f"{short_s:.0f} s, 640x480 JPEG 30 Hz + 2x joints 200 Hz -> 224x224; "
                "baseline: rosbags + PIL draft",
            )
        ]
        long = write_ros2_bag(Path(tmp) / "long", SynthConfig(duration_s=long_s, image_size=(640, 480)))
        mem_short, mem_long = _peak_rss_mb(short), _peak_rss_mb(long)
        rows.append(
            Row(
                "peak memory, short / long recording",
                mem_short,
                mem_long,
                "MB (higher ratio = flatter)",
                1 / 1.2,
                f"{short_s:.0f} s: {mem_short:.0f} MB, {long_s:.0f} s: {mem_long:.0f} MB; "
                "target long <= 1.2x short",
            )
        )
        return rows
