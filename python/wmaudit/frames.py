"""A finished run's results as polars frames: :func:`load_results`.

``load_results(run_dir)`` reads ``run_dir/infer/results.json`` (format ``wmaudit-results/1``, read
into its records by :func:`wmaudit.results.read_results`; ``docs/results-format.md`` documents
every field) and returns :class:`RunFrames`: one long-format ``polars.DataFrame`` per table of the
report, and the audit rows ``run_dir/audit/rows.parquet`` as a ``polars.LazyFrame``. Every frame has a fixed
schema (a column the results leave out is null, never missing), so analyses can be written once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from wmaudit.results import BankPoint, CheckpointInterval, PricePoint, ProfilePoint, Results, ResultsError, read_results

RESULTS_FILE = Path("infer") / "results.json"
ROWS_FILE = Path("audit") / "rows.parquet"

POLICIES_SCHEMA = {"policy": pl.String, "label": pl.String, "kind": pl.String, "checkpoint": pl.Int64,
                   "regret": pl.Float64, "latency_ms": pl.Float64, "cost": pl.Float64, "escalation_rate": pl.Float64}
INTERVAL = ("point", "low", "high", "upper")
BREAK_EVEN = {"break_even_status": pl.String, "break_even_price": pl.Float64, "break_even_root": pl.Float64,
              "break_even_low": pl.Float64, "break_even_high": pl.Float64, "break_even_regret_difference": pl.Float64,
              "break_even_latency_difference_ms": pl.Float64, "break_even_replicates_slower": pl.Int64,
              "break_even_replicates_crossing": pl.Int64}
COMPARISONS_SCHEMA = {"comparison": pl.String, "candidate": pl.String, "reference": pl.String, "primary": pl.Boolean,
                      "scheme": pl.String, "reps": pl.Int64, "seed": pl.Int64, "family_size": pl.Int64,
                      "upper_quantile": pl.Float64, **{k: pl.Float64 for k in INTERVAL},
                      **{f"crossed_{k}": pl.Float64 for k in INTERVAL}, "correction": pl.String,
                      "stepdown_step": pl.Int64, "stepdown_rejected": pl.Boolean, **BREAK_EVEN}
ROBUSTNESS_SCHEMA = {"comparison": pl.String, "primary": pl.Boolean, "kind": pl.String, "unit": pl.String,
                     "point": pl.Float64, "low": pl.Float64, "high": pl.Float64}
SENSITIVITY_SCHEMA = {"thresholds": pl.String, "price": pl.Float64, "comparison": pl.String,
                      "point": pl.Float64, "low": pl.Float64, "high": pl.Float64}
COSTS_SCHEMA = {"thresholds": pl.String, "price": pl.Float64, "policy": pl.String, "cost": pl.Float64}
GATES_SCHEMA = {"gate": pl.String, "kind": pl.String, "comparisons": pl.List(pl.String), "bound": pl.Float64,
                "verdict": pl.String, "required": pl.Boolean, "detail": pl.String}
QUALITY_SCHEMA = {"checkpoint": pl.Int64, "capacity": pl.String, "regret": pl.Float64, "oracle_agreement": pl.Float64,
                  "clairvoyant_regret": pl.Float64, "random_candidate_regret": pl.Float64}
GAIN_SCHEMA = {"statistic": pl.String, "comparison": pl.String, "grid": pl.String, "point": pl.Float64,
               "low": pl.Float64, "high": pl.Float64, "replicates_defined": pl.Int64}
PROFILE_SCHEMA = {"comparison": pl.String, "level": pl.Float64, "x": pl.Float64, "cdf": pl.Float64, "low": pl.Float64,
                  "high": pl.Float64}
SWEEP_SCHEMA = {"label": pl.String, "escalation_rate": pl.Float64, "cost": pl.Float64, "regret": pl.Float64,
                "latency_ms": pl.Float64}
#: ``thresholds`` of a price-sensitivity row: re-selected on validation at each price, or frozen at
#: the primary price's values.
RESELECTED, FROZEN = "reselected", "frozen"


@dataclass(frozen=True)
class RunFrames:
    """The results of one run.

    - ``policies``: one row per policy × checkpoint pair (``policy, label, kind, checkpoint,
      regret, latency_ms, cost, escalation_rate``) at the primary price.
    - ``comparisons``: one row per comparison: ``point, low, high, upper``, ``primary``,
      ``scheme``, bootstrap settings, the crossed sensitivity (``crossed_*``) and the break-even
      price with frozen thresholds (``break_even_*``), null where the results have none.
    - ``robustness``: ``comparison, primary, kind, unit, point, low, high`` with ``kind`` one of
      ``per_checkpoint`` / ``per_bank`` / ``per_profile`` and ``unit`` the checkpoint seed, bank or
      profile (as a string).
    - ``price_sensitivity``: ``thresholds, price, comparison, point, low, high`` with
      ``thresholds`` ``"reselected"`` (``price_sensitivity``) or ``"frozen"``
      (``frozen_price_sensitivity``); ``price_costs`` the policies' costs there
      (``thresholds, price, policy, cost``).
    - ``gates``: one row per gate as recorded.
    - ``model_quality``: one row per checkpoint × capacity (``regret, oracle_agreement,
      clairvoyant_regret, random_candidate_regret`` and one ``r2_<field>`` column per consequence
      field), or None when the results have no ``model_quality``.
    - ``gain``: what the candidate recovers (``results.gain``), one row per statistic:
      ``statistic`` one of ``gap_recovered``, ``full_gap_recovered``, ``apgr``, ``cpt50``, ``cpt80``,
      ``aiq``, ``random_apgr`` (``grid`` ``validation-selected`` or ``audit-score-quantiles``) and
      ``improvement`` (per primary ``comparison``), with ``point, low, high`` and
      ``replicates_defined`` (null where not recorded); empty when the results have no gain record.
    - ``state_profiles``: the per-state effect CDF with its pointwise band, ``comparison, level, x,
      cdf, low, high``; ``sweep``: the validation-selected sweep's points (``label,
      escalation_rate, cost, regret, latency_ms``).
    - ``rows``: ``pl.scan_parquet`` of the audit rows (one row per bank × checkpoint × state ×
      task: regrets, float32 router scores).
    - ``results``: the results records themselves (:class:`wmaudit.results.Results`).
    """

    run_dir: Path
    policies: pl.DataFrame
    comparisons: pl.DataFrame
    robustness: pl.DataFrame
    price_sensitivity: pl.DataFrame
    price_costs: pl.DataFrame
    gates: pl.DataFrame
    model_quality: pl.DataFrame | None
    rows: pl.LazyFrame
    gain: pl.DataFrame
    state_profiles: pl.DataFrame
    sweep: pl.DataFrame
    results: Results = field(repr=False, compare=False)


def _frame(rows: list[dict[str, Any]], schema: dict[str, Any]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=schema, orient="row") if rows else pl.DataFrame(schema=schema)


def policies_frame(results: Results) -> pl.DataFrame:
    rows = [{"policy": p.name, "label": p.label, "kind": p.kind, "checkpoint": row.checkpoint, "regret": row.regret,
             "latency_ms": row.latency_ms, "cost": row.cost, "escalation_rate": row.escalation_rate}
            for p in results.policies for row in p.per_checkpoint]
    return _frame(rows, POLICIES_SCHEMA)


def comparisons_frame(results: Results) -> pl.DataFrame:
    rows = []
    for c in results.comparisons:
        be = c.break_even
        rows.append({
            "comparison": c.name, "candidate": c.candidate, "reference": c.reference, "primary": c.primary,
            "scheme": c.scheme, "reps": c.reps, "seed": c.seed, "family_size": c.family_size,
            "upper_quantile": c.upper_quantile, **{k: getattr(c, k) for k in INTERVAL},
            **{f"crossed_{k}": None if c.crossed is None else getattr(c.crossed, k) for k in INTERVAL},
            "correction": c.correction, "stepdown_step": None if c.stepdown is None else c.stepdown.step,
            "stepdown_rejected": None if c.stepdown is None else c.stepdown.rejected,
            **{key: None if be is None else getattr(be, key.removeprefix("break_even_")) for key in BREAK_EVEN},
        })
    return _frame(rows, COMPARISONS_SCHEMA)


def robustness_frame(results: Results) -> pl.DataFrame:
    rows = []
    for c in results.comparisons:
        units: list[tuple[str, str, CheckpointInterval | BankPoint | ProfilePoint]] = [
            *(("per_checkpoint", str(row.checkpoint), row) for row in c.per_checkpoint),
            *(("per_bank", row.bank, row) for row in c.per_bank),
            *(("per_profile", row.profile, row) for row in c.per_profile)]
        rows += [{"comparison": c.name, "primary": c.primary, "kind": kind, "unit": unit, "point": row.point,
                  "low": row.low, "high": row.high} for kind, unit, row in units]
    return _frame(rows, ROBUSTNESS_SCHEMA)


def _sensitivity_lists(results: Results) -> list[tuple[str, PricePoint]]:
    return [(RESELECTED, pt) for pt in results.price_sensitivity] + \
        [(FROZEN, pt) for pt in results.frozen_price_sensitivity]


def price_sensitivity_frame(results: Results) -> pl.DataFrame:
    rows = [{"thresholds": how, "price": pt.price, "comparison": name, "point": d.point, "low": d.low, "high": d.high}
            for how, pt in _sensitivity_lists(results) for name, d in pt.differences.items()]
    return _frame(rows, SENSITIVITY_SCHEMA)


def price_costs_frame(results: Results) -> pl.DataFrame:
    rows = [{"thresholds": how, "price": pt.price, "policy": name, "cost": cost}
            for how, pt in _sensitivity_lists(results) for name, cost in pt.costs.items()]
    return _frame(rows, COSTS_SCHEMA)


def gates_frame(results: Results) -> pl.DataFrame:
    rows = [{"gate": g.name, "kind": g.kind, "comparisons": list(g.comparisons), "bound": g.bound,
             "verdict": g.verdict, "required": g.required, "detail": g.detail}
            for g in results.gates]
    return _frame(rows, GATES_SCHEMA)


def model_quality_frame(results: Results) -> pl.DataFrame | None:
    quality = results.model_quality
    if quality is None:
        return None
    fields: list[str] = list(quality.fields)
    for row in quality.per_checkpoint:
        for fit in (row.medium, row.full):
            fields += [f for f in fit.r2 if f not in fields]
    schema = {**QUALITY_SCHEMA, **{f"r2_{f}": pl.Float64 for f in fields}}
    rows = [{"checkpoint": row.checkpoint, "capacity": capacity, "regret": fit.regret,
             "oracle_agreement": fit.oracle_agreement, "clairvoyant_regret": row.clairvoyant_regret,
             "random_candidate_regret": quality.random_candidate_regret, **{f"r2_{f}": fit.r2.get(f) for f in fields}}
            for row in quality.per_checkpoint for capacity, fit in (("medium", row.medium), ("full", row.full))]
    return _frame(rows, schema)


def gain_frame(results: Results) -> pl.DataFrame:
    g = results.gain
    rows: list[dict[str, Any]] = []
    if g is not None:
        for name, share in (("gap_recovered", g.gap_recovered), ("full_gap_recovered", g.full_gap_recovered)):
            rows.append({"statistic": name, "comparison": None, "grid": None, "point": share.point, "low": share.low,
                         "high": share.high, "replicates_defined": share.replicates_defined})
        for sweep in (g.sweep, g.optimism):
            if sweep is None:
                continue
            for name in ("apgr", "cpt50", "cpt80", "aiq"):
                m = getattr(sweep, name)
                rows.append({"statistic": name, "comparison": None, "grid": sweep.grid, "point": m.point, "low": m.low,
                             "high": m.high, "replicates_defined": None if name == "aiq" else sweep.replicates_defined})
            rows.append({"statistic": "random_apgr", "comparison": None, "grid": sweep.grid, "point": sweep.random_apgr,
                         "low": None, "high": None, "replicates_defined": None})
        rows += [{"statistic": "improvement", "comparison": i.comparison, "grid": None, "point": i.point, "low": i.low,
                  "high": i.high, "replicates_defined": None} for i in g.improvement]
    return _frame(rows, GAIN_SCHEMA)


def state_profiles_frame(results: Results) -> pl.DataFrame:
    profiles = results.gain.profiles if results.gain is not None else ()
    rows = [{"comparison": p.comparison, "level": level, "x": x, "cdf": cdf, "low": low, "high": high}
            for p in profiles for level, x, cdf, low, high in zip(p.levels, p.x, p.cdf, p.low, p.high)]
    return _frame(rows, PROFILE_SCHEMA)


def sweep_frame(results: Results) -> pl.DataFrame:
    points = results.gain.sweep.points if results.gain is not None and results.gain.sweep is not None else ()
    return _frame([{"label": p.label, "escalation_rate": p.escalation_rate, "cost": p.cost, "regret": p.regret,
                    "latency_ms": p.latency_ms} for p in points], SWEEP_SCHEMA)


def load_results(run_dir: str | os.PathLike[str]) -> RunFrames:
    """The results of a finished ``wmaudit run`` directory as polars frames (see :class:`RunFrames`).

    Raises :class:`~wmaudit.results.ResultsError` naming the file when ``infer/results.json`` or
    ``audit/rows.parquet`` is missing or the results do not follow ``wmaudit-results/1``.
    """
    root = Path(run_dir)
    if not root.is_dir():
        raise ResultsError(f"{root}: no such run directory")
    for relative, stage in ((RESULTS_FILE, "infer"), (ROWS_FILE, "audit")):
        if not (root / relative).is_file():
            raise ResultsError(f"{root / relative}: missing; is {root} a run whose {stage} stage finished "
                               f"(wmaudit run PROTOCOL --out {root})?")
    results = read_results(root / RESULTS_FILE)
    return RunFrames(
        run_dir=root,
        policies=policies_frame(results),
        comparisons=comparisons_frame(results),
        robustness=robustness_frame(results),
        price_sensitivity=price_sensitivity_frame(results),
        price_costs=price_costs_frame(results),
        gates=gates_frame(results),
        model_quality=model_quality_frame(results),
        rows=pl.scan_parquet(root / ROWS_FILE),
        gain=gain_frame(results),
        state_profiles=state_profiles_frame(results),
        sweep=sweep_frame(results),
        results=results,
    )


__all__ = ["FROZEN", "RESELECTED", "RunFrames", "load_results"]
