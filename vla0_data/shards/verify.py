"""The check re-hashing cannot forge: every shard's rows against its manifest.

Hashes bind a manifest to its shards only against an editor who does not recompute them. This
reads the rows themselves (their ``episode``, ``frame``, ``actions`` and ``action_text``
columns, never an image) and refuses a split where a row's action text is not its actions
encoded with the manifest's stats, H and B, where a row's episode is not one of the split's, or
where the rows are out of order (episodes in the split's order, frames rising): shards swapped,
moved between splits or rewritten with their hashes updated.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vla0_data.core.stats import flat_dims
from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import MANIFEST, Manifest

COLUMNS = ["episode", "frame", "actions", "action_text"]


def verify_rows(root: Any, m: Manifest, splits: list[str] | None = None) -> int:
    """Check every row of ``splits`` (all by default) as the module says; the rows checked.
    ``root``: the conversion's folder, a local path or a remote one (``storage.rpath``)."""
    import pyarrow.parquet as pq

    from vla0_data.storage.rpath import arrow_source

    checked = 0
    for name in splits if splits is not None else list(m.splits):
        check = RowCheck(root, m, name)
        for sh in m.split(name, root).shards:
            p = root / sh.path
            src, fs = arrow_source(p)
            checked += check.shard(p, pq.ParquetFile(src, filesystem=fs))
    return checked


class RowCheck:
    """One split's rows, shard after shard in the split's order (``shard`` is called in turn:
    the order check runs across shard boundaries)."""

    def __init__(self, root: Any, m: Manifest, split: str) -> None:
        self.root, self.split = root, split
        self.codec = m.codec()
        self.h, self.d = m.action.horizon, m.action.dims
        self.order = {e: i for i, e in enumerate(m.split(split, root).episodes)}
        self.last = -1
        flat = flat_dims(self.codec.stats.min, self.codec.stats.max)
        self._flat = np.tile(flat, self.h).tolist() if flat.any() else None

    def shard(self, p: Any, f: Any) -> int:
        """The rows of shard ``p`` (an open ``pyarrow.parquet.ParquetFile``) checked; raises on
        the first that does not belong."""
        from vla0_data.io.arrow import to_numpy

        row = 0
        for g in range(f.num_row_groups):
            t = f.read_row_group(g, columns=COLUMNS)
            n = t.num_rows
            episodes, frames = to_numpy(t.column("episode")), to_numpy(t.column("frame"))
            unknown = [int(e) for e in np.unique(episodes) if int(e) not in self.order]
            if unknown:
                raise self._refused(
                    p, f"holds episode {unknown[0]}, which split {self.split!r} does not list"
                )
            # one rising key per row: the episode's place in the split, then the frame
            keys = np.array([self.order[int(e)] for e in episodes], dtype=np.int64) * (1 << 32) + frames
            behind = np.flatnonzero(np.diff(np.concatenate([[self.last], keys])) <= 0)
            if len(behind):
                k = int(behind[0])
                raise self._refused(
                    p,
                    f"row {row + k} (episode {int(episodes[k])}, frame {int(frames[k])}) is out of "
                    "order: the shards were swapped or reordered",
                )
            self.last = int(keys[-1]) if n else self.last
            actions = to_numpy(t.column("actions")).reshape(n, self.h, self.d)
            texts = t.column("action_text").to_pylist()
            want = self.codec.encode_batch(actions)
            wrong = next(
                (k for k in range(n) if texts[k] != want[k] and not self._flat_only(texts[k], want[k])), None
            )
            if wrong is not None:
                raise self._refused(
                    p,
                    f"row {row + wrong} (episode {int(episodes[wrong])}, frame "
                    f"{int(frames[wrong])}): its action_text is not its actions encoded with the "
                    "manifest's stats, H and B",
                )
            row += n
        return row

    def _flat_only(self, text: str, want: str) -> bool:
        """Whether two action texts differ in flat dimensions' values alone: a writer that scaled
        a flat dimension's rounding noise to 0..B wrote other digits there, and they decode to
        the same value (within 1e-9 of it)."""
        if self._flat is None:
            return False
        a, b = text.split(" "), want.split(" ")
        return len(a) == len(b) and all(x == y or f for x, y, f in zip(a, b, self._flat, strict=True))

    def _refused(self, shard: Any, why: str) -> Vla0Error:
        return _refused(shard, self.root, why)


def _refused(shard: Any, root: Any, why: str) -> Vla0Error:
    return Vla0Error(f"{shard}: {why}; the shard does not belong to {root / MANIFEST} as it stands")
