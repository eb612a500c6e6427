"""What a release proves about its preregistration: that it is the arithmetic of what was sealed.

A release written by ``wmaudit run`` carries the study's ``seal.json`` and ``protocol.toml``.
``verify`` checks that the seal is the one the study names (its SHA-256), that the protocol is
the sealed one, that every released threshold string is the sealed one, that the released design
is the sealed audit design and the protocol's, and that the comparisons (candidates, schemes,
seeds, replicates, levels) and gates are the declared ones. A difference is a failed check
naming the field. The seal and protocol inside a release are untrusted input: read with size
limits, parsed as data only (JSON, TOML).
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import TYPE_CHECKING, Any

from wmaudit.release.manifest import Manifest, ManifestError, safe_path
from wmaudit.stats.bootstrap import CROSSED

if TYPE_CHECKING:
    from wmaudit.release.verify import VerifyReport

MAX_SEAL_BYTES = 16 * 2**20
MAX_PROTOCOL_BYTES = 2**20
TASKS = {"pusht-39": 39, "pybullet-81": 81}


def _read(m: Manifest, key: str, name: str, limit: int) -> bytes:
    path = safe_path(m.root, key, name)
    if not path.is_file() or path.stat().st_size > limit:
        raise ManifestError(f"{key}: {name!r} is missing or larger than {limit} bytes")
    return path.read_bytes()


def _seal(m: Manifest) -> tuple[bytes, dict[str, Any]]:
    assert m.seal is not None
    data = _read(m, "seal", m.seal, MAX_SEAL_BYTES)
    try:
        record = json.loads(data)
    except (ValueError, RecursionError) as err:
        raise ManifestError(f"{m.seal}: not a readable seal ({err})") from None
    if not isinstance(record, dict) or record.get("format") != "wmaudit-seal/1":
        raise ManifestError(f"{m.seal}: not a wmaudit-seal/1 record")
    return data, record


def _protocol(m: Manifest) -> tuple[bytes, Any]:
    from wmaudit.protocol import ProtocolError, load_protocol

    assert m.protocol is not None
    data = _read(m, "protocol", m.protocol, MAX_PROTOCOL_BYTES)
    try:
        return data, load_protocol(safe_path(m.root, "protocol", m.protocol))
    except ProtocolError as err:
        raise ManifestError(f"protocol: {err}") from None


def _get(record: Any, *keys: str) -> Any:
    for key in keys:
        record = record.get(key) if isinstance(record, dict) else None
    return record


def check_preregistration(m: Manifest, report: VerifyReport) -> None:
    seal_bytes, seal = _seal(m)
    protocol_bytes, protocol = _protocol(m)
    report.add("seal sha256 (study.seal_sha256)", m.study.get("seal_sha256", "not recorded"), hashlib.sha256(seal_bytes).hexdigest())
    protocol_sha = hashlib.sha256(protocol_bytes).hexdigest()
    report.add("seal protocol sha256", _get(seal, "protocol", "sha256"), protocol_sha)
    report.add("study protocol sha256", m.study.get("protocol_sha256", "not recorded"), protocol_sha)
    report.add("study protocol id", m.study.get("protocol", "not recorded"), protocol.id)
    report.add("primary price", protocol.primary_price, m.price)
    _check_thresholds(m, seal, report)
    _check_design(m, seal, protocol, report)
    _check_comparisons(m, seal, protocol, report)
    _check_gates(m, protocol, report)


def _check_thresholds(m: Manifest, seal: dict[str, Any], report: VerifyReport) -> None:
    sealed = {}
    for t in seal.get("thresholds") or []:
        if isinstance(t, dict):
            sealed[(t.get("policy"), t.get("checkpoint"), t.get("price"))] = t.get("threshold")
    seeds = m.checkpoint_seeds
    if seeds is None:
        report.add("thresholds", "design.checkpoint_seeds to match them to the seal", "not recorded", ok=False)
        return
    for p in m.policies:
        if p.threshold is None:
            continue
        per_price: dict[Any, Any] = {m.price: p.threshold, **p.thresholds_by_price}
        for price, texts in per_price.items():
            items = (texts,) * len(seeds) if isinstance(texts, str) else texts
            for seed, text in zip(seeds, items):
                report.add(f"threshold {p.name} checkpoint {seed} price {price!r} is sealed",
                           sealed.get((p.name, seed, price), "not sealed"), text)


def _check_design(m: Manifest, seal: dict[str, Any], protocol: Any, report: VerifyReport) -> None:
    audit: dict[str, Any] = seal["audit_seeds"] if isinstance(seal.get("audit_seeds"), dict) else {}
    per_bank = len(audit.get("shards") or []) * (audit.get("states_per_shard") or 0)
    report.add("design banks (sealed audit manifest)", audit.get("banks"), [name for name, _ in m.banks])
    report.add("design states per bank (sealed audit manifest)", [per_bank] * len(m.banks), [n for _, n in m.banks])
    report.add("design checkpoint seeds (protocol)", list(protocol.checkpoint_seeds), list(m.checkpoint_seeds or ()))
    report.add("design tasks (protocol task family)", TASKS.get(protocol.task_family, protocol.task_count), m.tasks)


def _check_comparisons(m: Manifest, seal: dict[str, Any], protocol: Any, report: VerifyReport) -> None:
    released = {c.name: c for c in m.comparisons}
    bootstrap: dict[str, Any] = seal["bootstrap"] if isinstance(seal.get("bootstrap"), dict) else {}
    report.add("bootstrap seed (seal)", bootstrap.get("seed"), protocol.bootstrap_seed)
    report.add("bootstrap replicates (seal)", bootstrap.get("reps"), protocol.reps)
    for c in protocol.comparisons:
        family = protocol.family_size if c.primary else 1
        expected = [(c.name, protocol.scheme)] + ([(f"{c.name}.crossed", CROSSED)] if protocol.crossed_sensitivity else [])
        for name, scheme in expected:
            got = released.get(name)
            if got is None:
                report.add(f"comparison {name} (declared)", "released", "missing", ok=False)
                continue
            declared = (c.candidate, c.reference, scheme, protocol.bootstrap_seed, protocol.reps, tuple(protocol.interval),
                        protocol.alpha, family)
            actual = (got.candidate, got.reference, got.scheme, got.seed, got.reps, got.interval, got.alpha, got.family_size)
            same = all(a == b or (isinstance(a, float) and isinstance(b, float) and math.isclose(a, b, rel_tol=0, abs_tol=0))
                       for a, b in zip(declared, actual))
            report.add(f"comparison {name} is the declared one (candidate, reference, scheme, seed, reps, interval, alpha, "
                       f"family)", declared, actual, ok=same)
    extra = set(released) - {n for c in protocol.comparisons for n in (c.name, f"{c.name}.crossed")}
    report.add("comparisons not declared by the protocol", [], sorted(extra))


def _check_gates(m: Manifest, protocol: Any, report: VerifyReport) -> None:
    declared = sorted((f"{g.name}.{name}", name, g.kind, g.bound) for g in protocol.gates for name in g.comparisons)
    released = sorted((g.name, g.comparison, g.kind, g.bound) for g in m.gates)
    report.add("gates are the declared ones (name, comparison, kind, bound)", declared, released)
