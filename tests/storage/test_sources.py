"""Every source kind read from S3 (ranged reads through pyarrow.fs) gives the shards of its local copy."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from tests.storage.recordings import KINDS, LEROBOT, spec_for, write
from vla0_data.convert.run import convert
from vla0_data.sources import detect_format, open_recording
from vla0_data.sources.lerobot import LeRobotRecording
from vla0_data.storage.uri import expand_sources


def _files(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _local(kind: str, root: Path) -> Path:
    return LEROBOT if kind == "lerobot" else write(kind, root)


@pytest.fixture(scope="module")
def uploaded(s3, tmp_path_factory):
    """kind -> (local path, its copy's URI)."""
    bucket = s3.bucket("recordings")
    out = {}
    for kind in KINDS:
        local = _local(kind, tmp_path_factory.mktemp(kind))
        out[kind] = (local, s3.upload(local, f"{bucket}/{kind}/{local.name}"))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_a_recording_in_s3_converts_to_the_shards_of_its_local_copy(kind, uploaded, tmp_path):
    local, uri = uploaded[kind]
    assert detect_format(uri) == detect_format(local)
    spec = spec_for(kind) or LeRobotRecording(local).default_spec().with_overrides(
        image_width=64, image_height=48, shard_size_mb=0.05
    )
    here = convert([str(local)], spec, tmp_path / "local", workers=1).out_dir
    there = convert([uri], spec, tmp_path / "from-s3", workers=2).out_dir
    a, b = _files(Path(here)), _files(Path(there))
    shards = sorted(k for k in a if k.startswith("data/"))
    assert len(shards) >= 2, "the fixture is meant to give several shards"
    assert {k: a[k] for k in shards} == {k: b[k] for k in b if k.startswith("data/")}
    # the manifest differs only where it names where the source lay (and in the digest that binds
    # the whole manifest, that path included)
    import json

    ma, mb = (json.loads((Path(d) / "manifest.json").read_text()) for d in (here, there))
    assert mb["sources"][0]["path"] == uri
    for m in (ma, mb):
        m["sources"][0].pop("path")
        m.pop("manifest_sha256")
    assert ma == mb


def test_streams_of_a_recording_in_s3_are_those_of_its_local_copy(uploaded):
    for kind, (local, uri) in uploaded.items():
        assert open_recording(uri).streams() == open_recording(local).streams(), kind


def test_a_glob_over_a_prefix_expands_to_the_sorted_objects(s3, uploaded, tmp_path):
    bucket = s3.bucket("globs")
    for name in ("b.mcap", "a.mcap", "c.bag", "sub/d.mcap"):
        s3.upload(uploaded["mcap"][0], f"{bucket}/runs/{name}")
    assert expand_sources([f"{bucket}/runs/*.mcap"]) == [f"{bucket}/runs/a.mcap", f"{bucket}/runs/b.mcap"]
    assert expand_sources([f"{bucket}/runs/*/*.mcap"]) == [f"{bucket}/runs/sub/d.mcap"]
    assert expand_sources([f"{bucket}/runs/[bc].bag", "local/x.bag"]) == [
        f"{bucket}/runs/c.bag",
        "local/x.bag",
    ]
    from vla0_data.errors import Vla0Error

    with pytest.raises(Vla0Error, match=r"s3://globs/runs/\*\.db3: no object matches"):
        expand_sources([f"{bucket}/runs/*.db3"])
