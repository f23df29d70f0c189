"""One episode of a LeRobot dataset: its rows, resampled onto the spec's rate where it differs,
and its camera frames decoded from the dataset's videos (PyAV) or image columns."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from vla0_data.config.pipeline import PipelineSpec
from vla0_data.core import align as al
from vla0_data.core.actions import derive_actions, derived_names, has_next
from vla0_data.errors import Vla0Error, Vla0Warning
from vla0_data.sources.images import ImageDecodeError, Size, decode_compressed, warn_undecodable
from vla0_data.sources.lerobot.meta import EpisodeMeta, flat_names
from vla0_data.sources.lerobot.parquet import read_schema, read_table
from vla0_data.sources.model import Drops, Episode, Frame
from vla0_data.storage.rpath import binary_source

if TYPE_CHECKING:
    from vla0_data.sources.lerobot.recording import LeRobotRecording


class LeRobotEpisode(Episode):
    def __init__(
        self, rec: LeRobotRecording, meta: EpisodeMeta, spec: PipelineSpec, decode_size: Size | None
    ) -> None:
        self.rec = rec
        self.meta = meta
        self.spec = spec
        self.source = rec.path
        self.index = meta.index
        self.fps = spec.fps
        self.task = spec.task or (meta.tasks[0] if meta.tasks else "")
        self.camera_names = tuple(c.name for c in spec.cameras)
        st = spec.state.topic if spec.state else None
        act = spec.action.vector.topic if spec.action.source == "topic" and spec.action.vector else None
        self._state_key, self._action_key = st, act
        self.state_names = tuple(spec.state.names or flat_names(rec.features[st].get("names"))) if st else ()
        base = flat_names(rec.features[act].get("names")) if act else list(self.state_names)
        if act:
            vec = spec.action.vector
            self.action_names = tuple(vec.names if vec and vec.names else base)
        else:
            self.action_names = derived_names(base, spec.action.source)
        self.drops = Drops()
        self._decode_size = decode_size
        self._table: pa.Table | None = None
        self._arrays: tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray] | None = None

    def _read(self) -> pa.Table:
        cols = {"timestamp", "frame_index", "episode_index"}
        cols |= {k for k in (self._state_key, self._action_key) if k}
        cols |= {c.topic for c in self.spec.cameras if self.rec.features[c.topic].get("dtype") == "image"}
        path = self.meta.data_file
        what = f"data file (episode {self.meta.index})"
        have = [c for c in cols if c in read_schema(path, what).names]
        if self.meta.from_index is not None:
            t = read_table(path, what, columns=have, filters=[("episode_index", "=", self.meta.index)])
        else:
            t = read_table(path, what, columns=have)
        if "frame_index" in t.column_names:
            t = t.sort_by("frame_index")
        return t

    def _vectors(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """(timestamps s, state, action, keep mask) for the episode's rows."""
        if self._arrays is None:
            t = self._read()
            n = t.num_rows
            self._frame_index = (
                t.column("frame_index").to_numpy() if "frame_index" in t.column_names else np.arange(n)
            )
            ts = (
                t.column("timestamp").to_numpy().astype(np.float64).ravel()
                if "timestamp" in t.column_names
                else np.arange(n) / self.rec.fps
            )
            state = _matrix(t, self._state_key, self.meta.data_file) if self._state_key else None
            if self._action_key:
                action = _matrix(t, self._action_key, self.meta.data_file)
            else:
                assert state is not None
                action = derive_actions(state, self.spec.action.source)
            keep = np.isfinite(action).all(axis=1)
            if self._action_key is None:
                self.drops.add("action", "no_next_state", int((~keep[-1:]).sum()))
                bad_state = ~np.isfinite(state).all(axis=1)
                self.drops.add("state", "non_finite", int(bad_state.sum()))
                keep &= ~bad_state
            else:
                self.drops.add("action", "non_finite", int((~keep).sum()))
                if state is not None:
                    bad_state = ~np.isfinite(state).all(axis=1) & keep
                    self.drops.add("state", "non_finite", int(bad_state.sum()))
                    keep &= ~bad_state
            if len(ts) != self.meta.length:
                self.drops.add("episode", "length_mismatch")
            self._rows = np.arange(len(ts))
            self._row_ts = ts
            self._positions = self._places(ts)
            if self._action_key is None and len(ts) > 1:  # a next state across a gap is not the next
                across = np.append(np.diff(self._positions) != 1, False) & keep
                self.drops.add("action", "no_next_state", int(across.sum()))
                keep &= ~across
            if abs(self.spec.fps - self.rec.fps) > 1e-9 and len(ts):
                ts, state, action, keep = self._resample(ts, state, action, keep)
                self._positions = np.arange(len(ts))
            self._arrays = (ts, state, action, keep)
        return self._arrays

    def _places(self, ts: np.ndarray) -> np.ndarray:
        """Each row's place on the 1/fps timeline (:func:`_grid_positions`); its row number where
        the timestamps advance at another rate than info.json's fps. Rows 1/15 s apart under
        fps 30 would otherwise read as every other tick dropped, and no chunk would be whole."""
        rate = rate_disagrees(ts, self.rec.fps)
        if rate is None:
            return _grid_positions(ts, self.rec.fps)
        if not self.rec.told_rate:
            import warnings

            self.rec.told_rate = True
            warnings.warn(
                f"{self.meta.data_file}: episode {self.index} (and any other like it): the timestamps "
                f"advance at {rate:.4g} Hz, info.json declares fps {self.rec.fps:g}; each row is read "
                f"as one frame at {self.rec.fps:g} fps. If {rate:.4g} Hz is the rate it was recorded "
                "at, correct info.json's fps",
                Vla0Warning,
                stacklevel=2,
            )
        return np.arange(len(ts))

    def _resample(
        self, ts: np.ndarray, state: np.ndarray | None, action: np.ndarray, keep: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """The rows onto a ``spec.fps`` timeline, each stream by its own alignment policy, as a
        bag's messages are: a 30 Hz dataset converted at 15 Hz gives frames 1/15 s apart.
        ``self._rows`` maps each tick to the row whose images it shows."""
        spec = self.spec
        # LeRobot stores timestamps as float32 (off the frame grid by up to ~0.1 ms an hour in);
        # on the grid within 1 ms they are taken as on it, and a row 1 us after a tick as at it,
        # so that a 30 Hz row at exactly a 15 Hz tick serves that tick.
        grid = np.round(ts * self.rec.fps) / self.rec.fps
        on_grid = np.where(np.abs(ts - grid) < 1e-3, grid, ts)
        exact = np.round(on_grid * 1e9).astype(np.int64)
        ticks = al.make_ticks(int(exact[0]), int(exact[-1]), spec.fps)
        t_ns = exact - 1_000
        ok = np.ones(len(ticks), dtype=bool)

        def account(stream: str, reason: np.ndarray) -> None:
            nonlocal ok
            for code, name in al.REASONS.items():
                self.drops.add(stream, name, int(((reason == code) & ok).sum()))
            ok &= reason == al.OK

        def sampled(stream: str, values: np.ndarray, policy: al.AlignPolicy) -> np.ndarray:
            good = np.isfinite(values).all(axis=1)
            out, reason = al.sample(ticks, t_ns[good], values[good], policy)
            account(stream, reason)
            return out

        new_state = sampled("state", state, spec.state.align.policy()) if state is not None else None
        if self._action_key:
            assert spec.action.vector is not None
            new_action = sampled("action", action, spec.action.vector.align.policy())
        else:
            assert new_state is not None
            new_action = derive_actions(new_state, spec.action.source)
            valid_next = has_next(ok)
            self.drops.add("action", "no_next_state", int((~valid_next & ok).sum()))
            ok &= valid_next
        rows = np.zeros(len(ticks), dtype=np.int64)
        for c in spec.cameras:
            idx, reason = al.align_indices(ticks, t_ns, c.align.policy())
            account(f"camera:{c.name}", reason)
            rows = np.where(idx >= 0, idx, rows)
        if not spec.cameras:
            rows, _ = al.align_indices(ticks, t_ns, al.AlignPolicy("nearest", 0, 1 << 62, 0))
        kept_rows = rows[ok]
        if spec.fps > self.rec.fps * 1.05 and len(kept_rows) > 1:
            self.repeated = {
                "state" if state is not None else "action": int((kept_rows[1:] == kept_rows[:-1]).sum())
            }
        self._rows = rows
        return ticks / 1e9, new_state, new_action, ok

    @property
    def n_frames(self) -> int:
        return int(self._vectors()[3].sum())

    def actions(self) -> np.ndarray:
        _, _, action, keep = self._vectors()
        return action[keep]

    def states(self) -> np.ndarray | None:
        _, state, _, keep = self._vectors()
        return state[keep] if state is not None else None

    def ticks(self) -> np.ndarray:
        keep = self._vectors()[3]  # sets _positions
        return self._positions[keep]

    def _video_times(self, key: str, ts: np.ndarray) -> np.ndarray:
        """Where in the episode's video each row's frame is: its timestamp, or, when the
        timestamps drift from ``frame_index / fps`` by more than half a frame while the video
        holds exactly one frame per row, ``frame_index / fps`` (frames mapped by index, the drift
        reported)."""
        by_index = self._frame_index.astype(np.float64) / self.rec.fps  # read once, in _vectors
        drift = float(np.abs(ts - by_index).max()) if len(ts) else 0.0
        if drift <= 0.5 / self.rec.fps:
            return ts
        path, start = self.meta.videos[key]
        end = self.meta.video_ends.get(key)
        frames = round((end - start) * self.rec.fps) if end is not None else _video_frame_count(path)
        if frames != len(ts):
            return ts
        import warnings

        warnings.warn(
            f"{self.meta.data_file}: episode {self.index}: timestamps drift up to {drift:.3f} s from "
            f"frame_index / fps, while {path.name} holds exactly its {len(ts)} frames: mapped by index",
            Vla0Warning,
            stacklevel=2,
        )
        return by_index

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Video is decoded from the episode's start whatever the range (frame_ranges keeps an
        episode whole), so a range only selects which planned frames come out."""
        ts, state, action, keep = self._vectors()
        rows = self._rows  # the row whose images each tick shows (itself, unless resampled)
        cams: dict[str, Iterator[np.ndarray | None]] = {}
        image_cols: dict[str, list[Any]] = {}
        for c in self.spec.cameras:
            feat = self.rec.features[c.topic]
            if feat.get("dtype") == "video":
                path, offset = self.meta.videos[c.topic]
                row_times = self._video_times(c.topic, self._row_ts)
                cams[c.name] = _video_frames(path, row_times[rows] + offset, self.rec.fps)
            else:
                image_cols[c.name] = self._read().column(c.topic).to_pylist()
        planned = np.cumsum(keep) - 1  # position among the kept ticks, as actions() and ticks() count
        stop = len(ts) if stop is None else stop
        undecodable: set[str] = set()  # cameras whose first undecodable image was told
        for i in range(len(ts)):
            if not start <= planned[i] < stop:
                if keep[i] and planned[i] >= stop:
                    break
                if cams:
                    for it in cams.values():
                        next(it)  # the videos advance frame by frame whichever frames are kept
                continue
            images: dict[str, np.ndarray] = {}
            bad = []
            for name, it in cams.items():
                img = next(it)
                if img is None:
                    bad.append((name, "missing_video_frame"))
                else:
                    images[name] = img
            for name, col in image_cols.items():
                cell = col[rows[i]]
                try:
                    images[name] = decode_compressed(image_bytes(cell), "png", self._decode_size)
                except ImageDecodeError as e:
                    bad.append((name, "decode_error"))
                    if name not in undecodable:
                        undecodable.add(name)
                        warn_undecodable(self.source, name, f"feature {name!r}", e)
            if not keep[i]:
                continue
            if bad:
                for name, reason in bad:
                    self.drops.add(f"camera:{name}", reason)
                continue
            yield Frame(
                index=int(planned[i]),
                tick=int(self._positions[i]),
                timestamp_ns=round(ts[i] * 1e9),
                images=images,
                state=state[i] if state is not None else None,
                action=action[i],
            )


def image_bytes(cell: Any) -> bytes:
    """The encoded image of an image column's cell: LeRobot's struct of bytes and path, or the
    bytes themselves (a binary column, as some writers store images)."""
    if isinstance(cell, dict):
        return cell.get("bytes") or b""
    if isinstance(cell, bytes | bytearray | memoryview):
        return bytes(cell)
    return b""


# How far the rows' own rate may lie from info.json's fps before they are taken to disagree.
RATE_TOLERANCE = 0.05


def row_rate(ts: np.ndarray) -> float | None:
    """The rate an episode's timestamps advance at (1 / their median interval); None for fewer
    than three rows or timestamps that do not advance."""
    d = np.diff(np.asarray(ts, dtype=np.float64))
    if len(d) < 2 or not np.median(d) > 0:
        return None
    return float(1 / np.median(d))


def rate_disagrees(ts: np.ndarray, fps: float) -> float | None:
    """The rows' own rate where it lies more than ``RATE_TOLERANCE`` from ``fps``, else None."""
    rate = row_rate(ts)
    return rate if rate is not None and abs(rate - fps) > RATE_TOLERANCE * fps else None


def _grid_positions(ts: np.ndarray, fps: float) -> np.ndarray:
    """Each row's place on the 1/fps timeline: its timestamp's period when every timestamp lies
    on the grid and they increase (so a jump is ticks dropped by the recorder or exporter), else
    its row number (timestamps that drift say nothing reliable about gaps)."""
    if len(ts) < 2:
        return np.arange(len(ts))
    periods = (ts - ts[0]) * fps
    grid = np.round(periods).astype(np.int64)
    if (np.diff(grid) >= 1).all() and np.abs(periods - grid).max() < 0.25:
        return grid
    return np.arange(len(ts))


def _video_frame_count(path: Path) -> int | None:
    """Frames the container says its video stream holds (None when it does not say)."""
    import av

    try:
        with av.open(binary_source(path)) as c:
            return int(c.streams.video[0].frames) or None
    except Exception:  # unreadable: the frames themselves will say so, one by one
        return None


def _matrix(t: pa.Table, key: str, path: Path) -> np.ndarray:
    if key not in t.column_names:
        raise Vla0Error(f"{path}: column {key!r} is missing")
    col = t.column(key).combine_chunks()
    if (
        pa.types.is_list(col.type)
        or pa.types.is_fixed_size_list(col.type)
        or pa.types.is_large_list(col.type)
    ):
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        return flat.reshape(len(col), -1) if len(col) else np.zeros((0, 0))
    return col.to_numpy(zero_copy_only=False).astype(np.float64).reshape(len(col), -1)


def _video_frames(path: Path, times_s: np.ndarray, fps: float) -> Iterator[np.ndarray | None]:
    """The frame of ``path`` at each time (within half a frame), decoded sequentially; None when
    the video has no frame there."""
    import av

    tol = 0.5 / fps + 1e-6
    try:
        container = av.open(binary_source(path))
    except Exception as e:
        raise Vla0Error(f"{path}: cannot open video: {e}") from None
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if len(times_s) and times_s[0] > tol:
            container.seek(int(max(times_s[0] - 1.0, 0) / stream.time_base), stream=stream, backward=True)
        decoded = container.decode(stream)
        current = None
        cur_t = -np.inf
        for t in times_s:
            while cur_t < t - tol:
                try:
                    current = next(decoded)
                except StopIteration:
                    current = None
                    cur_t = np.inf
                    break
                except Exception as e:
                    raise Vla0Error(f"{path}: corrupt video data: {e}") from None
                cur_t = float(current.time) if current.time is not None else cur_t
            if current is not None and abs(cur_t - t) <= tol:
                yield current.to_ndarray(format="rgb24")
            else:
                yield None
