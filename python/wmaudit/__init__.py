"""wmaudit: paired exact-reset evaluation and audit of world-model cascades."""

from wmaudit._core import RNG_IDENTITY
from wmaudit._core import __version__ as __version__
from wmaudit.stats import (
    BootstrapResult,
    Divergence,
    MatchedCountResult,
    ThresholdSelection,
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_stratified,
    mask_digest,
    matched_count_benchmark,
    replay_divergence,
    replay_thresholds,
    select_threshold,
    serialize_threshold,
)

from wmaudit.release import VerifyReport, verify  # noqa: E402  (after the core names it uses)

__all__ = [
    "RNG_IDENTITY",
    "VerifyReport",
    "verify",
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
    "select_threshold",
    "serialize_threshold",
    "ThresholdSelection",
]
