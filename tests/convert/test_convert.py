"""`convert` end to end: shards that decode back to the source actions, deterministically."""

import json
import os
import sys
import warnings
from dataclasses import replace

import datasets
import numpy as np
import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import ActionStats, SchemaError, Vla0Error, chunk_actions, save_stats
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.errors import Vla0Warning
from vla0_data.runner.scan import split_episodes
from vla0_data.shards import load_shards, manifest_codec
from vla0_data.shards.manifest import read_manifest
from vla0_data.sources import open_recording
from vla0_data.testing.recordings import SynthConfig, camera_index, write_ros1_bag, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.25)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    out = []
    for i in range(4):
        cfg = SynthConfig(duration_s=1.0 + 0.25 * i, image_size=(128, 96), seed=i)
        out.append(
            write_ros2_bag(root / f"ep{i}", cfg) if i % 2 == 0 else write_ros1_bag(root / f"ep{i}.bag", cfg)
        )
    return [str(p) for p in out]


@pytest.fixture(scope="module")
def converted(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("conv") / "w1"
    return convert(bags, SPEC, out, workers=1).out_dir


def _plain_rows(out_dir, split):
    m = read_manifest(out_dir).to_dict()
    files = [str(out_dir / s["path"]) for s in m["splits"][split]["shards"]]
    return list(datasets.load_dataset("parquet", data_files=files, split="train", streaming=True))


def test_shards_decode_to_the_source_actions_within_the_bound(converted, bags):
    m = read_manifest(converted).to_dict()
    codec = manifest_codec(converted)
    train_eps = m["splits"]["train"]["episodes"]
    # The stats are numpy's min/max over the training episodes' actions, read independently.
    source_actions = [open_recording(b).episodes(SPEC)[0].actions() for b in bags]
    train_actions = np.concatenate([source_actions[i] for i in train_eps])
    assert np.array_equal(np.asarray(m["stats"]["min"]), train_actions.min(axis=0))
    assert np.array_equal(np.asarray(m["stats"]["max"]), train_actions.max(axis=0))
    for split in ("train", "val"):
        rows = _plain_rows(converted, split)
        assert len(rows) == m["counts"]["frames"][split] > 0
        for r in rows:
            want, pad = chunk_actions(source_actions[r["episode"]], SPEC.output.horizon)
            assert r["action_pad"] == pad[r["frame"]].tolist()
            decoded = codec.decode(r["action_text"])
            assert decoded.ok
            clipped = np.clip(want[r["frame"]], codec.stats.min, codec.stats.max)
            assert (np.abs(decoded.actions - clipped) <= codec.bound * (1 + 1e-9) + 1e-12).all()
            assert r["completion"][0]["content"][0]["text"] == r["action_text"]
            assert r["prompt"][0]["content"][0]["text"] == m["action"]["system_prompt"]
            assert r["prompt"][1]["content"][0] == {"type": "image", "text": None}
            assert r["images"][0].size == (224, 224)


def test_images_are_the_aligned_frames(converted, bags):
    rows = _plain_rows(converted, "train")
    r = rows[5]
    (ep,) = open_recording(bags[r["episode"]]).episodes(SPEC)
    frame = next(f for f in ep.frames() if f.index == r["frame"])
    assert camera_index(np.asarray(r["images"][0])) == camera_index(frame.images["front"])


def test_split_is_by_episode_and_deterministic(converted):
    m = read_manifest(converted).to_dict()
    train, val = split_episodes(4, 0.25, 0)
    assert m["splits"]["train"]["episodes"] == train and m["splits"]["val"]["episodes"] == val
    assert len(val) == 1 and not set(train) & set(val)
    assert {r["episode"] for r in _plain_rows(converted, "val")} == set(val)


def test_a_validation_split_one_episode_cannot_give_is_said(bags, tmp_path):
    with pytest.warns(Vla0Warning, match=r"val_fraction 0.25 asks for a validation split, but 1 episode"):
        m = convert(bags[:1], SPEC, tmp_path / "one", workers=1).manifest
    assert list(m.splits) == ["train"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", Vla0Warning)  # two episodes give one to validation: nothing said
        assert set(convert(bags[:2], SPEC, tmp_path / "two", workers=1).manifest.splits) == {"train", "val"}


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_output_is_byte_identical_across_workers_and_engines(converted, bags, tmp_path, engine):
    if engine == "ray":
        pytest.importorskip("ray")  # the ray extra; CI installs it
    other = convert(bags, SPEC, tmp_path / "w2", workers=2, engine=engine).out_dir
    assert (other / "manifest.json").read_bytes() == (converted / "manifest.json").read_bytes()
    for p in sorted((converted / "data").iterdir()):
        assert (other / "data" / p.name).read_bytes() == p.read_bytes()


def test_rerun_is_up_to_date_and_other_config_is_refused(bags, tmp_path):
    out = tmp_path / "o"
    convert(bags[:2], SPEC, out)
    again = convert(bags[:2], SPEC, out)
    assert again.up_to_date
    with pytest.raises(
        Vla0Error, match="different config or different sources; choose another --out or pass --overwrite"
    ):
        convert(bags[:2], SPEC.with_overrides(horizon=4), out)
    res = convert(bags[:2], SPEC.with_overrides(horizon=4), out, overwrite=True)
    assert res.manifest.action.horizon == 4 and not res.up_to_date
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(Vla0Error, match="not empty"):
        convert(bags[:1], SPEC, tmp_path / "full")


def test_resume_after_kill_loses_and_duplicates_nothing(bags, tmp_path, converted):
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "killed"
    procs.kill_9_after_first_part(["convert", *bags, "-p", spec_path, "--out", out])
    assert not (out / "manifest.json").exists()
    assert list((out / ".work").glob("ep-*.json")), "the run was killed after writing at least one episode"
    res = convert(bags, SPEC, out)
    assert res.resumed_parts >= 1
    assert (out / "manifest.json").read_bytes() == (converted / "manifest.json").read_bytes()
    for p in sorted((converted / "data").iterdir()):
        assert (out / "data" / p.name).read_bytes() == p.read_bytes()
    assert not (out / ".work").exists()


def test_manifest_is_schema_checked_and_shards_verified(bags, tmp_path):
    import shutil

    out = convert(bags[:2], SPEC.with_overrides(val_fraction=0.0), tmp_path / "m").out_dir
    broken = tmp_path / "broken"
    shutil.copytree(out, broken)
    doc = json.loads((broken / "manifest.json").read_text())
    del doc["stats"]["max"]
    (broken / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(SchemaError, match="field 'stats'"):
        load_shards(broken)
    shutil.rmtree(broken)
    shutil.copytree(out, broken)
    shard = next((broken / "data").glob("train-00003-*.parquet"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(Vla0Error, match=r"train-00003-of-00016\.parquet: sha256 does not match"):
        load_shards(broken)
    other = ActionStats.from_array(np.zeros((2, 6)) + np.arange(2)[:, None])
    with pytest.raises(Vla0Error, match="encoded with other stats"):
        load_shards(out, stats=replace(other, names=tuple(read_manifest(out).action.names)))
    with pytest.raises(Vla0Error, match="no split 'val'; it has train"):
        load_shards(out, split="val")
    with pytest.raises(Vla0Error, match=r"no manifest\.json"):
        load_shards(tmp_path)


def test_masking_on_the_fly_is_deterministic_and_not_stored(converted):
    a = [r["mask_positions"] for r in load_shards(converted, seed=3, epoch=1)]
    b = [r["mask_positions"] for r in load_shards(converted, seed=3, epoch=1)]
    c = [r["mask_positions"] for r in load_shards(converted, seed=3, epoch=2)]
    assert a == b and a != c
    assert any(len(p) for p in a) and sum(1 for p in a if not p) < len(a) // 2
    rows = _plain_rows(converted, "train")
    assert "mask_positions" not in rows[0] and all("?" not in r["action_text"] for r in rows)
    plain = load_shards(converted, streaming=False, masking=None)
    assert "mask_positions" not in plain[0]
    mapped = load_shards(converted, streaming=False, seed=3, epoch=1)
    assert mapped[0]["mask_positions"] == a[0]


def test_given_stats_clip_and_count(bags, tmp_path):
    tight = ActionStats.from_array(open_recording(bags[0]).episodes(SPEC)[0].actions()[:5])
    path = save_stats(replace(tight, names=tuple(SPEC.state.joints)), tmp_path / "s.json")
    from vla0_data.io.stats_file import load_stats

    res = convert(bags[:2], SPEC.with_overrides(val_fraction=0.0), tmp_path / "o", stats=load_stats(path))
    assert res.manifest.stats_source == "given"
    assert sum(res.manifest.counts.clipped["train"]) > 0
    codec = manifest_codec(tmp_path / "o")
    assert all(codec.decode(r["action_text"]).ok for r in load_shards(tmp_path / "o", masking=None))


def test_two_cameras_tile_side_by_side(tmp_path):
    cfg = SynthConfig(duration_s=1.0, image_size=(128, 96), cameras=("front", "wrist"))
    bag = write_ros2_bag(tmp_path / "two", cfg)
    proc = procs.run(
        [
            sys.executable,
            "-m",
            "vla0_data",
            "convert",
            str(bag),
            "--out",
            str(tmp_path / "o"),
            "--camera",
            "/camera/front/image/compressed",
            "--camera",
            "/camera/wrist/image/compressed",
            "--state",
            "/follower/joint_states",
            "--fps",
            "10",
            "--task",
            "stack",
            "--image-size",
            "112x96",
            "-H",
            "4",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    m = read_manifest(tmp_path / "o").to_dict()
    assert m["image"] == {
        "cameras": ["camera_front", "camera_wrist"],
        "width": 224,
        "height": 96,
        "format": "jpeg",
        "layout": "tiled-horizontal",
    }
    r = next(iter(load_shards(tmp_path / "o")))
    assert r["images"][0].size == (224, 96) and r["task"] == "stack"
    img = np.asarray(r["images"][0])
    assert abs(camera_index(img[:, :112]) - camera_index(img[:, 112:])) <= 1
    assert len(r["action_text"].split()) == 4 * 6


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory):
    cfg = SynthConfig(duration_s=6.0, image_size=(64, 48), seed=7)  # 90 frames at 15 Hz
    return str(write_ros2_bag(tmp_path_factory.mktemp("long") / "long", cfg))


def test_a_long_episode_is_written_in_parts_that_do_not_show_in_the_shards(long_bag, tmp_path, monkeypatch):
    import vla0_data.convert.run as job

    def run(name: str, frames_per_part: int, workers: int) -> tuple[int, object]:
        monkeypatch.setattr(job, "FRAMES_PER_PART", frames_per_part)
        parts = []
        res = convert(
            [long_bag],
            SPEC,
            tmp_path / name,
            workers=workers,
            progress=lambda p, d, n: parts.append(n) if p == "write" else None,
        )
        return parts[-1], res.out_dir

    n_whole, whole = run("whole", 1000, 1)
    n_split, split = run("split", 40, 1)
    n_pool, pooled = run("pooled", 25, 2)
    assert (n_whole, n_split, n_pool) == (1, 3, 4)  # 90 frames: 3 x 30, 22 + 23 + 22 + 23
    for other in (split, pooled):
        assert (other / "manifest.json").read_bytes() == (whole / "manifest.json").read_bytes()
        names = sorted(p.name for p in (whole / "data").iterdir())
        assert sorted(p.name for p in (other / "data").iterdir()) == names
        for name in names:
            assert (other / "data" / name).read_bytes() == (whole / "data" / name).read_bytes()


def test_drops_are_counted_once_however_an_episode_is_cut_into_parts(tmp_path, monkeypatch):
    """The scan's drops (a NaN state) go with an episode's first part only, and each part counts
    what it drops itself (a corrupt image): the manifest's counts do not depend on the cut."""
    import vla0_data.convert.run as job

    cfg = SynthConfig(
        duration_s=6.0, image_size=(64, 48), seed=8, faults=("nan_joint:37", "corrupt_image:11")
    )
    bag = str(write_ros2_bag(tmp_path / "faulty", cfg))
    docs = []
    for n, frames_per_part in enumerate((1000, 20)):
        monkeypatch.setattr(job, "FRAMES_PER_PART", frames_per_part)
        out = convert([bag], SPEC, tmp_path / f"o{n}").out_dir
        docs.append((out / "manifest.json").read_bytes())
    dropped = json.loads(docs[0])["counts"]["dropped"]
    assert "camera:front" in dropped and any(s != "camera:front" for s in dropped), dropped
    assert docs[1] == docs[0]


def test_the_command_uses_every_usable_cpu_unless_told(long_bag, tmp_path):
    from vla0_data.runner.engine import usable_cpus

    cpus = sorted(os.sched_getaffinity(0))
    base = [
        sys.executable,
        "-m",
        "vla0_data",
        "convert",
        long_bag,
        "-p",
        str(ROOT / "pipelines/so100_ros2.toml"),
    ]
    default = procs.run([*base, "--out", tmp_path / "all"], capture_output=True, text=True)
    assert default.returncode == 0, default.stderr
    assert f"{usable_cpus()} worker process(es)" in default.stdout
    one_cpu = procs.run(
        [*base, "--out", tmp_path / "one"],
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {cpus[0]}),
    )
    assert one_cpu.returncode == 0, one_cpu.stderr
    assert "1 worker process(es)" in one_cpu.stdout  # the affinity mask, not the machine's count
    told = procs.run([*base, "--out", tmp_path / "told", "--workers", "1"], capture_output=True, text=True)
    assert "1 worker process(es)" in told.stdout
    for other in ("one", "told"):
        for p in sorted((tmp_path / "all" / "data").iterdir()):
            assert (tmp_path / other / "data" / p.name).read_bytes() == p.read_bytes()


def test_a_frame_holding_the_last_images_reuses_their_bytes_and_they_are_the_same(tmp_path):
    """Two cameras at 10 Hz, 30 frames a second: most frames hold the images of the one before,
    and their rows carry the bytes a fresh encode of those images gives."""
    import pyarrow.parquet as pq

    from vla0_data.config.pipeline import CameraSpec
    from vla0_data.convert.tasks import WriteTask, write_episode
    from vla0_data.runner.scan import scan_source
    from vla0_data.shards.tiling import compose, encode

    cfg = SynthConfig(duration_s=2.0, image_size=(128, 96), camera_hz=10.0, cameras=("front", "wrist"))
    bag = str(write_ros2_bag(tmp_path / "slow", cfg))
    wrist = CameraSpec(name="wrist", topic="/camera/wrist/image/compressed", align=SPEC.cameras[0].align)
    spec = replace(SPEC.with_overrides(fps=30.0), cameras=(*SPEC.cameras, wrist))
    ((_, ep),) = scan_source(bag, spec)
    out = spec.output
    write_episode(WriteTask(ep, out, str(tmp_path / "part.parquet"), "slow"))
    part = pq.read_table(tmp_path / "part.parquet", columns=["frame", "images"]).to_pylist()
    written = {r["frame"]: r["images"][0]["bytes"] for r in part}
    (fresh_ep,) = open_recording(bag).episodes(spec, (out.image_width, out.image_height))
    size = (out.image_width, out.image_height)
    fresh = {
        f.index: encode(compose(f.images, ["front", "wrist"], size), out.image_format, out.jpeg_quality)
        for f in fresh_ep.frames()
        if f.index in written
    }
    assert len(written) > 30 and fresh == written
    repeats = sum(written[i] == written.get(i - 1) for i in written)
    assert repeats > len(written) // 2  # the reuse was exercised


def test_the_planning_process_needs_no_pyarrow_until_the_workers_write(tmp_path):
    """The scan and the write tasks' submission come first; pyarrow (a tenth of a second to
    import) is imported while the workers write."""
    bag = write_ros2_bag(tmp_path / "bag", SynthConfig(duration_s=1.0, image_size=(32, 24)))
    code = (
        "import vla0_data.cli.app, vla0_data.cli.convert, vla0_data.convert.run\n"
        "from vla0_data.sources.resolve import resolve_spec\n"
        "from vla0_data.convert.tasks import WriteTask\n"
        "from vla0_data.runner.scan import scan_task\n"
        f"spec = resolve_spec([{str(bag)!r}], {str(ROOT / 'pipelines/so100_ros2.toml')!r}, ())\n"
        f"((_, ep),) = scan_task(({str(bag)!r}, spec))\n"
        "WriteTask(ep, spec.output, 'part.parquet', 'bag')\n"
    )
    assert procs.imported_after(code, ("pyarrow",), timeout=120, cwd=ROOT) == []


@pytest.mark.parametrize("encoding", ["bayer_grbg8", "yuv422_yuy2", "nv12"])
def test_raw_cameras_in_bayer_and_yuv_convert_every_frame(tmp_path, encoding):
    """A raw camera's mosaic or YUV frames reach the shards as the frames recorded: none
    dropped, each row's image the one the alignment picked (the mosaic decoded at half size,
    which still covers the 224x224 asked)."""
    from vla0_data.config.pipeline import CameraSpec

    cfg = SynthConfig(duration_s=1.0, image_size=(640, 480), image_encoding=encoding)
    bag = write_ros2_bag(tmp_path / "raw", cfg)
    camera = CameraSpec(name="front", topic="/camera/front/image_raw", align=SPEC.cameras[0].align)
    spec = replace(SPEC, cameras=(camera,)).with_overrides(val_fraction=0.0)
    result = convert([str(bag)], spec, tmp_path / "o", workers=1)
    assert result.manifest.counts.dropped == {}
    (ep,) = open_recording(bag).episodes(spec)
    want = {f.index: camera_index(f.images["front"]) for f in ep.frames()}
    rows = list(load_shards(tmp_path / "o"))
    assert len(rows) == len(want) > 0
    assert all(camera_index(np.asarray(r["images"][0])) == want[r["frame"]] for r in rows)
