"""Location strings: a local path, or a URI (``scheme://bucket/key?options``).

Options ride in the query (``?endpoint_override=http://127.0.0.1:9000``, as
``pyarrow.fs.FileSystem.from_uri`` spells them), so a URI handed to a worker process or a Ray
task is all it needs to reach its data. :func:`display` is the URI without them, for messages,
manifests and the shards' source names.
"""

from __future__ import annotations

import fnmatch
import os
import re
from collections.abc import Sequence
from urllib.parse import parse_qsl, urlencode

_URI = re.compile(r"^([a-zA-Z][a-zA-Z0-9+.-]*)://")
_GLOB = re.compile(r"[*\[]")  # "?" starts a URI's options, so it is no wildcard here


def is_uri(location: str | os.PathLike[str]) -> bool:
    """``s3://...``, ``gs://...`` and the like; ``file://`` and plain paths are local."""
    m = _URI.match(str(location)) if isinstance(location, str) else None
    return m is not None and m.group(1).lower() != "file"


def scheme(uri: str) -> str:
    return uri.split("://", 1)[0].lower()


def split(uri: str) -> tuple[str, str, dict[str, str]]:
    """(scheme, ``bucket/key`` without a trailing slash, query options)."""
    head, rest = uri.split("://", 1)
    path, _, query = rest.partition("?")
    return head.lower(), path.rstrip("/"), dict(parse_qsl(query))


def join(scheme_: str, path: str, options: dict[str, str]) -> str:
    query = f"?{urlencode(sorted(options.items()))}" if options else ""
    return f"{scheme_}://{path}{query}"


def child(uri: str, *names: str) -> str:
    """``uri / names``, options kept."""
    s, path, opts = split(uri)
    return join(s, "/".join([path, *(n.strip("/") for n in names if n)]), opts)


def under(base: str, *names: str) -> str:
    """``names`` under a local folder or a URI prefix (whose options stay at its end)."""
    return child(base, *names) if is_uri(base) else os.path.join(base, *names)


def display(location: str | os.PathLike[str]) -> str:
    """The location without its query options (endpoints are no part of a recording's name)."""
    text = str(location)
    return text.split("?", 1)[0].rstrip("/") if is_uri(text) else text


def name(location: str) -> str:
    return display(location).rsplit("/", 1)[-1]


def with_endpoint(location: str, endpoint: str | None, region: str | None = None) -> str:
    """An ``s3://`` URI that names ``endpoint`` and ``region`` (unless it names them already);
    other locations as they are."""
    if not (endpoint or region) or not is_uri(location) or scheme(location) != "s3":
        return location
    s, path, opts = split(location)
    if endpoint:
        opts.setdefault("endpoint_override", endpoint)
    if region:
        opts.setdefault("region", region)
    return join(s, path, opts)


def expand_sources(
    sources: Sequence[str], endpoint: str | None = None, region: str | None = None
) -> list[str]:
    """Each URI with ``endpoint`` applied; a URI with glob characters in its last parts expands
    to the sorted objects and folders it matches (none is an error). Local paths as given: the
    shell expands their globs."""
    from vla0_data.errors import Vla0Error

    out: list[str] = []
    for s in sources:
        s = with_endpoint(str(s), endpoint, region)
        if not is_uri(s) or not _GLOB.search(split(s)[1]):
            out.append(s)
            continue
        found = glob(s)
        if not found:
            raise Vla0Error(f"{display(s)}: no object matches this pattern")
        out.extend(found)
    return out


def glob(pattern: str) -> list[str]:
    """The URIs under the pattern's fixed prefix whose path matches it, sorted; each ``*``
    stays within one path part, as in a shell."""
    from vla0_data.storage.registry import filesystem

    s, path, opts = split(pattern)
    parts = path.split("/")
    fixed = next(i for i, p in enumerate(parts) if _GLOB.search(p))
    base = "/".join(parts[:fixed])
    fs, base_path = filesystem(join(s, base, opts))
    from pyarrow.fs import FileSelector

    from vla0_data.storage.errors import storage_errors

    depth = len(parts) - fixed
    with storage_errors(pattern):
        infos = fs.get_file_info(FileSelector(base_path, recursive=depth > 1))
    rx = re.compile(fnmatch.translate("/".join(parts[fixed:])).replace(".*", "[^/]*"))
    hits = []
    for info in infos:
        rel = info.path[len(base_path) :].lstrip("/")
        if rel.count("/") == depth - 1 and rx.fullmatch(rel):
            hits.append(join(s, f"{base}/{rel}", opts))
    return sorted(hits)
