"""Statistics of the audit: bootstraps, the matched-count benchmark, threshold replay."""

from wmaudit.stats.benchmark import MatchedCountResult, matched_count_benchmark
from wmaudit.stats.break_even import BreakEven, break_even
from wmaudit.stats.bootstrap import (
    PRIMARY_SCHEMES,
    SCHEMES,
    BootstrapResult,
    ConfidenceInterval,
    bootstrap,
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_frame,
    bootstrap_stratified,
    frame_banks,
)
from wmaudit.stats.stepdown import Stepdown, romano_wolf_stepdown
from wmaudit.stats.thresholds import (
    Divergence,
    ThresholdSelection,
    mask_digest,
    rate_matched_threshold,
    replay_divergence,
    replay_per_checkpoint,
    replay_thresholds,
    select_threshold,
    serialize_threshold,
)

__all__ = [
    "PRIMARY_SCHEMES",
    "SCHEMES",
    "BootstrapResult",
    "BreakEven",
    "ConfidenceInterval",
    "bootstrap",
    "bootstrap_frame",
    "break_even",
    "Divergence",
    "MatchedCountResult",
    "bootstrap_clustered",
    "bootstrap_crossed",
    "bootstrap_stratified",
    "frame_banks",
    "mask_digest",
    "matched_count_benchmark",
    "rate_matched_threshold",
    "replay_divergence",
    "replay_per_checkpoint",
    "replay_thresholds",
    "romano_wolf_stepdown",
    "select_threshold",
    "serialize_threshold",
    "Stepdown",
    "ThresholdSelection",
]
