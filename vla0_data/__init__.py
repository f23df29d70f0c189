"""vla0-data: robot recordings to VLA-0 training data, training, and checks.

The pure core (codec, stats, masking, ensembling, chunking, prompt) is importable from here.
Names load on first use (PEP 562): ``import vla0_data.cli`` and ``vla0-data --help`` do not pay
for numpy and jsonschema.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from vla0_data._version import __version__

_WHERE = {
    "chunk_actions": "vla0_data.core.chunking",
    "DEFAULT_BINS": "vla0_data.core.codec",
    "ActionCodec": "vla0_data.core.codec",
    "DecodeResult": "vla0_data.core.codec",
    "DecodeStatus": "vla0_data.core.codec",
    "Quantized": "vla0_data.core.codec",
    "TemporalEnsembler": "vla0_data.core.ensemble",
    "ensemble_weights": "vla0_data.core.ensemble",
    "MaskingConfig": "vla0_data.core.masking",
    "apply_mask": "vla0_data.core.masking",
    "mask_positions": "vla0_data.core.masking",
    "masking_rng": "vla0_data.core.masking",
    "chat_turns": "vla0_data.core.prompt",
    "completion_messages": "vla0_data.core.prompt",
    "prompt_messages": "vla0_data.core.prompt",
    "system_prompt": "vla0_data.core.prompt",
    "ActionStats": "vla0_data.core.stats",
    "QuantileSketch": "vla0_data.core.stats",
    "CodecError": "vla0_data.errors",
    "SchemaError": "vla0_data.errors",
    "StatsError": "vla0_data.errors",
    "Vla0Error": "vla0_data.errors",
    "load_shards": "vla0_data.shards.load",
    "load_stats": "vla0_data.io.stats_file",
    "save_stats": "vla0_data.io.stats_file",
}

__all__ = [
    "DEFAULT_BINS",
    "ActionCodec",
    "ActionStats",
    "CodecError",
    "DecodeResult",
    "DecodeStatus",
    "MaskingConfig",
    "QuantileSketch",
    "Quantized",
    "SchemaError",
    "StatsError",
    "TemporalEnsembler",
    "Vla0Error",
    "__version__",
    "apply_mask",
    "chat_turns",
    "chunk_actions",
    "completion_messages",
    "ensemble_weights",
    "load_shards",
    "load_stats",
    "mask_positions",
    "masking_rng",
    "prompt_messages",
    "save_stats",
    "system_prompt",
]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'vla0_data' has no attribute {name!r}")
    value = getattr(import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from vla0_data.core.chunking import chunk_actions
    from vla0_data.core.codec import DEFAULT_BINS, ActionCodec, DecodeResult, DecodeStatus, Quantized
    from vla0_data.core.ensemble import TemporalEnsembler, ensemble_weights
    from vla0_data.core.masking import MaskingConfig, apply_mask, mask_positions, masking_rng
    from vla0_data.core.prompt import chat_turns, completion_messages, prompt_messages, system_prompt
    from vla0_data.core.stats import ActionStats, QuantileSketch
    from vla0_data.errors import CodecError, SchemaError, StatsError, Vla0Error
    from vla0_data.io.stats_file import load_stats, save_stats
    from vla0_data.shards.load import load_shards
