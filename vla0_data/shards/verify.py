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

from vla0_data.errors import Vla0Error
from vla0_data.shards.manifest import MANIFEST, Manifest

COLUMNS = ["episode", "frame", "actions", "action_text"]


def verify_rows(root: Any, m: Manifest, splits: list[str] | None = None) -> int:
    """Check every row of ``splits`` (all by default) as the module says; the rows checked.
    ``root``: the conversion's folder, a local path or a remote one (``storage.rpath``)."""
    import pyarrow.parquet as pq

    from vla0_data.io.arrow import to_numpy
    from vla0_data.storage.rpath import arrow_source

    codec = m.codec()
    h, d = m.action.horizon, m.action.dims
    checked = 0
    for name in splits if splits is not None else list(m.splits):
        split = m.split(name, root)
        order = {e: i for i, e in enumerate(split.episodes)}
        last = -1
        for sh in split.shards:
            p = root / sh.path
            src, fs = arrow_source(p)
            f = pq.ParquetFile(src, filesystem=fs)
            row = 0
            for g in range(f.num_row_groups):
                t = f.read_row_group(g, columns=COLUMNS)
                n = t.num_rows
                episodes, frames = to_numpy(t.column("episode")), to_numpy(t.column("frame"))
                unknown = [int(e) for e in np.unique(episodes) if int(e) not in order]
                if unknown:
                    raise _refused(p, root, f"holds episode {unknown[0]}, which split {name!r} does not list")
                # one rising key per row: the episode's place in the split, then the frame
                keys = np.array([order[int(e)] for e in episodes], dtype=np.int64) * (1 << 32) + frames
                behind = np.flatnonzero(np.diff(np.concatenate([[last], keys])) <= 0)
                if len(behind):
                    k = int(behind[0])
                    raise _refused(
                        p,
                        root,
                        f"row {row + k} (episode {int(episodes[k])}, frame {int(frames[k])}) is out of "
                        "order: the shards were swapped or reordered",
                    )
                last = int(keys[-1]) if n else last
                actions = to_numpy(t.column("actions")).reshape(n, h, d)
                texts = t.column("action_text").to_pylist()
                want = codec.encode_batch(actions)
                wrong = next((k for k in range(n) if texts[k] != want[k]), None)
                if wrong is not None:
                    raise _refused(
                        p,
                        root,
                        f"row {row + wrong} (episode {int(episodes[wrong])}, frame "
                        f"{int(frames[wrong])}): its action_text is not its actions encoded with the "
                        "manifest's stats, H and B",
                    )
                row += n
            checked += row
    return checked


def _refused(shard: Any, root: Any, why: str) -> Vla0Error:
    return Vla0Error(f"{shard}: {why}; the shard does not belong to {root / MANIFEST} as it stands")
