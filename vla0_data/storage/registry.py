"""Scheme -> filesystem, in the spirit of rosbags' ``STORAGE_PLUGINS``: a new storage is one
module with a ``make(bucket, options)`` function and one entry in :data:`STORAGES`.

Schemes without an entry go to ``pyarrow.fs.FileSystem.from_uri`` (``gs://``, ``hdfs://``)
and then to ``fsspec`` (wrapped as a pyarrow filesystem), so any filesystem either resolves
is accepted. Filesystems are kept per (scheme, bucket, options, the AWS environment) for the
life of the process.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.storage import uri as _uri

# scheme -> module with make(bucket: str, options: dict[str, str]) -> pyarrow.fs.FileSystem
STORAGES: dict[str, str] = {
    "s3": "vla0_data.storage.s3",
}

# what, besides the URI, decides which server and which identity a filesystem talks to
ENVIRONMENT = (
    "VLA0_S3_ENDPOINT",
    "AWS_ENDPOINT_URL_S3",
    "AWS_ENDPOINT_URL",
    "AWS_REGION",
    "AWS_DEFAULT_REGION",
    "AWS_PROFILE",
    "AWS_ACCESS_KEY_ID",
    "AWS_SECRET_ACCESS_KEY",
    "AWS_SESSION_TOKEN",
)
_CACHE: dict[tuple[Any, ...], Any] = {}


def filesystem(location: str) -> tuple[Any, str]:
    """(``pyarrow.fs.FileSystem``, the path within it) for a URI."""
    scheme, path, opts = _uri.split(location)
    bucket = path.split("/", 1)[0]
    key = (scheme, bucket, tuple(sorted(opts.items())), tuple(os.environ.get(v) for v in ENVIRONMENT))
    fs = _CACHE.get(key)
    if fs is None:
        fs = _CACHE[key] = _make(scheme, bucket, opts, location)
    return fs, path


def _make(scheme: str, bucket: str, opts: dict[str, str], location: str) -> Any:
    module = STORAGES.get(scheme)
    if module is not None:
        return importlib.import_module(module).make(bucket, opts)
    try:
        import pyarrow.fs as pafs
    except ImportError:
        raise Vla0Error(f"{_uri.display(location)}: reading object storage needs vla0-data[s3]") from None
    try:
        return pafs.FileSystem.from_uri(_uri.join(scheme, bucket, opts))[0]
    except (pafs.ArrowInvalid, pafs.ArrowNotImplementedError, OSError):
        pass
    try:
        import fsspec
        from pyarrow.fs import FSSpecHandler, PyFileSystem

        return PyFileSystem(FSSpecHandler(fsspec.filesystem(scheme, **opts)))
    except (ImportError, ValueError) as e:
        raise Vla0Error(
            f"{_uri.display(location)}: no filesystem for {scheme}:// (neither pyarrow.fs nor fsspec "
            f"resolves it: {e})"
        ) from None
