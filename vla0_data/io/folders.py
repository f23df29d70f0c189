"""The names a vla0-data output folder holds, known below the modules that write them: a reader
of recordings refuses a shards folder (or an unfinished one) by these names."""

MANIFEST = "manifest.json"  # written last: a finished conversion
WORK = ".work"  # a conversion's parts while it runs; removed when the manifest is written
FINGERPRINT = "fingerprint"  # in WORK: what the run is a run of (its inputs and config)


def nothing_done(work: object) -> bool:
    """Whether a work folder (a local ``Path``) holds nothing but its fingerprint and temporary
    files: a run refused before it wrote a part, which a rerun with other inputs need not be
    told to ``--overwrite``."""
    from pathlib import Path

    from vla0_data.io.durable import is_temp_name

    if not isinstance(work, Path) or not work.is_dir():
        return False
    return all(p.name == FINGERPRINT or is_temp_name(p.name) for p in work.iterdir())
