"""One writer per output prefix in object storage: a lock object with a lease.

``PREFIX/.lock`` holds the owner's token, host, pid and the lease's end. It is created with a
conditional PUT (``If-None-Match: *``): of two runs, exactly one creates it and the other is
refused in one line naming the holder. A live holder renews its lease every third of it with
``If-Match`` on the ETag it wrote, so a run that lost its lock (its lease ran out while it was
stopped, and another run took over) finds out at its next renewal or, at the latest, before it
writes the manifest, and stops without committing. A lease that ran out (its holder was killed)
is taken over with ``If-Match`` on the expired object's ETag, so two runs cannot both take it;
a holder that ran on this machine and is dead is taken over at once.

Conditional writes go through boto3 (the ``s3`` extra). A store that does not support them, or
a scheme other than ``s3://``, gets the best effort: the lock is written, read back after a
moment, and must still hold this run's token; the manifest is written only after the same check.
Either way the outputs under a prefix are a function of the inputs and the config, so two runs
that both pass with the same fingerprint write the same bytes.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from types import TracebackType
from typing import Any

from vla0_data.errors import Vla0Error
from vla0_data.storage import uri as _uri
from vla0_data.storage.errors import refused

LOCK = ".lock"
LEASE_S = float(os.environ.get("VLA0_LOCK_LEASE_S", 120))
SETTLE_S = 0.2  # best effort: how long a racing writer has to overwrite our lock before we read back


class Conflict(Exception):
    """A conditional write found the object not as expected."""


_CLIENTS: dict[tuple[Any, ...], Any] = {}


def _client(endpoint: str | None, region: str) -> Any:
    """A boto3 S3 client, one per endpoint, region and AWS environment for the process: making
    one (its service model loaded, its methods built) takes about a tenth of a second."""
    from vla0_data.storage.registry import ENVIRONMENT

    key = (endpoint, region, tuple(os.environ.get(v) for v in ENVIRONMENT))
    if key not in _CLIENTS:
        import boto3
        from botocore.config import Config

        _CLIENTS[key] = boto3.client(
            "s3",
            endpoint_url=endpoint,
            region_name=region,
            config=Config(retries={"max_attempts": 3}, connect_timeout=5),
        )
    return _CLIENTS[key]


@contextmanager
def _boto_errors() -> Iterator[None]:
    """botocore's failures (no credentials, an endpoint that refuses, an error response) as the
    OSError that pyarrow raises for the same failure, so that both reach the user alike."""
    from botocore.exceptions import BotoCoreError, ClientError

    try:
        yield
    except (BotoCoreError, ClientError) as e:
        raise OSError(str(e)) from None


class _Conditional:
    """Lock object I/O with S3 conditional writes (boto3)."""

    def __init__(self, location: str) -> None:
        from vla0_data.storage.s3 import endpoint

        self.location = location
        _, path, opts = _uri.split(location)
        self.bucket, _, self.key = path.partition("/")
        region = opts.get("region") or os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION")
        url = endpoint(opts)
        if url and "://" not in url:  # as pyarrow takes an endpoint without a scheme
            url = f"https://{url}"
        with _boto_errors():
            self.client = _client(url, region or "us-east-1")

    def read(self) -> tuple[dict[str, Any], str] | None:
        from botocore.exceptions import ClientError

        with _boto_errors():
            try:
                r = self.client.get_object(Bucket=self.bucket, Key=self.key)
            except ClientError as e:
                if e.response.get("Error", {}).get("Code") in ("NoSuchKey", "404"):
                    return None
                raise
            body = r["Body"].read()
        return _parsed(body, self.location), r["ETag"]

    def write(self, doc: dict[str, Any], etag: str | None) -> str:
        """Create (``etag`` None) or replace the object with that ETag; Conflict otherwise."""
        from botocore.exceptions import ClientError

        cond = {"IfMatch": etag} if etag else {"IfNoneMatch": "*"}
        with _boto_errors():
            try:
                r = self.client.put_object(
                    Bucket=self.bucket, Key=self.key, Body=json.dumps(doc).encode(), **cond
                )
            except ClientError as e:
                code = e.response.get("Error", {}).get("Code")
                if code in ("PreconditionFailed", "ConditionalRequestConflict", "412", "409"):
                    raise Conflict from None
                if code in ("NotImplemented", "501"):
                    raise NotImplementedError from None
                raise
        return r["ETag"]

    def delete(self) -> None:
        with _boto_errors():
            self.client.delete_object(Bucket=self.bucket, Key=self.key)


def _parsed(body: bytes, location: str) -> dict[str, Any]:
    """A lock object's document; one that is not a lock's (cut short, written by another tool) is
    refused with the way out, since no run can take it over."""
    try:
        doc = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        doc = None
    if not isinstance(doc, dict):
        raise Vla0Error(
            f"{_uri.display(location)}: not a lock object this tool wrote (unreadable); if no run is "
            "writing this output, delete it and run again"
        )
    return doc


class _BestEffort:
    """Lock object I/O through pyarrow.fs alone: plain PUTs, checked by reading back."""

    def __init__(self, location: str) -> None:
        from vla0_data.storage.registry import filesystem

        self.location = location
        self.fs, self.path = filesystem(location)

    def read(self) -> tuple[dict[str, Any], str] | None:
        from pyarrow.fs import FileType

        if self.fs.get_file_info(self.path).type == FileType.NotFound:
            return None
        with self.fs.open_input_stream(self.path) as f:
            doc = _parsed(f.read(), self.location)
        return doc, doc.get("token", "")

    def write(self, doc: dict[str, Any], etag: str | None) -> str:
        with self.fs.open_output_stream(self.path) as f:
            f.write(json.dumps(doc).encode())
        time.sleep(SETTLE_S)
        now = self.read()
        if now is None or now[0].get("token") != doc["token"]:
            raise Conflict
        return doc["token"]

    def delete(self) -> None:
        self.fs.delete_file(self.path)


def _live(doc: dict[str, Any]) -> bool:
    """The lease has not run out, and its holder, if it ran on this machine, is still alive (a
    run killed here is taken over at once, as a local folder's lock is)."""
    if float(doc.get("expires_unix", 0)) <= time.time():
        return False
    if doc.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(doc.get("pid", 0)), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, OverflowError):
        return True
    return True


class PrefixLock:
    """``with PrefixLock("s3://bucket/out"):`` for the duration of a run that writes there."""

    def __init__(self, location: str, what: str = "conversion", lease_s: float = LEASE_S) -> None:
        self.location = location
        self.what = what
        self.lease_s = lease_s
        self.token = uuid.uuid4().hex
        self.stale: dict[str, Any] | None = None  # the expired lock this run took over
        self._lock_uri = _uri.child(location, LOCK)
        self._io: Any = None
        self._etag: str | None = None
        self._lost = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _doc(self) -> dict[str, Any]:
        return {
            "token": self.token,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "what": self.what,
            "expires_unix": time.time() + self.lease_s,
        }

    def _make_io(self) -> Any:
        if _uri.scheme(self.location) == "s3":
            try:
                return _Conditional(self._lock_uri)
            except ImportError:
                pass
        return _BestEffort(self._lock_uri)

    def __enter__(self) -> PrefixLock:
        try:
            self._io = self._make_io()
            self._acquire()
        except (OSError, ValueError) as e:
            raise refused(self._lock_uri, e) from None
        self._thread = threading.Thread(target=self._renew, name="vla0-lease", daemon=True)
        self._thread.start()
        return self

    def _acquire(self) -> None:
        for _ in range(3):
            held = self._io.read()
            if held is not None and _live(held[0]) and held[0].get("token") != self.token:
                self._refuse(held[0])
            try:
                self._etag = self._write(held[1] if held else None)
                self.stale = held[0] if held else None
                return
            except Conflict:
                continue  # another run wrote it between our read and our write: look again
        held = self._io.read()
        self._refuse(held[0] if held else {})

    def _write(self, etag: str | None) -> str:
        try:
            return self._io.write(self._doc(), etag)
        except NotImplementedError:  # the store has no conditional writes
            self._io = _BestEffort(self._lock_uri)
            return self._io.write(self._doc(), etag)

    def _refuse(self, doc: dict[str, Any]) -> None:
        who = f"{doc.get('host', '?')} pid {doc.get('pid', '?')}"
        left = max(0.0, float(doc.get("expires_unix", 0)) - time.time())
        raise Vla0Error(
            f"{_uri.display(self.location)}: another {doc.get('what', self.what)} is writing into this "
            f"prefix ({who}, lease {left:.0f} s left); wait for it to finish or choose another --out"
        )

    def _renew(self) -> None:
        while not self._stop.wait(self.lease_s / 3):
            try:
                self._etag = self._io.write(self._doc(), self._etag)
            except Conflict:
                self._lost = True
                return
            except (OSError, ValueError):
                continue  # a passing network error: the next renewal tries again

    def check(self) -> None:
        """Still ours (before a commit): the lease was renewed and the object holds our token."""
        held = None if self._lost else self._io.read()
        if held is None or held[0].get("token") != self.token:
            raise Vla0Error(
                f"{_uri.display(self.location)}: this run lost its lock (its lease ran out and another run "
                "took over); nothing was committed: rerun to resume"
            )

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        try:
            held = self._io.read()
            if held is not None and held[0].get("token") == self.token:
                self._io.delete()
        except (OSError, ValueError):
            pass  # the lease runs out on its own
