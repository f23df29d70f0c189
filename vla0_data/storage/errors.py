"""A storage failure as one line naming the URI and the cause (bucket, key, credentials,
endpoint), raised as :class:`~vla0_data.errors.Vla0Error`."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from vla0_data.errors import Vla0Error
from vla0_data.storage.uri import display

_CAUSES = (
    (("nosuchbucket", "bucket does not exist", "bucket not found"), "no such bucket"),
    (
        (
            "invalidaccesskeyid",
            "signaturedoesnotmatch",
            "access denied",
            "access_denied",
            "accessdenied",
            "forbidden",
        ),
        "access denied: check the credentials (AWS_ACCESS_KEY_ID, AWS_PROFILE) and the bucket's policy",
    ),
    (
        ("unable to locate credentials", "no credentials", "nocredentials"),
        "no credentials found: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or AWS_PROFILE",
    ),
    (
        ("ssl connect error", "wrong version number", "ssl routines"),
        "the TLS handshake with the storage endpoint failed: an http:// server named without its "
        "scheme? (an endpoint without one is taken as https://)",
    ),
    (
        ("couldn't connect", "could not connect", "connection refused", "curl error", "timed out", "resolve"),
        "cannot reach the storage endpoint (check --storage-endpoint / VLA0_S3_ENDPOINT)",
    ),
    (("path does not exist", "nosuchkey", "not found", "no such file"), "no such object"),
)


def cause(e: BaseException) -> str:
    """What went wrong, in words, from a pyarrow/fsspec error."""
    text = " ".join(str(e).split())
    low = text.lower()
    for needles, what in _CAUSES:
        if any(n in low for n in needles):
            return what
    return text if len(text) < 240 else text[:237] + "..."


def refused(location: str, e: BaseException) -> Vla0Error:
    return Vla0Error(f"{display(location)}: {cause(e)}")


@contextmanager
def storage_errors(location: str) -> Iterator[None]:
    """OSError (how pyarrow reports every S3 failure) as one line naming ``location``."""
    try:
        yield
    except Vla0Error:
        raise
    except (OSError, ValueError) as e:
        raise refused(location, e) from None


def not_found(location: str) -> Vla0Error:
    """What is missing: the bucket, or the object (prefix) in it."""
    from pyarrow.fs import FileType

    from vla0_data.storage.registry import filesystem

    fs, path = filesystem(location)
    bucket = path.split("/", 1)[0]
    with storage_errors(location):
        gone = fs.get_file_info(bucket).type == FileType.NotFound
    what = f"no such bucket {bucket!r}" if gone else "no such object or prefix"
    return Vla0Error(f"{display(location)}: {what}")
