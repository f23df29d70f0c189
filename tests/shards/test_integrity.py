"""Output integrity: a manifest bound to its shards, one writer per folder, durable renames,
no process outliving its owner, and conversions that give the same bytes wherever they run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests import procs
from tests.conftest import ROOT
from vla0_data import Vla0Error
from vla0_data.config.pipeline import PipelineSpec
from vla0_data.convert.run import convert
from vla0_data.io import durable
from vla0_data.io.jsonfile import write_json_atomic
from vla0_data.io.lock import FolderLock
from vla0_data.shards import load_shards, manifest_codec
from vla0_data.shards.manifest import (
    ActionLayout,
    Decoding,
    ImageLayout,
    canonical_sha256,
    manifest_digest,
    read_manifest,
    read_manifest_file,
    sha256_of,
    source_names,
)
from vla0_data.testing.recordings import SynthConfig, write_ros1_bag, write_ros2_bag

SPEC = PipelineSpec.load(ROOT / "pipelines/so100_ros2.toml").with_overrides(fps=15.0, val_fraction=0.0)
CLI = [sys.executable, "-m", "vla0_data"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("rec") / "site-a"
    cfg = SynthConfig(duration_s=1.5, image_size=(64, 48))
    return [write_ros2_bag(root / "ep0", cfg), write_ros1_bag(root / "ep1.bag", cfg)]


@pytest.fixture(scope="module")
def shards(bags, tmp_path_factory) -> Path:
    return convert([str(b) for b in bags], SPEC, tmp_path_factory.mktemp("conv") / "out").out_dir


def _copy(shards: Path, to: Path) -> Path:
    shutil.copytree(shards, to)
    return to


def _edit(folder: Path, change) -> None:
    doc = json.loads((folder / "manifest.json").read_text())
    change(doc)
    (folder / "manifest.json").write_text(json.dumps(doc))


def _decoding(doc: dict) -> Decoding:
    return Decoding(ActionLayout.from_dict(doc["action"]), ImageLayout.from_dict(doc["image"]), doc["stats"])


def _rehash(doc: dict, binding_too: bool = True) -> None:
    """What a careful forger does: recompute the hashes the manifest carries."""
    doc["stats_sha256"] = canonical_sha256(doc["stats"])
    if binding_too:
        doc["binding_sha256"] = _decoding(doc).binding_sha256
        doc["manifest_sha256"] = manifest_digest(doc)


def _double_max(doc: dict) -> None:
    doc["stats"]["max"][0] *= 2


def _bins_250(doc: dict) -> None:
    doc["action"]["bins"] = 250


def _bins_250_consistent(doc: dict) -> None:
    from vla0_data.core.prompt import system_prompt

    a = doc["action"]
    a["bins"] = doc["config"]["output"]["bins"] = 250
    a["system_prompt"] = system_prompt(a["horizon"], a["dims"], 250)
    _rehash(doc)


EDITS = {
    "stats": (_double_max, "'stats' do not match 'stats_sha256'"),
    "stats+sha": (lambda d: (_double_max(d), _rehash(d, False)), "do not match 'binding_sha256'"),
    "stats+all hashes": (lambda d: (_double_max(d), _rehash(d)), "written for other decoder settings"),
    "bins": (_bins_250, "'action.horizon'/'action.bins' differ from 'config.output'"),
    "bins+prompt+hashes": (_bins_250_consistent, "written for other decoder settings"),
    "names": (lambda d: d["action"]["names"].reverse(), "the stats' names disagree"),
    "shard rows": (lambda d: d["splits"]["train"]["shards"][0].update(rows=1), "rows"),
    "counts": (lambda d: d["counts"]["frames"].update(train=1), "'counts.frames'"),
    "episodes": (lambda d: d["splits"]["train"]["episodes"].reverse(), "do not match 'manifest_sha256'"),
    "fps": (lambda d: d["config"].update(fps=30.0), "do not match 'manifest_sha256'"),
    "shard sha256": (
        lambda d: d["splits"]["train"]["shards"][0].update(sha256="0" * 64),
        "do not match 'manifest_sha256'",
    ),
    "fingerprint": (lambda d: d["sources"][0].update(fingerprint="0" * 64), "do not match 'manifest_sha256'"),
}


@pytest.mark.parametrize("edit", list(EDITS), ids=list(EDITS))
def test_an_edited_manifest_is_refused_everywhere(shards, tmp_path, edit):
    change, message = EDITS[edit]
    bad = _copy(shards, tmp_path / "bad")
    _edit(bad, change)
    for reader in (read_manifest, load_shards, manifest_codec):
        with pytest.raises(Vla0Error, match=message):
            reader(bad)
    r = procs.run([*CLI, "validate", bad], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and message.split("'")[0] in r.stderr, r.stderr


def _rewrite_action_text(folder: Path) -> None:
    """A shard's first action text changed (another valid string), its sha256, size and the
    manifest's hashes recomputed: every hash agrees; only the rows can tell."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    doc = json.loads((folder / "manifest.json").read_text())
    entry = doc["splits"]["train"]["shards"][0]
    path = folder / entry["path"]
    t = pq.read_table(path)
    texts = t.column("action_text").to_pylist()
    texts[0] = texts[0].replace("0", "1", 1) if "0" in texts[0] else texts[0].replace("1", "2", 1)
    t = t.set_column(t.schema.get_field_index("action_text"), "action_text", pa.array(texts))
    pq.write_table(t, path)
    entry.update(sha256=sha256_of(path), bytes=path.stat().st_size)
    _rehash(doc)
    (folder / "manifest.json").write_text(json.dumps(doc))


def test_a_flat_dimensions_noise_digits_still_verify_and_a_live_ones_do_not(tmp_path):
    """Shards whose flat dimension (a joint held at 0, recorded as 1e-17) holds digits other than
    0, as a writer that scaled its rounding noise to 0..B wrote them, load; the same edit in a
    dimension with a range is refused."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vla0_data.sources import open_recording
    from vla0_data.testing.lerobot_datasets import EpisodeData, write_lerobot_v3

    rng = np.random.default_rng(0)
    eps = []
    for e in range(2):
        n = 12
        actions = np.stack([np.linspace(-1, 1, n) * (e + 1), rng.normal(0, 1e-17, n)], axis=1)
        img = np.full((n, 32, 32, 3), 40 * e, np.uint8)
        eps.append(EpisodeData(actions, actions.copy(), {"observation.images.front": img}, "reach"))
    ds = write_lerobot_v3(tmp_path / "lerobot", eps, fps=10, image_mode="image")
    spec = (
        open_recording(ds).default_spec().with_overrides(horizon=2, bins=100, image_width=32, image_height=32)
    )
    out = convert([ds], spec, tmp_path / "shards").out_dir
    rows = list(load_shards(out, masking=None))
    assert all(r["action_text"].split()[1::2] == ["0", "0"] for r in rows)  # the flat dimension

    def rewritten(dim: int) -> Path:
        bad = _copy(out, tmp_path / f"bad{dim}")
        doc = json.loads((bad / "manifest.json").read_text())
        entry = doc["splits"]["train"]["shards"][0]
        path = bad / entry["path"]
        t = pq.read_table(path)
        texts = [
            " ".join("47" if i % 2 == dim else v for i, v in enumerate(x.split()))
            for x in t.column("action_text").to_pylist()
        ]
        t = t.set_column(t.schema.get_field_index("action_text"), "action_text", pa.array(texts))
        pq.write_table(t, path)
        entry.update(sha256=sha256_of(path), bytes=path.stat().st_size)
        _rehash(doc)
        (bad / "manifest.json").write_text(json.dumps(doc))
        return bad

    assert len(list(load_shards(rewritten(1), masking=None))) == len(rows)
    with pytest.raises(Vla0Error, match="action_text is not its actions encoded"):
        list(load_shards(rewritten(0), masking=None))


def _swap_shards(folder: Path) -> None:
    """Two shards' files swapped and their entries with them: each listed path holds the file
    its sha256, size and rows describe, in the other's place."""
    doc = json.loads((folder / "manifest.json").read_text())
    a, b = doc["splits"]["train"]["shards"][:2]
    pa_, pb = folder / a["path"], folder / b["path"]
    data_a, data_b = pa_.read_bytes(), pb.read_bytes()
    pa_.write_bytes(data_b)
    pb.write_bytes(data_a)
    for k in ("rows", "bytes", "sha256"):
        a[k], b[k] = b[k], a[k]
    _rehash(doc)
    (folder / "manifest.json").write_text(json.dumps(doc))


FORGERIES = {
    "action text rewritten, hashes updated": (_rewrite_action_text, "action_text is not its actions encoded"),
    "two shards swapped with their entries": (_swap_shards, "out of order: the shards were swapped"),
}


@pytest.mark.parametrize("forge", list(FORGERIES), ids=list(FORGERIES))
def test_a_forgery_every_hash_agrees_with_is_refused_by_its_rows(shards, tmp_path, forge):
    change, message = FORGERIES[forge]
    bad = _copy(shards, tmp_path / "bad")
    change(bad)
    read_manifest(bad)  # every hash and footer agrees
    with pytest.raises(Vla0Error, match=message):
        load_shards(bad)
    for args in (["validate", bad], ["inspect", "--verify", bad]):
        r = procs.run([*CLI, *args], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    fast = procs.run([*CLI, "inspect", bad], capture_output=True, text=True, cwd=ROOT)
    assert fast.returncode == 0, fast.stderr
    assert "checked: the manifest and the shards' footers" in " ".join(fast.stdout.split())


def test_inspect_verify_passes_an_intact_folder_and_says_what_it_checked(shards):
    r = procs.run([*CLI, "inspect", "--verify", "--json", shards], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    checked = json.loads(r.stdout)["checked"]
    assert checked.startswith("the manifest, every shard's sha256 and size, and every row")


def test_intact_manifest_and_its_run_copy_verify(shards, tmp_path):
    m = read_manifest(shards)
    assert m.binding_sha256 == canonical_sha256(m.decoding.binding())
    m.write(tmp_path / "vla0_manifest.json")
    assert read_manifest_file(tmp_path / "vla0_manifest.json") == m
    doc = m.to_dict()
    _double_max(doc)
    write_json_atomic(tmp_path / "vla0_manifest.json", doc)
    with pytest.raises(Vla0Error, match="'stats' do not match"):
        read_manifest_file(tmp_path / "vla0_manifest.json")


def test_train_refuses_an_edited_manifest_before_loading_a_model(shards, tmp_path):
    pytest.importorskip("transformers")
    from vla0_data.train.recipe import TrainConfig, train

    cfg = TrainConfig(model=str(tmp_path / "no-model"))
    # the intact manifest passes: then the model, a folder that does not exist, is refused as such
    with pytest.raises(
        Vla0Error, match=r"--model .*no-model: no such folder \(give a model folder, or a Hub id"
    ):
        train(shards, tmp_path / "run", cfg)
    bad = _copy(shards, tmp_path / "bad")
    _edit(bad, lambda d: (_double_max(d), _rehash(d)))
    with pytest.raises(Vla0Error, match="written for other decoder settings"):
        train(bad, tmp_path / "run", cfg)


def test_the_same_recordings_give_the_same_shards_wherever_they_are(bags, shards, tmp_path, monkeypatch):
    elsewhere = tmp_path / "copied" / "somewhere-else"
    elsewhere.mkdir(parents=True)
    for b in bags:
        (shutil.copytree if b.is_dir() else shutil.copy2)(b, elsewhere / b.name)
    monkeypatch.chdir(elsewhere.parent)
    relative = [str(Path(elsewhere.name) / b.name) for b in bags]  # spelled relative, not absolute
    again = convert(relative, SPEC, tmp_path / "again").out_dir
    a, b = read_manifest(shards).to_dict(), read_manifest(again).to_dict()
    assert [s["name"] for s in a["sources"]] == [s["name"] for s in b["sources"]] == ["ep0", "ep1.bag"]
    assert [s["path"] for s in a["sources"]] != [s["path"] for s in b["sources"]]
    assert a["fingerprint"] == b["fingerprint"]
    files = sorted(p.name for p in (shards / "data").iterdir())
    assert files == sorted(p.name for p in (again / "data").iterdir())
    for name in files:
        assert (shards / "data" / name).read_bytes() == (again / "data" / name).read_bytes(), name
    assert {r["source"] for r in load_shards(again, masking=None)} == {"ep0", "ep1.bag"}


def test_source_names_take_parents_only_to_tell_sources_apart():
    assert source_names(["/x/day1/bag", "/y/day2/bag"]) == ["day1/bag", "day2/bag"]
    assert source_names(["/a/ep0", "/b/ep1.bag"]) == ["ep0", "ep1.bag"]
    assert source_names(["/r/s/run/bag", "/r/t/run/bag"]) == ["s/run/bag", "t/run/bag"]


# -- one conversion per folder ------------------------------------------------------------------------


def _holder(folder: Path) -> subprocess.Popen:
    code = (
        "import sys, time\n"
        "from vla0_data.io.lock import FolderLock\n"
        "FolderLock(sys.argv[1]).__enter__()\n"
        "print('locked', flush=True)\n"
        "time.sleep(120)\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code, str(folder)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=ROOT,
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "locked"
    return p


def test_a_second_writer_is_refused_naming_the_pid_and_a_dead_ones_lock_is_taken_over(bags, tmp_path):
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        with pytest.raises(Vla0Error, match=rf"{out}: a conversion \(pid {holder.pid}, "):
            convert([str(b) for b in bags], SPEC, out)
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    finally:
        procs.kill_group(holder.pid)
    assert json.loads((out / ".lock").read_text())["pid"] == holder.pid  # what a killed run leaves
    res = convert([str(b) for b in bags], SPEC, out)
    assert not res.up_to_date and not (out / ".lock").exists()
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "data", "manifest.json"]
    (out / ".lock").write_text("999999999\n")  # a stale pid, no flock held
    with FolderLock(out) as lock:
        assert lock.stale_pid == 999999999


def test_the_refusal_names_the_holder_not_the_refused_command(bags, tmp_path):
    import jsonschema

    from vla0_data.export import export

    out = tmp_path / "out"
    holder = _holder(out)  # holds the lock as a conversion would
    try:
        lock = json.loads((out / ".lock").read_text())
        jsonschema.validate(lock, json.loads((ROOT / "schemas/lock.schema.json").read_text()))
        with pytest.raises(Vla0Error) as refused:
            export([str(b) for b in bags], SPEC, out)
    finally:
        procs.kill_group(holder.pid)
    message = str(refused.value)
    started = time.strptime(lock["started"], "%Y-%m-%d %H:%M:%S UTC")
    assert abs(time.mktime(started) - time.mktime(time.gmtime())) < 300
    want = (
        f"{out}: a conversion (pid {holder.pid}, host {socket.gethostname()}, started {lock['started']}: "
        f"{lock['command']}) is writing into this folder; wait for it to finish or choose another --out "
        "for this export"
    )
    assert message == want
    assert "another export" not in message


def test_a_run_that_loses_the_race_by_microseconds_still_names_the_holder(tmp_path):
    """The holder takes the flock and only then writes who it is: the loser must wait for that
    name, not report 'another process'."""
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # locked, file still empty
    who = {"pid": 4242, "what": "conversion", "host": "h", "started": "2026-01-01 00:00:00 UTC"}
    late_name = (json.dumps({**who, "command": "vla0-data convert x"}) + "\n").encode()
    late = threading.Timer(0.2, lambda: os.pwrite(fd, late_name, 0))
    late.start()
    try:
        with pytest.raises(Vla0Error) as refused:
            FolderLock(out).__enter__()
    finally:
        late.join()
        os.close(fd)
    assert "a conversion (pid 4242, host h" in str(refused.value)
    assert ": vla0-data convert x) is writing into this folder" in str(refused.value)


def test_two_conversions_at_once_into_one_folder(bags, tmp_path):
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    for attempt in range(2):
        out = tmp_path / f"out{attempt}"
        cmd = [*CLI, "convert", *map(str, bags), "-p", str(spec_path), "--out", str(out)]
        runs = [
            subprocess.Popen(
                cmd,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
                cwd=ROOT,
            )
            for _ in range(2)
        ]
        try:
            results = [(p.wait(timeout=300), p.communicate()[1]) for p in runs]
        finally:
            for p in runs:
                procs.kill_group(p.pid)
        assert all(rc in (0, 2) for rc, _ in results), results
        assert any(rc == 0 for rc, _ in results), results
        for rc, err in results:
            if rc == 2:
                assert "vla0-data convert" in err and "is writing into this folder" in err, err
                assert "internal error" not in err
        assert not [p for p in out.rglob("*") if p.name.endswith(".tmp") or p.name == ".lock"]
        assert len(list(load_shards(out, masking=None))) == read_manifest(out).counts.frames["train"]


def test_temporary_names_are_unique_to_the_process(tmp_path):
    name = durable.temp_path(tmp_path / "x.parquet").name
    assert name == f".x.parquet.{socket.gethostname().replace(os.sep, '_')}.{os.getpid()}.tmp"
    assert durable.is_temp_name(name) and not durable.is_temp_name("x.parquet")


# -- no process outlives its owner --------------------------------------------------------------------


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_kill_9_of_a_parallel_conversion_leaves_no_process_behind(tmp_path, engine):
    if engine == "ray":
        pytest.importorskip("ray")
    bag = write_ros2_bag(tmp_path / "long", SynthConfig(duration_s=60.0, image_size=(320, 240)))
    again = shutil.copytree(bag, tmp_path / "long-again")  # two sources: work for both workers
    spec_path = tmp_path / "spec.toml"
    SPEC.save(spec_path)
    out = tmp_path / "out"
    cmd = [*CLI, "convert", str(bag), str(again), "-p", str(spec_path), "--out", str(out), "--workers", "2"]
    cmd += ["--engine", engine]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    eof = threading.Event()
    threading.Thread(target=lambda: (proc.stdout.read(), eof.set()), daemon=True).start()  # type: ignore[union-attr]
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(procs.session_members(proc.pid)) < 4:
            time.sleep(0.05)  # local: main, fork server, resource tracker, a worker; ray: more
        assert len(procs.session_members(proc.pid)) >= 4, "the pool never started"
        while time.time() < deadline and not list((out / ".work").glob("ep-*")):
            time.sleep(0.05)
        time.sleep(0.1)  # inside the write phase
        assert proc.poll() is None, "the run ended before the kill: it needs more work to stop"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.time() + 30
        while time.time() < deadline and procs.session_members(proc.pid):
            time.sleep(0.1)
        assert procs.session_members(proc.pid) == [], "workers outlived their killed owner"
        assert eof.wait(10), "something still holds the killed command's stdout open"
    finally:
        procs.kill_group(proc.pid)


def test_the_test_runner_kills_a_timed_out_commands_grandchildren():
    code = "import subprocess, time; subprocess.Popen(['sleep', '300']); time.sleep(300)"
    start = time.time()
    with pytest.raises(subprocess.TimeoutExpired) as e:
        procs.run([sys.executable, "-c", code], capture_output=True, timeout=2)
    assert time.time() - start < 30  # the grandchild held the pipes: without the kill, forever
    assert procs.session_members(e.value.pgid) == []  # type: ignore[attr-defined]


# -- durability -----------------------------------------------------------------------------------------


def test_every_final_file_is_flushed_before_its_rename_and_its_folder_after(bags, tmp_path, monkeypatch):
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src, dst) -> None:
        events.append(("replace", f"{os.path.realpath(src)} -> {os.path.realpath(dst)}"))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    out = convert([str(b) for b in bags], SPEC, tmp_path / "out").out_dir.resolve()
    finals = [out / "manifest.json", *sorted((out / "data").iterdir())]
    for final in finals:
        i = next(k for k, (e, what) in enumerate(events) if e == "replace" and what.endswith(f"-> {final}"))
        tmp = events[i][1].split(" -> ")[0]
        assert ("fsync", tmp) in events[:i], final
        assert ("fsync", str(final.parent)) in events[i + 1 :], final
    events.clear()
    monkeypatch.setenv("VLA0_FSYNC", "0")
    write_json_atomic(tmp_path / "x.json", {"a": 1})
    assert [e for e, _ in events] == ["replace"]


# -- unfinished conversions -------------------------------------------------------------------------------


def test_an_unfinished_conversion_says_so(tmp_path):
    out = tmp_path / "half"
    (out / ".work").mkdir(parents=True)
    message = "conversion not finished: no manifest.json; rerun convert"
    for reader in (read_manifest, load_shards):
        with pytest.raises(Vla0Error, match=message):
            reader(out)
    for args in (["validate", out], ["inspect", out], ["stats", out]):
        r = procs.run([*CLI, *args], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
