"""How objects are read: in cached blocks (a settled object costs one GET per block however often
it is opened), objects this process wrote read back from memory, and one lookup per object while
a recording is opened. Each read gives the object's bytes exactly, and a rewrite is never hidden."""

from __future__ import annotations

import random

import pytest

from tests.storage.recordings import write
from vla0_data.errors import Vla0Error
from vla0_data.sources import detect_format
from vla0_data.storage import blocks, commit, written
from vla0_data.storage.rpath import RemotePath, list_in_look, one_look


class Counting:
    """A pyarrow filesystem's calls counted (the filesystem itself is a C type, not patchable)."""

    def __init__(self, fs):
        self.fs, self.calls = fs, {"get_file_info": 0, "open_input_file": 0}

    def __getattr__(self, name):
        attr = getattr(self.fs, name)
        if name in self.calls:

            def counted(*a, **k):
                self.calls[name] += 1
                return attr(*a, **k)

            return counted
        return attr


@pytest.fixture
def counted(monkeypatch):
    made: list[Counting] = []
    real = RemotePath.arrow

    def arrow(self):
        fs, path = real(self)
        made.append(Counting(fs))
        return made[-1], path

    monkeypatch.setattr(RemotePath, "arrow", arrow)

    def total(name):
        return sum(c.calls[name] for c in made)

    return total


@pytest.fixture
def fresh_caches():
    blocks.CACHE.clear()
    written.clear()
    yield
    blocks.CACHE.clear()
    written.clear()


def _object(s3, name: str, size: int, seed: int = 0) -> tuple[str, bytes]:
    data = random.Random(seed).randbytes(size)
    with s3.fs.open_output_stream(f"{s3.bucket('reads')[5:]}/{name}") as f:
        f.write(data)
    return f"s3://reads/{name}", data


def test_any_seek_and_read_gives_the_objects_bytes(s3, fresh_caches, monkeypatch):
    monkeypatch.setattr(blocks, "BLOCK", 1000)  # many block boundaries in a small object
    uri, data = _object(s3, "ranges.bin", 25_000)
    rng = random.Random(1)
    with RemotePath(uri).open() as f:
        for _ in range(300):
            at, n = rng.randrange(0, len(data) + 50), rng.randrange(0, 4000)
            f.seek(at)
            assert f.read(n) == data[at : at + n]
        f.seek(-10, 2)
        assert f.read() == data[-10:]
    assert RemotePath(uri).read_bytes() == data


def test_a_settled_object_is_fetched_once_however_often_it_is_opened(s3, fresh_caches, counted, monkeypatch):
    uri, data = _object(s3, "settled.bin", 3 * blocks.BLOCK + 17)
    monkeypatch.setattr(blocks, "SETTLED_S", -3600.0)  # as if written an hour ago
    for _ in range(3):
        with RemotePath(uri).open() as f:
            f.seek(blocks.BLOCK + 5)
            assert f.read(100) == data[blocks.BLOCK + 5 : blocks.BLOCK + 105]
            f.seek(0)
            assert f.read() == data
    assert counted("open_input_file") == 1


def test_an_object_written_moments_ago_is_read_afresh_after_a_rewrite(s3, fresh_caches):
    """Its last-modified time may not change within the second, so nothing of it is kept."""
    uri, first = _object(s3, "fresh.bin", 5000, seed=1)
    assert RemotePath(uri).read_bytes() == first
    _, second = _object(s3, "fresh.bin", 5000, seed=2)
    assert RemotePath(uri).read_bytes() == second != first


def test_an_object_this_process_wrote_is_read_back_without_a_request(s3, fresh_caches, counted, tmp_path):
    s3.bucket("reads")
    with written.session():
        commit.put_bytes(b"part bytes", "s3://reads/kept/a.json")
        assert RemotePath("s3://reads/kept/a.json").read_bytes() == b"part bytes"
        assert counted("get_file_info") == counted("open_input_file") == 0
        commit.delete_object("s3://reads/kept/a.json")
        with pytest.raises(Vla0Error, match=r"s3://reads/kept/a\.json: no such object"):
            RemotePath("s3://reads/kept/a.json").read_bytes()
        commit.put_bytes(b"old", "s3://reads/kept/b/c.json")
        commit.delete_prefix("s3://reads/kept")
        assert written.written("s3://reads/kept/b/c.json") is None
        commit.put_bytes(b"kept until the session ends", "s3://reads/kept/d.json")
    assert written.written("s3://reads/kept/d.json") is None


def test_outside_a_session_nothing_written_is_kept(s3, fresh_caches):
    """A worker that lives on between runs (a pool's, a Ray cluster's) reads what the store
    holds now, not what it wrote itself in an earlier run."""
    s3.bucket("reads")
    commit.put_bytes(b"run 1", "s3://reads/later/part")
    with s3.fs.open_output_stream("reads/later/part") as f:  # another process, another run
        f.write(b"run 2")
    assert RemotePath("s3://reads/later/part").read_bytes() == b"run 2"


def test_a_file_too_large_to_keep_is_put_and_forgotten(s3, fresh_caches, tmp_path, monkeypatch):
    s3.bucket("reads")
    monkeypatch.setattr(written, "LARGEST", 10)
    big = tmp_path / "big.bin"
    big.write_bytes(b"x" * 100)
    with written.session():
        commit.put_bytes(b"small", "s3://reads/big.bin")
        assert written.written("s3://reads/big.bin") == b"small"
        commit.put_file(big, "s3://reads/big.bin")
        assert written.written("s3://reads/big.bin") is None
    assert RemotePath("s3://reads/big.bin").read_bytes() == b"x" * 100


def test_one_look_asks_after_each_object_once(s3, fresh_caches, counted):
    uri, _ = _object(s3, "looked.bin", 10)
    with one_look():
        for _ in range(4):
            p = RemotePath(uri)
            assert p.exists() and p.is_file() and p.stat().st_size == 10
    assert counted("get_file_info") == 1
    for _ in range(2):
        RemotePath(uri).exists()
    assert counted("get_file_info") == 3


def test_the_block_cache_stays_within_its_capacity():
    cache = blocks.BlockCache(10)
    for i in range(5):
        cache.put((i,), b"abcd")
    assert [cache.get((i,)) is not None for i in range(5)] == [False, False, False, True, True]
    cache.put((9,), b"x" * 11)
    assert cache.get((9,)) is None


def test_puts_behind_are_made_in_order_and_all_made_when_the_block_ends(s3, fresh_caches):
    s3.bucket("reads")
    with written.session(), commit.puts_behind(depth=2):
        for i in range(12):
            commit.put_bytes(str(i).encode(), "s3://reads/behind/x")
        assert RemotePath("s3://reads/behind/x").read_bytes() == b"11"  # readable here at once
    written.clear()
    assert RemotePath("s3://reads/behind/x").read_bytes() == b"11"  # and in the store


def test_a_put_behind_that_fails_is_raised_when_the_block_ends_naming_the_uri(s3, fresh_caches):
    with (
        pytest.raises(Vla0Error, match=r"s3://no-such-bucket-here/a: no such bucket"),
        commit.puts_behind(),
    ):
        commit.put_bytes(b"a", "s3://no-such-bucket-here/a")
    assert written.written("s3://no-such-bucket-here/a") is None  # not in the store: not read back
    # the caller's own error comes first
    with pytest.raises(RuntimeError, match="the caller's own"), commit.puts_behind():
        commit.put_bytes(b"a", "s3://no-such-bucket-here/b")
        raise RuntimeError("the caller's own")


def test_an_object_whose_put_is_still_being_made_is_never_dropped(s3, fresh_caches, monkeypatch):
    s3.bucket("reads")
    monkeypatch.setattr(written, "_KEPT", blocks.BlockCache(10))  # room for one object
    with written.session(), commit.puts_behind(depth=8):
        for i in range(6):
            commit.put_bytes(f"object {i}".encode(), f"s3://reads/pending/{i}")
        assert [RemotePath(f"s3://reads/pending/{i}").read_bytes() for i in range(6)] == [
            f"object {i}".encode() for i in range(6)
        ]


def test_a_folder_listed_in_a_look_answers_for_what_is_in_it(s3, fresh_caches, counted):
    for name in ("folder/a.bin", "folder/sub/b.bin"):
        _object(s3, name, 10)
    asked = [
        "folder/a.bin",
        "folder/missing.txt",
        "folder/missing/deeper.txt",
        "folder/a.bin/under-a-file",
        "folder/sub",
        "folder/sub/b.bin",
    ]

    def state(key: str) -> tuple[bool, bool]:
        p = RemotePath(f"s3://reads/{key}")
        return p.exists(), p.is_dir()

    truth = [state(k) for k in asked]
    assert truth == [
        (True, False),
        (False, False),
        (False, False),
        (False, False),
        (True, True),
        (True, False),
    ]
    before = counted("get_file_info")
    with one_look():
        list_in_look(RemotePath("s3://reads/folder"))
        assert counted("get_file_info") == before + 1
        seen = [state(k) for k in asked]
        assert seen == truth
        assert counted("get_file_info") == before + 2  # folder/sub/b.bin: in a folder not listed
        files = sorted(p.name for p in RemotePath("s3://reads/folder").rglob("*") if p.is_file())
        assert files == ["a.bin", "b.bin"]
        assert counted("get_file_info") == before + 3  # a folder in it: the tree is listed whole
        list_in_look(RemotePath("s3://reads/folder/sub"))
        assert sorted(p.name for p in RemotePath("s3://reads/folder/sub").rglob("*")) == ["b.bin"]
        assert counted("get_file_info") == before + 4  # no folder in it: its listing is its tree


def test_detecting_a_format_in_s3_takes_a_lookup_and_a_listing(s3, fresh_caches, counted, tmp_path):
    bag = s3.upload(write("ros2-mcap", tmp_path), f"{s3.bucket('reads')}/detect/bag")
    mcap = s3.upload(write("mcap", tmp_path), f"{s3.bucket('reads')}/detect/plain.mcap")
    assert detect_format(bag) == "rosbag"
    assert counted("get_file_info") == 2  # the folder, then what is in it (manifest, .work, ...)
    assert detect_format(mcap) == "mcap"
    assert counted("get_file_info") == 3


@pytest.mark.parametrize("kind", ["ros2-mcap", "ros1"])
def test_a_conversion_asks_after_each_object_of_its_sources_once(
    s3, fresh_caches, monkeypatch, kind, tmp_path
):
    """The checks, the scan and the writing each open the recording afresh; under its sources a
    run looks each object and folder up once (sources_held), where every phase asked again."""
    from pyarrow.fs import FileSelector

    from tests.storage.recordings import spec_for
    from vla0_data.convert.run import convert

    local = write(kind, tmp_path)
    uri = s3.upload(local, f"{s3.bucket('reads')}/held/{kind}/{local.name}")
    asked: list[tuple[str, str]] = []  # (a lookup or a listing, the path)
    real = RemotePath.arrow

    class Asking:
        def __init__(self, fs):
            self.fs = fs

        def __getattr__(self, name):
            attr = getattr(self.fs, name)
            if name != "get_file_info":
                return attr

            def ask(what):
                asked.append(("ls", what.base_dir) if isinstance(what, FileSelector) else ("info", what))
                return attr(what)

            return ask

    monkeypatch.setattr(RemotePath, "arrow", lambda self: (Asking(real(self)[0]), real(self)[1]))
    out = convert([uri], spec_for(kind), f"{s3.bucket('reads')}/held-out/{kind}", workers=1)
    assert sum(out.manifest.counts.frames.values()) > 0
    under = [a for a in asked if a[1].startswith(uri.removeprefix("s3://"))]
    assert under and len(under) == len(set(under)), sorted(under)
