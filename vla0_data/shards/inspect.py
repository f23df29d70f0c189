"""``vla0-data inspect`` on a shards folder: the conversion in brief, from its verified manifest."""

from __future__ import annotations

import os
from typing import Any

from vla0_data.storage.uri import display

CHECKED = {
    False: "the manifest and the shards' footers (binding, row counts); inspect --verify hashes "
    "every shard and checks its rows",
    True: "the manifest, every shard's sha256 and size, and every row (action text re-encoded, "
    "episodes and order)",
}


def inspect_shards(path: str | os.PathLike[str], verify: bool = False) -> dict[str, Any]:
    """A conversion's output folder in brief: splits, H/D/B, the stats, image layout, counts and
    sources, from its manifest (read and checked against the shards' footers; with ``verify``
    against every shard's bytes and rows too: slower, it reads every shard)."""
    from vla0_data.shards.load import shard_paths
    from vla0_data.shards.manifest import read_manifest

    m = read_manifest(path)
    if verify:
        for split in m.splits:
            shard_paths(path, split, verify=True)
    a, st = m.action, m.stats
    return {
        "path": display(str(path)),
        "format": "shards",
        "tool_version": m.tool_version,
        "horizon": a.horizon,
        "dims": a.dims,
        "bins": a.bins,
        "fps": m.fps,
        "image": m.image.to_dict(),
        "splits": {
            name: {
                "episodes": len(info.episodes),
                "frames": m.counts.frames.get(name, 0),
                "shards": len(info.shards),
                "bytes": sum(s.bytes for s in info.shards),
            }
            for name, info in m.splits.items()
        },
        "stats": {
            "source": m.stats_source,
            "count": st["count"],
            "dimensions": [
                {"name": n, "min": lo, "max": hi, "bound": (hi - lo) / (2 * a.bins)}
                for n, lo, hi in zip(a.names, st["min"], st["max"], strict=True)
            ],
        },
        "dropped": m.counts.to_dict()["dropped"],
        "clipped": m.counts.to_dict()["clipped"],
        "sources": [{k: getattr(s, k) for k in ("name", "format", "episodes", "path")} for s in m.sources],
        "claims": claims_of(m),
        "binding_sha256": m.binding_sha256,
        "checked": CHECKED[verify],
    }


def claims_of(m: Any) -> dict[str, Any]:
    """What the actions' kind and units rest on (see :mod:`vla0_data.core.claims`)."""
    from vla0_data.core.claims import DEFAULT_KIND, DEFAULT_UNITS, action_claims

    robot = m.config.get("robot", {})
    return action_claims(m.action.names, robot.get("action", DEFAULT_KIND), robot.get("units", DEFAULT_UNITS))
