"""Storage failures: one line naming the URI and the cause, exit 2, nothing already written lost."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests import procs
from tests.storage.recordings import ROS_SPEC, write


def _cli(*args, env):
    return procs.run(
        [sys.executable, "-m", "vla0_data", *args], env=env, capture_output=True, text=True, timeout=300
    )


def _one_line(r) -> str:
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recording(s3, tmp_path_factory):
    local = write("ros1", tmp_path_factory.mktemp("rec"))
    return local, s3.upload(local, f"{s3.bucket('errors')}/run.bag")


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    return ROS_SPEC.save(tmp_path_factory.mktemp("spec") / "spec.toml")


def test_a_missing_bucket_and_a_missing_key_are_named(s3, recording):
    line = _one_line(_cli("inspect", "s3://no-such-bucket/run.bag", env=s3.env()))
    assert line == "vla0-data: error: s3://no-such-bucket/run.bag: no such bucket 'no-such-bucket'"
    line = _one_line(_cli("inspect", "s3://errors/missing.bag", env=s3.env()))
    assert line == "vla0-data: error: s3://errors/missing.bag: no such object or prefix"
    # the endpoint given on the command line travels with the URI, but is no part of its name
    env = {k: v for k, v in s3.env().items() if k != "VLA0_S3_ENDPOINT"}
    line = _one_line(_cli("inspect", "s3://errors/missing.bag", "--storage-endpoint", s3.endpoint, env=env))
    assert line == "vla0-data: error: s3://errors/missing.bag: no such object or prefix"


def test_an_unreachable_endpoint_is_named_and_the_output_already_there_is_kept(
    s3, recording, spec_path, tmp_path
):
    local, uri = recording
    out = tmp_path / "out"
    ok = _cli("convert", local, "-p", spec_path, "--out", out, env=s3.env())
    assert ok.returncode == 0, ok.stderr
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    dead = f"http://127.0.0.1:{_free_port()}"
    t = time.time()
    r = _cli(
        "convert", uri, "-p", spec_path, "--out", out, "--overwrite", "--storage-endpoint", dead, env=s3.env()
    )
    line = _one_line(r)
    assert line.startswith("vla0-data: error: s3://errors/run.bag: cannot reach the storage endpoint"), line
    assert time.time() - t < 120
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_wrong_credentials_are_named(tmp_path, spec_path):
    """A second moto server that checks signatures (INITIAL_NO_AUTH_ACTION_COUNT=0): the test
    credentials are unknown to it."""
    port = _free_port()
    env = {**os.environ, "INITIAL_NO_AUTH_ACTION_COUNT": "0"}
    server = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        r = _cli(
            "inspect",
            "s3://any-bucket/run.bag",
            env={**os.environ, "VLA0_S3_ENDPOINT": f"http://127.0.0.1:{port}"},
        )
        line = _one_line(r)
        assert line.startswith("vla0-data: error: s3://any-bucket/run.bag"), line  # or the object it tried
        assert ": access denied: check the credentials (AWS_ACCESS_KEY_ID, AWS_PROFILE)" in line, line
    finally:
        procs.kill_group(server.pid)
        server.wait()


def test_an_output_prefix_of_something_else_is_refused_and_left_as_it_was(s3, recording, spec_path, tmp_path):
    local, _ = recording
    other = tmp_path / "notes.txt"
    other.write_text("not a conversion")
    prefix = f"{s3.bucket('errors')}/occupied"
    s3.upload(other, f"{prefix}/notes.txt")
    line = _one_line(_cli("convert", local, "-p", spec_path, "--out", prefix, env=s3.env()))
    assert line.startswith(
        "vla0-data: error: s3://errors/occupied is not empty and holds no vla0-data conversion"
    ), line
    assert s3.keys(prefix) == ["notes.txt"]
    assert Path(s3.download(f"{prefix}/notes.txt", tmp_path / "back.txt")).read_text() == "not a conversion"


@pytest.mark.parametrize("command", ["convert", "export"])
def test_what_the_output_lock_meets_first_is_named_as_any_storage_failure(
    s3, recording, spec_path, tmp_path, command
):
    """The lock is an output's first request (through boto3, not pyarrow): no credentials, an
    endpoint that refuses, an http:// server named without its scheme, and a lock object that
    is not a lock's are each one line naming the lock and the cause."""
    local, _ = recording
    out = f"{s3.bucket('errors')}/{command}-locked"
    extra = ("--video", "image") if command == "export" else ()
    no_keys = {k: v for k, v in s3.env().items() if not k.startswith("AWS_")}
    no_keys.update(HOME=str(tmp_path), AWS_EC2_METADATA_DISABLED="true", AWS_REGION="us-east-1")
    host = s3.endpoint.removeprefix("http://")
    cases = [
        (
            no_keys,
            (),
            "no credentials found: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or AWS_PROFILE",
        ),
        (
            s3.env(),
            ("--storage-endpoint", f"http://127.0.0.1:{_free_port()}"),
            "cannot reach the storage endpoint",
        ),
        (s3.env(), ("--storage-endpoint", host), "an http:// server named without its scheme?"),
    ]
    for env, flags, said in cases:
        line = _one_line(_cli(command, local, "-p", spec_path, *extra, "--out", out, *flags, env=env))
        assert line.startswith(f"vla0-data: error: {out}/.lock: "), line
        assert said in line, line
    with s3.fs.open_output_stream(f"{out.removeprefix('s3://')}/.lock") as f:
        f.write(b"{cut sh")
    line = _one_line(_cli(command, local, "-p", spec_path, *extra, "--out", out, env=s3.env()))
    assert line == (
        f"vla0-data: error: {out}/.lock: not a lock object this tool wrote (unreadable); "
        "if no run is writing this output, delete it and run again"
    )
