"""A recording format that exists only in the tests: one ``.npz`` file, one episode, arrays
``state`` (T, S), ``action`` (T, D), ``image.<camera>`` (T, H, W, 3) uint8, and ``fps``, ``task``.

It proves that a format is one module and one registration (``FORMAT``, registered by the
fixture in ``test_registry.py``): nothing else in the package names it."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from vla0_data.config.pipeline import ActionSpec, CameraSpec, PipelineSpec, VectorSpec
from vla0_data.errors import Vla0Error
from vla0_data.sources.model import Drops, Episode, Frame, StreamInfo
from vla0_data.sources.registry import RecordingFormat
from vla0_data.sources.suggest import Suggestion

NAME = "npz_test"


def write_npz(path: Path, frames: int = 30, fps: float = 10.0, size: tuple[int, int] = (32, 24)) -> Path:
    """A recording of a 3-joint arm moving smoothly, with one camera whose image changes each frame."""
    t = np.arange(frames) / fps
    state = np.stack([np.sin(t), np.cos(t), 0.1 * t], axis=1)
    w, h = size
    images = np.zeros((frames, h, w, 3), np.uint8)
    for i in range(frames):
        images[i, :, : (i * w) // frames + 1, 0] = 200
        images[i, :, :, 1] = (7 * i) % 256
    np.savez(
        path, state=state, action=state + 0.05, **{"image.front": images}, fps=np.float64(fps), task="wave"
    )
    return path


class NpzRecording:
    format = NAME

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = str(path)
        try:
            with np.load(path) as z:
                self.arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise Vla0Error(f"{path}: not a readable .npz: {e}") from None
        self.fps = float(self.arrays["fps"])
        self.n = len(self.arrays["action"])

    def streams(self) -> list[StreamInfo]:
        span = int((self.n - 1) / self.fps * 1e9)
        out = []
        for k, a in self.arrays.items():
            if a.ndim == 0:
                continue
            role = "camera" if k.startswith("image.") else "joints"
            out.append(StreamInfo(k, f"{a.dtype}{list(a.shape[1:])}", len(a), self.fps, 0, span, role))
        return out

    def episodes(self, spec: PipelineSpec, decode_size: tuple[int, int] | None = None) -> list[NpzEpisode]:
        if spec.action.source != "topic" or spec.action.vector is None:
            raise Vla0Error(f"{self.path}: the {NAME} format reads its action from a named array")
        wanted = [c.topic for c in spec.cameras] + [spec.action.vector.topic]
        wanted += [spec.state.topic] if spec.state else []
        missing = [w for w in wanted if w not in self.arrays]
        if missing:
            raise Vla0Error(f"{self.path}: no array(s) {missing}; it has {sorted(self.arrays)}")
        return [NpzEpisode(self, spec, decode_size)]

    def describe(self) -> dict[str, Any]:
        return {"episodes": 1, "fps": self.fps}

    def default_spec(self) -> PipelineSpec:
        cams = tuple(CameraSpec(k.removeprefix("image."), k) for k in self.arrays if k.startswith("image."))
        return PipelineSpec(
            name=Path(self.path).stem,
            format=NAME,
            fps=self.fps,
            cameras=cams,
            state=VectorSpec("state"),
            action=ActionSpec("topic", VectorSpec("action")),
        )

    def suggest(self) -> Suggestion:
        return Suggestion(self.default_spec(), ("the npz format's own spec",))

    def message_times(self, streams: Sequence[str]) -> dict[str, np.ndarray]:
        return {}

    def close(self) -> None:
        pass


class NpzEpisode(Episode):
    def __init__(self, rec: NpzRecording, spec: PipelineSpec, decode_size: tuple[int, int] | None) -> None:
        self.source = rec.path
        self.index = 0
        self.task = spec.task or str(rec.arrays["task"])
        self.fps = rec.fps
        self._state = rec.arrays[spec.state.topic].astype(np.float64) if spec.state else None
        self._action = rec.arrays[spec.action.vector.topic].astype(np.float64)  # type: ignore[union-attr]
        self._images = {c.name: rec.arrays[c.topic] for c in spec.cameras}
        self._size = decode_size
        self.state_names = tuple(f"s{i}" for i in range(self._state.shape[1])) if spec.state else ()
        self.action_names = tuple(f"a{i}" for i in range(self._action.shape[1]))
        self.camera_names = tuple(self._images)
        self.drops = Drops()
        self.repeated = {}

    @property
    def n_frames(self) -> int:
        return len(self._action)

    def actions(self) -> np.ndarray:
        return self._action

    def states(self) -> np.ndarray | None:
        return self._state

    def ticks(self) -> np.ndarray:
        return np.arange(self.n_frames)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        for i in range(start, self.n_frames if stop is None else min(stop, self.n_frames)):
            images = {c: self._image(a[i]) for c, a in self._images.items()}
            state = self._state[i] if self._state is not None else None
            yield Frame(i, i, round(i / self.fps * 1e9), images, state, self._action[i])

    def _image(self, a: np.ndarray) -> np.ndarray:
        if self._size is None or (a.shape[1], a.shape[0]) == self._size:
            return a
        return np.asarray(Image.fromarray(a).resize(self._size, Image.BILINEAR))


FORMAT = RecordingFormat(
    NAME,
    "NumPy test recordings (.npz)",
    lambda path, msg_files: NpzRecording(path),
    claims_file=lambda p: p.suffix.lower() == ".npz",
    suffixes=(".npz",),
    own_spec=True,
    cameras_decide_frames=False,
)
