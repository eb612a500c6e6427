"""The inference results format ``wmaudit-results/1`` (``infer/results.json``; documented in
``docs/results-format.md``): what the infer stage writes and the report reads.

:func:`check_results` validates a results mapping and raises :class:`ResultsError` naming the
first field that does not follow the format (``results.policies[1].cost: must be finite``);
unknown keys are ignored so that readers of an older version keep working. :func:`read_results`
reads and checks a file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from wmaudit._schema import Node
from wmaudit.errors import WmauditError
from wmaudit.gates import GATE_KINDS
from wmaudit.routing.policies import KINDS
from wmaudit.stats.bootstrap import PRIMARY_SCHEMES

FORMAT = "wmaudit-results/1"
POLICY_KINDS = tuple(dict.fromkeys(KINDS.values()))
VERDICTS = ("pass", "fail")
CAPACITIES = ("medium", "full")
LATENCY_FIELDS = ("medium", "full", "sequential", "escalation", "kappa")
RATE_TOL = 1e-9  # rates such as ``1 - full - medium`` may miss [0, 1] by a rounding


class ResultsError(WmauditError, ValueError):
    """Unusable results: the message starts with the offending field (``results.policies[1].cost: ...``)."""


def read_results(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read ``results.json`` and check it; raises :class:`ResultsError` naming the file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{path}: {exc}") from None
    try:
        check_results(data)
    except ResultsError as exc:
        raise ResultsError(f"{path}: {exc}") from None
    return data  # type: ignore[no-any-return]


def check_results(results: Any) -> None:
    """Raise :class:`ResultsError` naming the first field of ``results`` that does not follow
    ``wmaudit-results/1``. Unknown keys are ignored; ``matched_count``, ``capacity``,
    ``clairvoyant``, ``crossed`` and escalation rates may be null."""
    r = Node(results, "results", error=ResultsError).object()
    r["format"].string((FORMAT,))
    proto = r["protocol"].object()
    for key in ("id", "description", "environment", "backend", "sha256"):
        proto[key].string()
    for key in ("task_family", "units"):  # optional: results written before they were recorded lack them
        if key in proto:
            proto[key].string()
    if "candidates" in proto:
        proto["candidates"].integer(1)
    _check_design(r["design"].object())
    r["primary_price"].finite(0.0)
    for p in r["price_grid"].items():
        p.finite(0.0)
    for seed, entry in r["latency"].members():
        if not (isinstance(seed, int) or (isinstance(seed, str) and seed.lstrip("-").isdigit())):
            raise entry.fail("keys must be checkpoint seeds (decimal strings, as JSON writes them)")
        for key in LATENCY_FIELDS:
            entry.object()[key].finite()
    check = r.get("latency_check", None)
    if check.value is not None:
        check.object()["threshold"].finite(0.0)
        for flag in check["flags"].items():
            flag.object()["component"].string()
            flag["ratio"].finite(1.0)
            for _, v in flag["medians_ms"].members():
                v.finite(0.0)
        for _, v in check["round_spread"].members():
            v.finite(0.0)
    _check_policies(r)
    comparisons = _check_comparisons(r["comparisons"])
    _check_gates(r["gates"], comparisons)
    decision = r.get("decision", None)
    if decision.value is not None:
        decision.object()["verdict"].string(VERDICTS)
        decision["requires"].strings()
    _check_price_sensitivity(r["price_sensitivity"])
    _check_price_sensitivity(r.get("frozen_price_sensitivity", []))
    p90 = r.get("p90_sensitivity", None)
    if p90.value is not None:
        _check_price_sensitivity(Node([p90.value], p90.where, error=ResultsError))
        for _, entry in p90["latency"].members():
            for key in LATENCY_FIELDS:
                entry.object()[key].finite()
    _check_descriptives(r)
    _check_model_quality(r.get("model_quality", None))
    for row in r["serialization_audit"].items():
        row.object()
        row["policy"].string()
        row["checkpoint"].integer()
        row["price"].finite(0.0)
        row["threshold"].string()
        for key in ("rows", "equalities", "float64_flips"):
            row[key].integer(0)
    for m in r["models"].items():
        m.object()
        m["capacity"].string(CAPACITIES)
        m["architecture"].string()
        m["parameters"].integer(0)
        m["macs_per_candidate"].integer(0)
        for checkpoint in m["checkpoints"].items():
            checkpoint.integer()


def _unique(entries: list[Node]) -> list[str]:
    names: list[str] = []
    for entry in entries:
        name = entry["name"].string()
        if name in names:
            raise entry["name"].fail(f"duplicate name {name!r}")
        names.append(name)
    return names


def _check_design(design: Node) -> None:
    design["states"].integer(1)
    design["tasks"].integer(1)
    for seed in design["checkpoints"].items(nonempty=True):
        seed.integer()
    for bank in design["banks"].items():
        bank.object()["name"].string()
        bank["states"].integer(0)
    for profile in design["task_profiles"].items():
        profile.string()


def _rate(node: Node) -> None:
    node.number(0.0, 1.0, null=True, tol=RATE_TOL)


def _check_policies(r: Node) -> None:
    policies = r["policies"].items(nonempty=True)
    for p in policies:
        p.object()
        p["name"].string()
        p["label"].string()
        p["kind"].string(POLICY_KINDS)
        for key in ("regret", "latency_ms", "cost"):
            p[key].finite()
        _rate(p["escalation_rate"])
        for row in p["per_checkpoint"].items():
            row.object()["checkpoint"].integer()
            for key in ("regret", "latency_ms", "cost"):
                row[key].finite()
            _rate(row["escalation_rate"])
    names = _unique(policies)
    candidate = r["candidate"]
    if candidate.string() not in names:
        raise candidate.fail(f"{candidate.value!r} is not a listed policy")


def _check_interval(node: Node, keys: tuple[str, ...] = ("point", "low", "high", "upper")) -> None:
    for key in keys:
        node.object()[key].finite()


def _check_comparisons(entries: Node) -> list[str]:
    comparisons = entries.items()
    for c in comparisons:
        c.object()
        for key in ("name", "candidate", "reference"):
            c[key].string()
        c["primary"].boolean()
        c["scheme"].string(PRIMARY_SCHEMES)
        c["reps"].integer(1)
        c["seed"].integer(0)
        c["family_size"].integer(1)
        c["upper_quantile"].finite(0.0, 1.0)
        _check_interval(c)
        if c["crossed"].value is not None:
            _check_interval(c["crossed"])
        for row in c["per_checkpoint"].items():
            row.object()["checkpoint"].integer()
            _check_interval(row, ("point", "low", "high"))
        for key, sub in (("per_bank", "bank"), ("per_profile", "profile")):
            for row in c[key].items():
                row.object()[sub].string()
                row["point"].finite()
                if "low" in row:
                    _check_interval(row, ("low", "high"))
        _check_break_even(c.get("break_even", None))
        for x in c["state_effects"].items():
            x.finite()
    return _unique(comparisons)


def _check_break_even(node: Node) -> None:
    if node.value is None:
        return
    node.object()
    node["regret_difference"].finite()
    node["latency_difference_ms"].finite()
    node["status"].string()
    for key in ("price", "root", "low", "high"):
        node[key].number(null=True)
    for key in ("replicates_slower", "replicates_crossing", "reps"):
        node[key].integer(0)


def _check_model_quality(node: Node) -> None:
    if node.value is None:
        return
    node.object()["random_candidate_regret"].finite(0.0)
    for row in node["per_checkpoint"].items():
        row.object()["checkpoint"].integer()
        row["clairvoyant_regret"].finite(0.0)
        for capacity in CAPACITIES:
            model = row[capacity].object()
            model["regret"].finite(0.0)
            model["oracle_agreement"].finite(0.0, 1.0)
            for _, r2 in model["r2"].members():
                r2.number(high=1.0, null=True)  # null where a field does not vary


def _check_gates(entries: Node, comparisons: list[str]) -> None:
    for g in entries.items():
        g.object()
        g["name"].string()
        g["kind"].string(GATE_KINDS)
        for name in g["comparisons"].items(nonempty=True):
            if name.string() not in comparisons:
                raise name.fail(f"{name.value!r} is not a listed comparison")
        g["bound"].finite()
        g["verdict"].string(VERDICTS)
        g["detail"].string()
        g.get("required", True).boolean()


def _check_price_sensitivity(entries: Node) -> None:
    for pt in entries.items():
        pt.object()
        pt["price"].finite(0.0)
        pt["thresholds_reselected"].boolean()
        for _, x in pt["costs"].members():
            x.finite()
        for _, d in pt["differences"].members():
            _check_interval(d, ("point", "low", "high"))


def _check_descriptives(r: Node) -> None:
    matched = r["matched_count"]
    if matched.value is not None:
        matched.object()["draws"].integer(1)
        for key in ("candidate_cost", "random_mean"):
            matched[key].finite()
        matched["p_bench"].finite(0.0, 1.0)
    cap = r["capacity"]
    if cap.value is not None:
        for key in ("full_better_rate", "medium_better_rate", "tie_rate"):
            cap.object()[key].number(0.0, 1.0, tol=RATE_TOL)
        for row in cap["per_checkpoint"].items():
            row.object()["checkpoint"].integer()
            for key in ("full_better_rate", "medium_better_rate"):
                row[key].number(0.0, 1.0, tol=RATE_TOL)
        state = cap.get("state_level", None)
        if state.value is not None:
            state.object()["states"].integer(1)
            for key in ("full_better_rate", "medium_better_rate", "tie_rate"):
                state[key].number(0.0, 1.0, tol=RATE_TOL)
    cv = r["clairvoyant"]
    if cv.value is not None:
        _check_interval(cv, ("cost", "gap"))


__all__ = ["FORMAT", "ResultsError", "check_results", "read_results"]
