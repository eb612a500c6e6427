"""Compact releases (``wmaudit-release/2``; ``/1`` is still verified) and their third-party re-audit."""

from wmaudit.release.manifest import FORMAT, ManifestError, load_manifest
from wmaudit.release.verify import Check, VerifyReport, verify
from wmaudit.release.write import (
    ComparisonSpec,
    FixedPolicy,
    GateSpec,
    MatchedCountSpec,
    PricedPolicy,
    SensitivitySpec,
    ThresholdPolicy,
    write_release,
)

__all__ = [
    "FORMAT",
    "Check",
    "ComparisonSpec",
    "FixedPolicy",
    "GateSpec",
    "ManifestError",
    "MatchedCountSpec",
    "PricedPolicy",
    "SensitivitySpec",
    "ThresholdPolicy",
    "VerifyReport",
    "load_manifest",
    "verify",
    "write_release",
]
