"""vla0-data: robot recordings to VLA-0 training data, training, and checks.

The pure core (codec, stats, masking, ensembling, chunking, prompt) is importable from here.
"""

from vla0_data.core.chunking import chunk_actions
from vla0_data.core.codec import DEFAULT_BINS, ActionCodec, DecodeResult, DecodeStatus, Quantized
from vla0_data.core.ensemble import TemporalEnsembler, ensemble_weights
from vla0_data.core.masking import MaskingConfig, apply_mask, mask_positions, masking_rng
from vla0_data.core.prompt import chat_turns, completion_messages, prompt_messages, system_prompt
from vla0_data.core.stats import ActionStats, QuantileSketch
from vla0_data.errors import CodecError, SchemaError, StatsError, Vla0Error
from vla0_data.io.stats_file import load_stats, save_stats

__version__ = "0.1.0"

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
    "load_stats",
    "mask_positions",
    "masking_rng",
    "prompt_messages",
    "save_stats",
    "system_prompt",
]
