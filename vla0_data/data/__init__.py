"""Reading converted shards: verified, with masking applied on the fly."""

from vla0_data.data.shards import load_shards, manifest_codec, sample_key

__all__ = ["load_shards", "manifest_codec", "sample_key"]
