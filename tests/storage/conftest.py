"""A real S3 server on loopback for the storage tests: moto's server mode in a thread of the
test process, on 127.0.0.1 with a free port, torn down after the session. The code under test
talks HTTP to it through pyarrow.fs (and boto3 for the lock), exactly as to a real bucket."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests import procs

CREDENTIALS = {
    "AWS_ACCESS_KEY_ID": "vla0-test",
    "AWS_SECRET_ACCESS_KEY": "vla0-test-secret",
    "AWS_REGION": "us-east-1",
    "AWS_DEFAULT_REGION": "us-east-1",
}


@dataclass(frozen=True)
class S3:
    endpoint: str  # http://127.0.0.1:PORT
    fs: object  # a pyarrow S3FileSystem on it, for the tests' own uploads and checks

    def bucket(self, name: str) -> str:
        from pyarrow.fs import FileType

        if self.fs.get_file_info(name).type == FileType.NotFound:
            self.fs.create_dir(name)
        return f"s3://{name}"

    def upload(self, local: Path, uri: str) -> str:
        from pyarrow.fs import LocalFileSystem, copy_files

        copy_files(str(local), uri.removeprefix("s3://"), LocalFileSystem(), self.fs)
        return uri

    def download(self, uri: str, local: Path) -> Path:
        from pyarrow.fs import LocalFileSystem, copy_files

        copy_files(uri.removeprefix("s3://"), str(local), self.fs, LocalFileSystem())
        return local

    def keys(self, uri: str) -> list[str]:
        from pyarrow.fs import FileSelector, FileType

        base = uri.removeprefix("s3://")
        infos = self.fs.get_file_info(FileSelector(base, recursive=True, allow_not_found=True))
        return sorted(i.path[len(base) + 1 :] for i in infos if i.type == FileType.File)

    def env(self, **extra: str) -> dict[str, str]:
        """The environment for a command-line run against this server."""
        return {**os.environ, "VLA0_S3_ENDPOINT": self.endpoint, **extra}

    def cli(self, *args: object, **extra: str) -> subprocess.CompletedProcess:
        """``vla0-data ARGS`` against this server, under procs' process-group cleanup."""
        return procs.run(
            [sys.executable, "-m", "vla0_data", *args],
            env=self.env(**extra),
            capture_output=True,
            text=True,
            timeout=600,
        )


@pytest.fixture(scope="session")
def s3(tmp_path_factory) -> Iterator[S3]:
    from pyarrow.fs import S3FileSystem

    from vla0_data.storage.local_server import environment, serve

    with (
        environment(**CREDENTIALS, VLA0_STAGING_DIR=str(tmp_path_factory.mktemp("staging"))),
        serve() as endpoint,
        environment(VLA0_S3_ENDPOINT=endpoint),
    ):
        host = endpoint.removeprefix("http://")
        yield S3(endpoint, S3FileSystem(endpoint_override=host, scheme="http", allow_bucket_creation=True))


@pytest.fixture
def s3_requests(s3, monkeypatch) -> list[tuple[str, str]]:
    """(method, key) of every request the S3 server answers during the test."""
    from urllib.parse import unquote, urlsplit

    import werkzeug.serving

    seen: list[tuple[str, str]] = []

    def log_request(handler, code="-", size="-") -> None:
        seen.append((handler.command, unquote(urlsplit(handler.path).path).lstrip("/")))

    monkeypatch.setattr(werkzeug.serving.WSGIRequestHandler, "log_request", log_request)
    return seen
