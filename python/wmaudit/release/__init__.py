"""Compact releases (``wmaudit-release/1``) and their third-party re-audit."""

from wmaudit.release.manifest import FORMAT, ManifestError, load_manifest
from wmaudit.release.verify import Check, VerifyReport, verify
from wmaudit.release.write import ComparisonSpec, FixedPolicy, GateSpec, ThresholdPolicy, write_release

__all__ = [
    "FORMAT",
    "Check",
    "ComparisonSpec",
    "FixedPolicy",
    "GateSpec",
    "ManifestError",
    "ThresholdPolicy",
    "VerifyReport",
    "load_manifest",
    "verify",
    "write_release",
]
