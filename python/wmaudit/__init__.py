"""wmaudit: paired exact-reset evaluation and audit of world-model cascades."""

from wmaudit._core import RNG_IDENTITY
from wmaudit._core import __version__ as __version__
from wmaudit.stats import (
    BootstrapResult,
    Divergence,
    MatchedCountResult,
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_stratified,
    mask_digest,
    matched_count_benchmark,
    replay_divergence,
    replay_thresholds,
    serialize_threshold,
)

__all__ = [
    "RNG_IDENTITY",
    "BootstrapResult",
    "Divergence",
    "MatchedCountResult",
    "bootstrap_clustered",
    "bootstrap_crossed",
    "bootstrap_stratified",
    "mask_digest",
    "matched_count_benchmark",
    "replay_divergence",
    "replay_thresholds",
    "serialize_threshold",
]
