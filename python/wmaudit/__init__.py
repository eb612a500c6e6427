"""wmaudit: paired exact-reset evaluation and audit of world-model cascades."""

import os
from pathlib import Path
from typing import Any

from wmaudit._core import RNG_IDENTITY
from wmaudit._core import __version__ as __version__
from wmaudit.errors import WmauditError
from wmaudit.release import VerifyReport, verify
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


def run(protocol: str | os.PathLike[str], out: str | os.PathLike[str], **options: Any) -> Path:
    """Run a declared protocol's stages into ``out`` (see ``wmaudit.pipeline.run.run`` for the
    options: ``until``, ``encoder_weights``, ``development_from``, ``device``, ``workers``,
    ``quiet``); returns the run directory. Needs the ``models`` extra."""
    from wmaudit.pipeline.run import run as run_stages

    return run_stages(protocol, out, **options)

__all__ = [
    "RNG_IDENTITY",
    "VerifyReport",
    "WmauditError",
    "run",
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
