"""The names a vla0-data output folder holds, known below the modules that write them: a reader
of recordings refuses a shards folder (or an unfinished one) by these names."""

MANIFEST = "manifest.json"  # written last: a finished conversion
WORK = ".work"  # a conversion's parts while it runs; removed when the manifest is written
