"""Recordings to VLA-0 SFT shards: per-episode work in parallel, shards assembled deterministically."""
