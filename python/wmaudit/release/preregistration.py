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

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from wmaudit.release.files import ReleaseFile
from wmaudit.release.manifest import Manifest
from wmaudit.release.untrusted import (
    NAME,
    SHA256,
    ManifestError,
    check_float,
    check_int,
    check_list,
    check_object,
    check_string,
    parse_json,
)
from wmaudit.stats.bootstrap import CROSSED

if TYPE_CHECKING:
    from wmaudit.release.verify import VerifyReport

MAX_SEAL_BYTES = 4 * 2**20
MAX_PROTOCOL_BYTES = 2**20


@dataclass(frozen=True)
class SealedFacts:
    """What verify reads of a seal, each field type-checked before it is used."""

    protocol_sha256: str
    thresholds: dict[tuple[str, int, float], str]
    audit_banks: tuple[str, ...]
    audit_states_per_bank: int
    bootstrap_seed: int
    bootstrap_reps: int


def read_seal(file: ReleaseFile) -> SealedFacts:
    """The seal's JSON, strictly parsed; the fields verify compares are type-checked here (the
    rest of the record is the study's and only hashed)."""
    where = file.path
    try:
        seal = check_object("seal", parse_json(file.data, where), {"format", "protocol", "thresholds", "audit_seeds",
                                                                    "bootstrap"}, strict=False)
        if seal["format"] != "wmaudit-seal/1":
            raise ManifestError(f"format: expected 'wmaudit-seal/1', got {str(seal['format'])[:40]!r}")
        protocol = check_object("protocol", seal["protocol"], {"sha256"}, strict=False)
        thresholds: dict[tuple[str, int, float], str] = {}
        for k, raw in enumerate(check_list("thresholds", seal["thresholds"])):
            t = check_object(f"thresholds[{k}]", raw, {"policy", "checkpoint", "price", "threshold"})
            key = (check_string(f"thresholds[{k}].policy", t["policy"], NAME),
                   check_int(f"thresholds[{k}].checkpoint", t["checkpoint"], 0, 2**63),
                   check_float(f"thresholds[{k}].price", t["price"], 0.0))
            if key in thresholds:
                raise ManifestError(f"thresholds[{k}]: seals {key[0]} checkpoint {key[1]} price {key[2]!r} a second time")
            thresholds[key] = check_string(f"thresholds[{k}].threshold", t["threshold"], longest=64)
        audit = check_object("audit_seeds", seal["audit_seeds"], {"banks"}, strict=False)
        banks = tuple(check_string(f"audit_seeds.banks[{k}]", b, NAME)
                      for k, b in enumerate(check_list("audit_seeds.banks", audit["banks"], 1024)))
        per_bank = _sealed_states_per_bank(audit)
        bootstrap = check_object("bootstrap", seal["bootstrap"], {"seed", "reps"}, strict=False)
        return SealedFacts(check_string("protocol.sha256", protocol["sha256"], SHA256), thresholds, banks,
                           per_bank, check_int("bootstrap.seed", bootstrap["seed"]),
                           check_int("bootstrap.reps", bootstrap["reps"], 1, 10**8))
    except ManifestError as err:
        if str(err).startswith(f"{where}:"):
            raise
        raise ManifestError(f"{where}: {err}") from None


def _sealed_states_per_bank(audit: dict[str, Any]) -> int:
    """A simulator seal fixes its audit shards and states per shard; a table audit's seal its
    states per bank (``source = "table"``)."""
    if audit.get("source") == "table":
        return check_int("audit_seeds.states_per_bank", audit.get("states_per_bank"), 0, 2**31)
    check_object("audit_seeds", audit, {"shards", "states_per_shard"}, strict=False)
    shards = check_list("audit_seeds.shards", audit["shards"])
    for k, shard in enumerate(shards):
        check_int(f"audit_seeds.shards[{k}]", shard, 0, 2**31)
    return len(shards) * check_int("audit_seeds.states_per_shard", audit["states_per_shard"], 0, 2**31)


def _protocol(m: Manifest, file: ReleaseFile) -> Any:
    from wmaudit.protocol import ProtocolError
    from wmaudit.table_protocol import parse_any

    try:
        return parse_any(file.data, m.root / file.path)
    except ProtocolError as err:
        raise ManifestError(f"protocol: {err}") from None


def check_preregistration(m: Manifest, seal_file: ReleaseFile, protocol_file: ReleaseFile, report: VerifyReport) -> None:
    seal = read_seal(seal_file)
    protocol = _protocol(m, protocol_file)
    report.add("seal sha256 (study.seal_sha256)", m.study.get("seal_sha256", "not recorded"), seal_file.sha256)
    report.add("seal protocol sha256", seal.protocol_sha256, protocol_file.sha256)
    report.add("study protocol sha256", m.study.get("protocol_sha256", "not recorded"), protocol_file.sha256)
    report.add("study protocol id", m.study.get("protocol", "not recorded"), protocol.id)
    report.add("primary price", protocol.primary_price, m.price)
    _check_thresholds(m, seal, report)
    _check_design(m, seal, protocol, report)
    _check_comparisons(m, seal, protocol, report)
    _check_gates(m, protocol, report)


def _check_thresholds(m: Manifest, seal: SealedFacts, report: VerifyReport) -> None:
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
                           seal.thresholds.get((p.name, seed, price), "not sealed"), text)


def _check_design(m: Manifest, seal: SealedFacts, protocol: Any, report: VerifyReport) -> None:
    report.add("design banks (sealed audit manifest)", list(seal.audit_banks), [name for name, _ in m.banks])
    report.add("design states per bank (sealed audit manifest)", [seal.audit_states_per_bank] * len(m.banks),
               [n for _, n in m.banks])
    report.add("design checkpoint seeds (protocol)", list(protocol.checkpoint_seeds), list(m.checkpoint_seeds or ()))
    report.add("design tasks (protocol task family)", protocol.task_count, m.tasks)  # the registry's, or declared


def _check_comparisons(m: Manifest, seal: SealedFacts, protocol: Any, report: VerifyReport) -> None:
    released = {c.name: c for c in m.comparisons}
    report.add("bootstrap seed (seal)", seal.bootstrap_seed, protocol.bootstrap_seed)
    report.add("bootstrap replicates (seal)", seal.bootstrap_reps, protocol.reps)
    for c in protocol.comparisons:
        family = protocol.family_fields(c)
        expected = [(c.name, protocol.scheme)] + ([(f"{c.name}.crossed", CROSSED)] if protocol.crossed_sensitivity else [])
        for name, scheme in expected:
            got = released.get(name)
            if got is None:
                report.add(f"comparison {name} (declared)", "released", "missing", ok=False)
                continue
            declared = (c.candidate, c.reference, scheme, protocol.bootstrap_seed, protocol.reps, tuple(protocol.interval),
                        protocol.alpha, family["family_size"], family["correction"], family["hypothesis_bound"])
            actual = (got.candidate, got.reference, got.scheme, got.seed, got.reps, got.interval, got.alpha, got.family_size,
                      got.correction, got.hypothesis_bound)
            same = all(a == b or (isinstance(a, float) and isinstance(b, float) and math.isclose(a, b, rel_tol=0, abs_tol=0))
                       for a, b in zip(declared, actual))
            report.add(f"comparison {name} is the declared one (candidate, reference, scheme, seed, reps, interval, alpha, "
                       f"family, correction, hypothesis bound)", declared, actual, ok=same)
    extra = set(released) - {n for c in protocol.comparisons for n in (c.name, f"{c.name}.crossed")}
    report.add("comparisons not declared by the protocol", [], sorted(extra))


def _check_gates(m: Manifest, protocol: Any, report: VerifyReport) -> None:
    declared = sorted((f"{g.name}.{name}", name, g.kind, g.bound) for g in protocol.gates for name in g.comparisons)
    released = sorted((g.name, g.comparison, g.kind, g.bound) for g in m.gates)
    report.add("gates are the declared ones (name, comparison, kind, bound)", declared, released)
