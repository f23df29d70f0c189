"""S3 and its compatibles (MinIO, Ceph, R2, a local moto server) through ``pyarrow.fs.S3FileSystem``.

Credentials come as the AWS tools take them: ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY``
(``AWS_SESSION_TOKEN``), ``AWS_PROFILE`` and ``~/.aws/credentials``, instance roles: the AWS
SDK's default chain, which pyarrow uses. The endpoint is the URI's ``endpoint_override`` option
(what ``--storage-endpoint`` and the pipeline spec's ``[storage] endpoint`` put there), else
``VLA0_S3_ENDPOINT``, else ``AWS_ENDPOINT_URL_S3``/``AWS_ENDPOINT_URL`` (read here: pyarrow
itself ignores them), else AWS. ``AWS_REGION``/``AWS_DEFAULT_REGION`` or the option ``region``
set the region.
"""

from __future__ import annotations

import os
from typing import Any

ENDPOINT_VARS = ("VLA0_S3_ENDPOINT", "AWS_ENDPOINT_URL_S3", "AWS_ENDPOINT_URL")


def endpoint(options: dict[str, str]) -> str | None:
    return options.get("endpoint_override") or next(
        (os.environ[v] for v in ENDPOINT_VARS if os.environ.get(v)), None
    )


def make(bucket: str, options: dict[str, str]) -> Any:
    from pyarrow.fs import S3FileSystem

    kw: dict[str, Any] = {
        "connect_timeout": float(options.get("connect_timeout", 5)),
        "request_timeout": float(options.get("request_timeout", 60)),
        "retry_strategy": _retries(int(options.get("retries", 3))),
        # an object written whole is one PUT, not a multipart upload's three requests; a failure
        # (no such bucket) is then reported when the object is closed, where it is still caught
        "allow_delayed_open": True,
    }
    url = endpoint(options)
    if url:
        scheme, _, host = url.partition("://")
        if not host:
            scheme, host = "https", url
        kw["endpoint_override"] = host.rstrip("/")
        kw["scheme"] = scheme
        kw["force_virtual_addressing"] = False
    region = options.get("region") or os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION")
    if region:
        kw["region"] = region
    return S3FileSystem(**kw)


def _retries(n: int) -> Any:
    from pyarrow.fs import AwsStandardS3RetryStrategy

    return AwsStandardS3RetryStrategy(max_attempts=n)
