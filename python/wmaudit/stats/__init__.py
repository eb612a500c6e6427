"""Statistics of the audit: bootstraps, the matched-count benchmark, threshold replay."""

from wmaudit.stats.benchmark import MatchedCountResult, matched_count_benchmark
from wmaudit.stats.bootstrap import BootstrapResult, bootstrap_clustered, bootstrap_crossed, bootstrap_stratified
from wmaudit.stats.thresholds import (
    Divergence,
    ThresholdSelection,
    mask_digest,
    replay_divergence,
    replay_thresholds,
    select_threshold,
    serialize_threshold,
)

__all__ = [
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
