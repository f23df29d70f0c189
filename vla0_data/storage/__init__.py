"""Recordings and shards in object storage (``s3://``, ``gs://``, any ``pyarrow.fs`` or ``fsspec``
scheme), behind the same calls as local paths.

One job per module: ``uri`` (what a location string is, and glob expansion), ``registry``
(scheme -> filesystem: a new storage is one module and one entry), ``s3`` (S3 and its
compatibles: endpoint, region, credentials as the AWS tools take them), ``errors`` (a storage
failure as one line naming the URI), ``rpath`` (a read-only ``pathlib``-like view of a remote
object, for readers that take paths), ``lock`` (one writer per output prefix: a lease object)
and ``commit`` (writing an output where there is no rename: objects PUT whole, stale ones
deleted, the manifest last; or a locally built output published so). Nothing here is
imported for a local path: the core install needs no storage library.
"""

from vla0_data.storage.uri import display, expand_sources, is_uri, with_endpoint

__all__ = ["display", "expand_sources", "is_uri", "with_endpoint"]
