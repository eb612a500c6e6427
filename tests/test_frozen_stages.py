"""From one frozen audit of the tiny PushT protocol (``tests/fixtures/pusht-tiny-frozen``: the audit
stage's rows and masks, the development record and thresholds), inference, the report and the
release reproduce the numbers recorded when the fixture was made, bit for bit.

The recorded outputs (``expected/``) were written by the code as it stood before the rules were
given one home each (scheme dispatch, gates, mask replay, the decision ledger); this test is
what shows that the restructuring changed no number. Fields added to the formats later are
ignored: every recorded field must still be there with the same value. One deliberate change
since: matched random routing is priced like every other policy, as its expected regret plus λ
times its expected latency (so that a release can check cost = regret + λ·latency exactly),
instead of the expectation of its two path costs — the same number up to rounding, so the
numbers that depend on it are compared to 1e-12 relative. The release went from
``wmaudit-release/1`` to ``/2``; its recorded comparisons, masks and verdicts are compared.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from wmaudit.release.verify import verify

FROZEN = Path(__file__).parent / "fixtures" / "pusht-tiny-frozen"


def contains(expected: Any, actual: Any, where: str = "", rounding: Any = lambda where: False) -> list[str]:
    """Where ``actual`` lacks or differs from a field of ``expected``: floats exactly, except
    where ``rounding(where)`` allows a relative 1e-12."""
    if isinstance(expected, dict):
        if not isinstance(actual, dict):
            return [f"{where}: expected an object"]
        return [d for key, value in expected.items()
                for d in (contains(value, actual[key], f"{where}.{key}", rounding) if key in actual
                          else [f"{where}.{key}: missing"])]
    if isinstance(expected, list):
        if not isinstance(actual, list) or len(actual) != len(expected):
            return [f"{where}: expected a list of {len(expected)}"]
        return [d for k, (e, a) in enumerate(zip(expected, actual)) for d in contains(e, a, f"{where}[{k}]", rounding)]
    if isinstance(expected, float) and isinstance(actual, float) and rounding(where):
        return [] if math.isclose(expected, actual, rel_tol=1e-12, abs_tol=1e-15) else [f"{where}: {expected!r} !~ {actual!r}"]
    return [] if expected == actual and type(expected) is type(actual) else [f"{where}: {expected!r} != {actual!r}"]


def matched_random(results: dict[str, Any]) -> Any:
    """Fields whose numbers depend on matched random's cost."""
    comparisons = [f".comparisons[{k}]" for k, c in enumerate(results["comparisons"]) if c["reference"] == "matched-random"]
    policies = [f".policies[{k}]" for k, p in enumerate(results["policies"]) if p["name"] == "matched-random"]
    names = [c["name"] for c in results["comparisons"] if c["reference"] == "matched-random"]
    return lambda where: (any(where.startswith(prefix) for prefix in comparisons + policies)
                          or "matched-random" in where or any(name in where for name in names))


def test_inference_reproduces_the_recorded_results(frozen_run: Path) -> None:
    expected = json.loads((FROZEN / "expected" / "results.json").read_text())
    actual = json.loads((frozen_run / "infer" / "results.json").read_text())
    assert contains(expected, actual, rounding=matched_random(expected)) == []


def test_the_release_reproduces_the_recorded_comparisons_masks_and_verdicts(frozen_run: Path) -> None:
    expected = json.loads((FROZEN / "expected" / "release.json").read_text())["manifest"]
    manifest = json.loads((frozen_run / "release" / "manifest.json").read_text())
    released = {c["name"]: c for c in manifest["comparisons"]}
    for c in expected["comparisons"]:
        tolerant = "matched-random" in c["name"]
        assert contains(c["recorded"], released[c["name"]]["recorded"], c["name"], lambda where: tolerant) == []
    masks = {p["name"]: p["mask_sha256"] for p in manifest["policies"] if "mask_sha256" in p}
    assert {p["name"]: p["mask_sha256"] for p in expected["policies"] if "mask_sha256" in p} == masks
    verdicts = {g["name"]: g["verdict"] for g in manifest["gates"]}
    assert all(verdicts[g["name"]] == g["verdict"] for g in expected["gates"])
    assert verify(frozen_run / "release").ok


def test_the_report_renders_from_the_reproduced_results(frozen_run: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from wmaudit.report import write_report

    paths = write_report(json.loads((frozen_run / "infer" / "results.json").read_text()), tmp_path / "report")
    assert "## Conclusions" in paths.markdown.read_text()
