"""A local S3 server for trying object storage out, for tests and for benchmarks: moto's server
mode on loopback (``pip install 'moto[server]'``, in the ``dev`` extra). Nothing leaves the
machine; the data lives in the server's memory and goes with it.

    python -m vla0_data.storage.local_server --port 9000 --bucket demo

prints ``VLA0_S3_ENDPOINT=http://127.0.0.1:9000`` and serves until interrupted. Any credentials
are accepted (set ``AWS_ACCESS_KEY_ID``/``AWS_SECRET_ACCESS_KEY`` to anything).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress


@contextmanager
def serve(port: int = 0, buckets: Sequence[str] = (), host: str = "127.0.0.1") -> Iterator[str]:
    """A moto S3 server in a thread of this process for the block; yields its endpoint URL."""
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    server = ThreadedMotoServer(ip_address=host, port=port, verbose=False)
    server.start()
    try:
        bound_host, bound_port = server.get_host_and_port()
        endpoint = f"http://{bound_host}:{bound_port}"
        if buckets:
            from pyarrow.fs import S3FileSystem

            fs = S3FileSystem(
                endpoint_override=f"{bound_host}:{bound_port}",
                scheme="http",
                allow_bucket_creation=True,
                access_key="local",
                secret_key="local",
                region="us-east-1",
            )
            for b in buckets:
                fs.create_dir(b)
        yield endpoint
    finally:
        server.stop()


@contextmanager
def environment(**values: str) -> Iterator[None]:
    """These environment variables set for the block, the previous values back after it."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vla0_data.storage.local_server", description=__doc__)
    ap.add_argument("--port", type=int, default=9000)
    ap.add_argument("--bucket", action="append", default=[], help="create this bucket (repeatable)")
    args = ap.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with serve(args.port, args.bucket) as endpoint:
        print(f"VLA0_S3_ENDPOINT={endpoint}", flush=True)
        with suppress(KeyboardInterrupt):
            while not stop.wait(0.5):  # a timed wait: the signal handler runs between waits
                pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
