"""Compact releases (``wmaudit-release/3``) and their third-party re-audit."""

from wmaudit.release.manifest import FORMAT, ManifestError, load_manifest
from wmaudit.release.verify import Check, VerifyReport, verify
from wmaudit.release.write import (
    ComparisonSpec,
    GateSpec,
    MatchedCountSpec,
    PricedPolicy,
    SensitivitySpec,
    write_release,
)

__all__ = [
    "FORMAT",
    "Check",
    "ComparisonSpec",
    "GateSpec",
    "ManifestError",
    "MatchedCountSpec",
    "PricedPolicy",
    "SensitivitySpec",
    "VerifyReport",
    "load_manifest",
    "verify",
    "write_release",
]
