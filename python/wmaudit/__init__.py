"""wmaudit: paired exact-reset evaluation and audit of world-model cascades."""

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmaudit._core import RNG_IDENTITY
from wmaudit._core import __version__ as __version__
from wmaudit.errors import WmauditError
from wmaudit.release import VerifyReport, verify
from wmaudit.stats import (
    BootstrapResult,
    ConfidenceInterval,
    Divergence,
    MatchedCountResult,
    ThresholdSelection,
    bootstrap,
    bootstrap_clustered,
    bootstrap_crossed,
    bootstrap_frame,
    bootstrap_stratified,
    mask_digest,
    matched_count_benchmark,
    replay_divergence,
    replay_thresholds,
    romano_wolf_stepdown,
    select_threshold,
    serialize_threshold,
)

if TYPE_CHECKING:
    from wmaudit.frames import RunFrames


def run(protocol: str | os.PathLike[str], out: str | os.PathLike[str], **options: Any) -> Path:
    """Run a declared protocol's stages into ``out`` (see ``wmaudit.pipeline.run.run`` for the
    options: ``until``, ``encoder_weights``, ``development_from``, ``device``, ``workers``,
    ``quiet``); returns the run directory. Needs the ``models`` extra."""
    from wmaudit.pipeline.run import run as run_stages

    return run_stages(protocol, out, **options)


def load_results(run_dir: str | os.PathLike[str]) -> "RunFrames":
    """The results of a finished ``wmaudit run`` directory as polars frames: policies per
    checkpoint, comparisons, robustness rows, price sensitivity, model quality, and the audit rows
    as a ``LazyFrame`` (see :func:`wmaudit.frames.load_results`)."""
    from wmaudit.frames import load_results as load

    return load(run_dir)

__all__ = [
    "RNG_IDENTITY",
    "VerifyReport",
    "WmauditError",
    "run",
    "verify",
    "BootstrapResult",
    "ConfidenceInterval",
    "Divergence",
    "MatchedCountResult",
    "bootstrap",
    "bootstrap_clustered",
    "bootstrap_crossed",
    "bootstrap_frame",
    "bootstrap_stratified",
    "load_results",
    "mask_digest",
    "matched_count_benchmark",
    "replay_divergence",
    "replay_thresholds",
    "romano_wolf_stepdown",
    "select_threshold",
    "serialize_threshold",
    "ThresholdSelection",
]
