"""How much of the available gain a router recovers, with intervals through the protocol's scheme.

Descriptive statistics, never a gate (issue 21, items 3 and 4):

- **Gap recovered** (:func:`gap_recovered`): ``(cost_M − cost_cand) / (cost_M − cost_clair)``, the
  share of the Fixed Medium to clairvoyant gap the candidate closes, and the same against Fixed
  Full, ``(cost_M − cost_cand) / (cost_M − cost_F)``, all at the primary price.
- **Sweep metrics** (:func:`sweep`): the candidate's thresholds replayed on the audit rows as a
  curve of (strong-call share, decision cost) points, summarized as RouteLLM does (APGR, CPT(50%),
  CPT(80%), :func:`routellm_metrics`) and as RouterBench does (AIQ, :func:`aiq`), beside the random
  line at the same shares.
- **Paired probability of improvement** (:func:`improvement`): the share of physical states on
  which the candidate's state-averaged cost is below the reference's, ties counted half; and the
  empirical CDF of the per-state effects with a pointwise band (:func:`state_profile`).

Every interval resamples states exactly as the comparisons do: each quantity is a mean over
states (or a ratio of two such means), bootstrapped by the engine under the comparison's scheme,
seed and replicates, so replicate ``b`` of every quantity uses the same resampled states. A ratio's
interval is the percentile interval of the per-replicate ratios; when a replicate's denominator is
not positive the ratio of that replicate is undefined, and the interval is then not given (null),
with the count of defined replicates recorded (as for the break-even price).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wmaudit.analysis.design import Design
from wmaudit.analysis.engines import Engine, ReferenceEngine
from wmaudit.analysis.jobs import Sweep
from wmaudit.errors import WmauditError
from wmaudit.routing.policies import price_rows
from wmaudit.stats.thresholds import serialize_threshold

F64 = NDArray[np.float64]
#: Quantile levels of the per-state effects at which the profile's CDF is drawn with its band.
PROFILE_LEVELS = tuple(k / 10 for k in range(11))
#: What a state profile records per level, beside the levels.
PROFILE_FIELDS = ("levels", "x", "cdf", "low", "high")
#: AIQ's interval is computed only when its hull work (RouterBench's triple loop: C(n, 3) chords per
#: replicate, in Python, about 5 µs each here) times the replicates is at most this many chords
#: (about 10 s), so that verify's budget always admits what a release records.
AIQ_WORK = 2_000_000
#: The CPT levels recorded (RouteLLM reports 20%, 50% and 80%; the issue asks for 50% and 80%).
CPT_LEVELS = (0.5, 0.8)
VALIDATION_GRID = "validation-selected"
VALIDATION_CANDIDATES = "validation-candidates"
AUDIT_GRID = "audit-score-quantiles"
#: The sweep metrics with an interval (a point, low and high each).
SWEEP_METRICS = ("apgr", "cpt50", "cpt80", "aiq")
#: The sweep grids a candidate's curve is drawn on.
SWEEP_GRIDS = (VALIDATION_CANDIDATES, VALIDATION_GRID, AUDIT_GRID)


class GainError(WmauditError, ValueError):
    """A gain statistic the design cannot give (no Fixed Medium, no clairvoyant bound, no scores)."""


@dataclass(frozen=True)
class Resampling:
    """How every gain interval resamples: the comparisons' scheme, replicates, seed and levels."""

    scheme: str
    reps: int
    seed: int
    interval: tuple[float, float]


# --- the projects' formulas, on one curve ----------------------------------------------------------


def routellm_metrics(share: F64, quality: F64, weak: float, strong: float,
                     levels: Sequence[float] = CPT_LEVELS) -> tuple[float, list[float]]:
    """APGR and CPT(x) of one curve as RouteLLM's ``routellm/evals/evaluate.py`` computes them:
    points sorted by strong-call percentage (here stably), ``AUC = trapz(quality, pct / 100)``,
    ``APGR = (AUC − weak_AUC) / (strong_AUC − weak_AUC)`` with the constant weak and strong curves
    integrated over the same percentages, and ``CPT(x) = interp(weak + x (strong − weak), quality,
    pct)`` (in percent, as RouteLLM prints it; ``np.interp`` clamps outside the curve's range).
    ``quality`` is higher-is-better (here minus the decision cost)."""
    order = np.argsort(share, kind="stable")
    pct = (np.asarray(share, dtype=np.float64) * 100)[order]
    q = np.asarray(quality, dtype=np.float64)[order]
    auc = np.trapezoid(q, pct / 100)
    weak_auc = np.trapezoid(np.full(len(pct), weak, dtype=float), pct / 100)
    strong_auc = np.trapezoid(np.full(len(pct), strong, dtype=float), pct / 100)
    apgr = float((auc - weak_auc) / (strong_auc - weak_auc))
    cpt = [float(np.interp(x * (strong - weak) + weak, q, pct)) for x in levels]
    return apgr, cpt


def routellm_defined(share: F64, weak: float, strong: float) -> bool:
    """APGR's denominator ``(strong − weak) × (share range)`` is positive: Full is better than
    Medium and the curve spans more than one share."""
    return bool(strong > weak and np.max(share) > np.min(share))


def _hull(points: F64) -> F64:
    """RouterBench's non-decreasing convex hull (``evaluation/AIQ.py``,
    ``get_non_descreasing_convex_hull_of``), literally: every interior point raised to the highest
    chord above it, the end points kept, then every point lower than its predecessor dropped."""
    p = points[points[:, 0].argsort()]
    hull: list[list[float]] = []
    xs: list[float] = []

    def put(x: float, y: float) -> None:
        if x not in xs:
            hull.append([x, y])
            xs.append(x)
            return
        for entry in hull:
            if entry[0] == x and entry[1] < y:
                entry[1] = y
                break
            if entry[0] == x and entry[1] > y:
                break

    n = len(p)
    for i in range(n):
        for j in range(i, n):
            x1, y1 = p[i]
            x2, y2 = p[j]
            # RouterBench visits every k; in x order only i < k < j can lie strictly between
            for k in range(i + 1, j):
                x, y = p[k]
                if x1 < x < x2:
                    chord = float(np.interp(x, [x1, x2], [y1, y2]))
                    put(float(x), chord if y < chord else float(y))
    if p[-1][0] not in xs and (not hull or p[-1][1] >= hull[-1][1]):
        hull.append([float(p[-1][0]), float(p[-1][1])])
    if p[0][0] not in [h[0] for h in hull]:
        hull = [[float(p[0][0]), float(p[0][1])]] + hull
    out = np.array(hull, dtype=np.float64)
    out = out[out[:, 0].argsort()]
    drop = [i for i in range(1, len(out)) if out[i][1] < out[i - 1][1]]
    return np.delete(out, drop, axis=0)


def aiq(cost: F64, quality: F64) -> float:
    """RouterBench's AIQ of one router (``calc_AIQ``): the area under its non-decreasing convex
    hull in the (cost, quality) plane, extended flat to the largest cost, over that cost."""
    hull = _hull(np.column_stack([np.asarray(cost, dtype=np.float64), np.asarray(quality, dtype=np.float64)]))
    top = float(np.max(hull[:, 0]))
    hull = np.vstack((hull, np.array([top, hull[-1, 1]])))
    return float(np.trapezoid(hull[:, 1], hull[:, 0]) / top)


def aiq_chords(points: int) -> int:
    """The chords RouterBench's hull visits on a curve of ``points`` points: ``C(points, 3)``."""
    return points * (points - 1) * (points - 2) // 6


def with_aiq_interval(points: int, reps: int) -> bool:
    """Whether a sweep of ``points`` settings at ``reps`` replicates gives AIQ an interval."""
    return aiq_chords(points) * reps <= AIQ_WORK


# --- intervals of means and ratios of means -----------------------------------------------------------


def _interval(values: F64, interval: tuple[float, float]) -> tuple[float, float]:
    return float(np.quantile(values, interval[0])), float(np.quantile(values, interval[1]))


def ratio(numerator: tuple[float, F64], denominator: tuple[float, F64], interval: tuple[float, float]) -> dict[str, Any]:
    """``numerator / denominator`` at the point and per replicate (same resampled states)."""
    (n, nb), (d, db) = numerator, denominator
    defined = db > 0
    both = bool(defined.all())
    low, high = _interval(nb / db, interval) if both else (None, None)
    return {"point": n / d if d > 0 else None, "low": low, "high": high, "numerator": n, "denominator": d,
            "replicates_defined": int(defined.sum())}


class Gain:
    """The gain statistics of one design, through one engine and one resampling."""

    def __init__(self, design: Design, engine: Engine, resampling: Resampling, medium: str = "fixed-medium"):
        self.design, self.engine, self.r = design, engine, resampling
        self._paths = medium

    def _fixed(self) -> tuple[F64, F64]:
        """Fixed Medium's and Fixed Full's cost per row, from the paths of policy ``medium``."""
        d = self.design
        if self._paths not in d.policies:
            raise GainError(f"gain: needs Fixed Medium's paths (policy {self._paths})")
        fixed = d.policies[self._paths]
        return d.regret_medium + d.price * fixed.default_ms, d.regret_full + d.price * fixed.escalated_ms

    @property
    def medium(self) -> F64:
        return self._fixed()[0]

    @property
    def full(self) -> F64:
        return self._fixed()[1]

    def mean(self, values: F64) -> tuple[float, F64]:
        """The scheme's point of ``values`` (one per row) and its bootstrap replicates."""
        r = self.r
        return self.engine.replicates(r.scheme, self.design.bank_arrays(np.ascontiguousarray(values, dtype=np.float64)),
                                      reps=r.reps, seed=r.seed)

    def point(self, values: F64) -> float:
        """The scheme's point of ``values`` (one per row) without resampling: the mean of the state
        means (state-clustered) or the mean of the bank means of the state means (bank-stratified),
        the engines' point bit for bit."""
        return ReferenceEngine._point(self.r.scheme, [np.ascontiguousarray(b, dtype=np.float64) for b in
                                                     self.design.bank_arrays(np.ascontiguousarray(values, dtype=np.float64))])

    def state_mean(self, per_state: Sequence[F64]) -> tuple[float, F64]:
        """The scheme's point and replicates of one value per state (one array per bank)."""
        r = self.r
        return self.engine.replicates(r.scheme, [np.ascontiguousarray(v, dtype=np.float64).reshape(1, -1, 1) for v in per_state],
                                      reps=r.reps, seed=r.seed)

    def gap_recovered(self, candidate: F64, clairvoyant: F64) -> dict[str, Any]:
        """Both shares of the candidate's cost rows ``candidate``: of the Medium-to-clairvoyant gap
        and of the Medium-to-Full gap."""
        medium, full = self._fixed()
        saved = self.mean(medium - candidate)
        return {"clairvoyant": ratio(saved, self.mean(medium - clairvoyant), self.r.interval),
                "full": ratio(saved, self.mean(medium - full), self.r.interval)}

    def improvement(self, effects: Sequence[F64]) -> dict[str, Any]:
        """The share of states whose candidate-minus-reference effect is negative, ties counted half."""
        wins = [(e < 0).astype(np.float64) + 0.5 * (e == 0) for e in effects]
        point, reps = self.state_mean(wins)
        low, high = _interval(reps, self.r.interval)
        ties = float(np.mean(np.concatenate([e == 0 for e in effects])))
        return {"point": point, "low": low, "high": high, "tie_rate": ties}

    def state_profile(self, effects: Sequence[F64], levels: Sequence[float] = PROFILE_LEVELS) -> dict[str, Any]:
        """The empirical CDF of the per-state effects at their quantiles ``levels`` with its
        pointwise percentile band (each point bootstrapped under the scheme)."""
        pooled = np.concatenate(list(effects))
        xs = [float(x) for x in np.quantile(pooled, list(levels))]
        cdf, low, high = [], [], []
        for x in xs:
            point, reps = self.state_mean([(e <= x).astype(np.float64) for e in effects])
            lo, hi = _interval(reps, self.r.interval)
            cdf.append(point)
            low.append(lo)
            high.append(hi)
        return {"levels": list(levels), "x": xs, "cdf": cdf, "low": low, "high": high}

    # --- the sweep ---------------------------------------------------------------------------------

    def grid_points(self, policy: str, grid: str, quantiles: int = 101,
                    candidates: Sequence[tuple[str, ...]] | None = None) -> list[tuple[str, tuple[str, ...]]]:
        """The (label, per-checkpoint thresholds) of a sweep: the two constant endpoints, then the
        thresholds validation selected at each declared price (``validation-selected``), every
        candidate of the validation grid development chose them from (``validation-candidates``:
        ``candidates[k]`` one threshold per checkpoint pair, as development recorded it) or the
        float32 quantiles of the audit scores per checkpoint pair (``audit-score-quantiles``,
        RouteLLM's practice); duplicates (the same thresholds on every pair) kept once."""
        p = self.design.policies[policy]
        pairs = len(self.design.checkpoints)
        points = [("never", ("inf",) * pairs), ("always", ("-inf",) * pairs)]
        if grid == VALIDATION_CANDIDATES:
            if candidates is None:
                raise GainError("grid: validation-candidates needs the recorded validation grid")
            points += [(f"candidate {k}", tuple(texts)) for k, texts in enumerate(candidates)]
        elif grid == VALIDATION_GRID:
            points += [(f"price {price:g}", tuple(texts)) for price, texts in sorted(p.thresholds.items())]
        elif grid == AUDIT_GRID:
            assert p.score is not None
            per_pair = [np.quantile(p.score[rows], np.linspace(0, 1, quantiles)).astype(np.float32)
                        for rows in self.design.checkpoint_rows]
            points += [(f"quantile {k}", tuple(serialize_threshold(q[k]) for q in per_pair)) for k in range(quantiles)]
        else:
            raise GainError(f"grid: {grid!r} is not {VALIDATION_GRID}, {VALIDATION_CANDIDATES} or {AUDIT_GRID}")
        seen: set[tuple[str, ...]] = set()
        out = []
        for label, texts in points:
            if texts not in seen:
                seen.add(texts)
                out.append((label, texts))
        return out

    def sweep_jobs(self, policy: str, candidates: Sequence[tuple[str, ...]] | None = None,
                   quantiles: int = 101) -> tuple[Sweep, Sweep]:
        """The two sweeps of ``policy`` an audit records: on the validation grid development
        recorded (``candidates``; the thresholds selected at each declared price when it recorded
        none), with intervals, and on ``quantiles`` audit-score quantiles (the optimism gap), points only."""
        sealed = VALIDATION_CANDIDATES if candidates else VALIDATION_GRID
        return (Sweep(policy, self._paths, sealed, tuple(self.grid_points(policy, sealed, candidates=candidates)), True),
                Sweep(policy, self._paths, AUDIT_GRID, tuple(self.grid_points(policy, AUDIT_GRID, quantiles)), False))

    def sweep(self, policy: str, mask_of: Any, grid: str, quantiles: int = 101, intervals: bool = True,
              candidates: Sequence[tuple[str, ...]] | None = None,
              settings: Sequence[tuple[str, tuple[str, ...]]] | None = None) -> dict[str, Any]:
        """The candidate's curve on ``grid`` (or on the given ``settings``, as :meth:`grid_points`
        lists them: a release's) and its RouteLLM and RouterBench summaries (with percentile
        intervals of APGR and CPT when ``intervals``, and of AIQ when :func:`with_aiq_interval`)."""
        d, p = self.design, self.design.policies[policy]
        if settings is None:
            settings = self.grid_points(policy, grid, quantiles, candidates)
        n = len(settings)
        with_aiq = intervals and with_aiq_interval(n, self.r.reps)
        rows = []
        boot: dict[str, list[F64]] = {"cost": [], "escalation_rate": [], "regret": [], "latency_ms": []}
        for label, texts in settings:
            priced = price_rows(p.rule, d.regret_medium, d.regret_full, p.default_ms, p.escalated_ms, d.price,
                                mask=mask_of(p, texts))
            assert priced.mask is not None
            values = {"cost": priced.cost, "escalation_rate": priced.mask.astype(np.float64), "regret": priced.regret,
                      "latency_ms": priced.latency}
            row: dict[str, Any] = {"label": label}
            for key, v in values.items():
                if intervals and (key in ("cost", "escalation_rate") or with_aiq):
                    row[key], b = self.mean(v)
                    boot[key].append(b)
                else:
                    row[key] = self.point(v)
            rows.append(row)
        share = np.array([r["escalation_rate"] for r in rows])
        quality = -np.array([r["cost"] for r in rows])
        medium, full = self._fixed()
        (m, mb), (f, fb) = (self.mean(medium), self.mean(full)) if intervals else \
            ((self.point(medium), None), (self.point(full), None))
        out: dict[str, Any] = {"grid": grid, "points": rows if intervals else [], "grid_points": len(rows),
                               "weak_cost": m, "strong_cost": f, "replicates_defined": None}
        defined = routellm_defined(share, -m, -f)
        apgr, cpt = routellm_metrics(share, quality, -m, -f) if defined else (None, [None] * len(CPT_LEVELS))
        random_quality = -((1 - share) * m + share * f)
        random_apgr = routellm_metrics(share, random_quality, -m, -f)[0] if defined else None
        metric: dict[str, Any] = {"apgr": {"point": apgr}, "random_apgr": random_apgr,
                                  **{f"cpt{round(x * 100)}": {"point": None if v is None else v / 100}
                                     for x, v in zip(CPT_LEVELS, cpt)}}
        if intervals:
            assert mb is not None and fb is not None
            S, C = np.stack(boot["escalation_rate"], axis=1), np.stack(boot["cost"], axis=1)
            ok = [routellm_defined(S[b], -mb[b], -fb[b]) for b in range(self.r.reps)]
            metric["replicates_defined"] = int(sum(ok))
            if all(ok):
                per = [routellm_metrics(S[b], -C[b], -mb[b], -fb[b]) for b in range(self.r.reps)]
                metric["apgr"]["low"], metric["apgr"]["high"] = _interval(np.array([a for a, _ in per]), self.r.interval)
                for k, x in enumerate(CPT_LEVELS):
                    lo, hi = _interval(np.array([c[k] for _, c in per]) / 100, self.r.interval)
                    metric[f"cpt{round(x * 100)}"] |= {"low": lo, "high": hi}
        for key in ("apgr", *(f"cpt{round(x * 100)}" for x in CPT_LEVELS)):
            metric[key].setdefault("low", None)
            metric[key].setdefault("high", None)
        latency = np.array([r["latency_ms"] for r in rows])
        point = aiq(latency, -np.array([r["regret"] for r in rows])) if n > 1 and latency.max() > 0 else None
        low = high = None
        if with_aiq and point is not None:
            L, R = np.stack(boot["latency_ms"], axis=1), np.stack(boot["regret"], axis=1)
            if bool((L.max(axis=1) > 0).all()):
                low, high = _interval(np.array([aiq(L[b], -R[b]) for b in range(self.r.reps)]), self.r.interval)
        metric["aiq"] = {"point": point, "low": low, "high": high}
        return out | metric


__all__ = ["AIQ_WORK", "AUDIT_GRID", "CPT_LEVELS", "SWEEP_GRIDS", "VALIDATION_CANDIDATES", "Gain", "GainError",
           "PROFILE_FIELDS", "PROFILE_LEVELS", "Resampling", "SWEEP_METRICS", "VALIDATION_GRID", "aiq", "aiq_chords", "ratio",
           "routellm_defined", "routellm_metrics", "with_aiq_interval"]
