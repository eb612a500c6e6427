"""The two engines ``wmaudit verify`` can recompute a release with.

``core`` (the default) is the Rust core through :mod:`wmaudit.stats`: fast, multi-threaded,
and specified bit for bit against the NumPy scripts. ``reference`` is those plain NumPy scripts
(:mod:`wmaudit.stats.reference`) and :mod:`hashlib`, and never calls the compiled core: a third
party who trusts NumPy but not our Rust gets the same numbers from code short enough to read.
Both engines share everything that is not numerics — the manifest reader, the gate rules
(:mod:`wmaudit.gates`), how columns are combined — and must agree bit for bit (tested).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from wmaudit.errors import ArgumentError, ArgumentTypeError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Summary:
    """A bootstrap's point, percentile interval and one-sided upper bound."""

    point: float
    low: float
    high: float
    upper: float
    scheme: str


@dataclass(frozen=True)
class Stepped:
    """A family member's bootstrap after the Romano–Wolf stepdown: its summary (``upper`` the
    stepdown bound), the bound's quantile level, the step that decided it and whether its
    hypothesis was rejected."""

    summary: Summary
    level: float
    step: int
    rejected: bool


def _stepped(points: Sequence[tuple[float, float, float]], scheme: str, raw: Mapping[str, Sequence[Any]]) -> list[Stepped]:
    """``raw`` per member (``level``, ``upper``, ``step``, ``rejected``) beside each member's point and interval."""
    return [Stepped(Summary(point, low, high, float(raw["upper"][j]), scheme), float(raw["level"][j]), int(raw["step"][j]),
                    bool(raw["rejected"][j]))
            for j, (point, low, high) in enumerate(points)]


class Engine(Protocol):
    name: str

    def bootstrap(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int, interval: tuple[float, float],
                  alpha: float = 0.05, family_size: int = 1) -> Summary: ...

    def bootstrap_shared(self, scheme: str, members: Sequence[Sequence[F64]], family_sizes: Sequence[int], *, reps: int,
                         seed: int, interval: tuple[float, float], alpha: float = 0.05) -> list[Summary]: ...

    def replay(self, scores: NDArray[np.float32], threshold: str) -> NDArray[np.bool_]: ...

    def digest(self, mask: NDArray[np.bool_]) -> str: ...

    def matched_count(self, medium: Sequence[F64], full: Sequence[F64], counts: Sequence[int], candidate_cost: float,
                      draws: int, seed: int) -> tuple[float, float]: ...

    def break_even(self, scheme: str, regret: Sequence[F64], latency: Sequence[F64], *, reps: int, seed: int,
                   interval: tuple[float, float]) -> dict[str, Any]: ...

    def replicates(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int) -> tuple[float, F64]: ...

    def stepdown(self, scheme: str, members: Sequence[Sequence[F64]], bounds: Sequence[float | None], *, reps: int,
                 seed: int, interval: tuple[float, float], alpha: float) -> list[Stepped]: ...


class CoreEngine:
    name = "core"

    def bootstrap(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int, interval: tuple[float, float],
                  alpha: float = 0.05, family_size: int = 1) -> Summary:
        from wmaudit.stats.bootstrap import bootstrap

        r = bootstrap(scheme, banks, reps=reps, seed=seed, interval=interval, alpha=alpha, family_size=family_size,
                      keep_replicates=False)
        return Summary(r.point, r.low, r.high, r.upper, r.scheme)

    def bootstrap_shared(self, scheme: str, members: Sequence[Sequence[F64]], family_sizes: Sequence[int], *, reps: int,
                         seed: int, interval: tuple[float, float], alpha: float = 0.05) -> list[Summary]:
        """:meth:`bootstrap` of each member (the same seed, so the same resamples): the
        state-clustered members of one state count on one draw of resamples, the rest one by one."""
        from wmaudit.stats.bootstrap import CLUSTERED, bootstrap_clustered_shared, scheme_name

        sizes = {b.shape[-2] if b.ndim == 3 else b.shape[-1] for banks in members for b in banks}
        if scheme_name(scheme) != CLUSTERED or len(sizes) != 1 or any(len(banks) != 1 for banks in members):
            return [self.bootstrap(scheme, banks, reps=reps, seed=seed, interval=interval, alpha=alpha, family_size=m)
                    for banks, m in zip(members, family_sizes)]
        runs = bootstrap_clustered_shared([banks[0] for banks in members], reps=reps, seed=seed, interval=interval,
                                          alpha=alpha, family_sizes=family_sizes)
        return [Summary(r.point, r.low, r.high, r.upper, r.scheme) for r in runs]

    def replay(self, scores: NDArray[np.float32], threshold: str) -> NDArray[np.bool_]:
        from wmaudit.stats.thresholds import replay_thresholds

        return replay_thresholds(scores, threshold)

    def digest(self, mask: NDArray[np.bool_]) -> str:
        from wmaudit.stats.thresholds import mask_digest

        return mask_digest(mask)

    def matched_count(self, medium: Sequence[F64], full: Sequence[F64], counts: Sequence[int], candidate_cost: float,
                      draws: int, seed: int) -> tuple[float, float]:
        from wmaudit.stats.benchmark import matched_count_benchmark

        bench = matched_count_benchmark(list(medium), list(full), list(counts), candidate_cost, draws=draws, seed=seed)
        return float(np.mean(bench.draw_costs)), float(bench.tail_fraction)

    def break_even(self, scheme: str, regret: Sequence[F64], latency: Sequence[F64], *, reps: int, seed: int,
                   interval: tuple[float, float]) -> dict[str, Any]:
        from wmaudit.stats.break_even import break_even

        return break_even(scheme, regret, latency, reps=reps, seed=seed, interval=interval).to_dict()

    def replicates(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int) -> tuple[float, F64]:
        """The scheme's point and its bootstrap replicates (what a ratio of two means needs)."""
        from wmaudit.stats.bootstrap import bootstrap

        r = bootstrap(scheme, banks, reps=reps, seed=seed, keep_replicates=True)
        assert r.bootstrap_distribution is not None
        return float(r.point), np.asarray(r.bootstrap_distribution, dtype=np.float64)

    def stepdown(self, scheme: str, members: Sequence[Sequence[F64]], bounds: Sequence[float | None], *, reps: int,
                 seed: int, interval: tuple[float, float], alpha: float) -> list[Stepped]:
        """Each member bootstrapped with the same seed (so the same resamples), then the
        Romano–Wolf stepdown over their replicates."""
        from wmaudit.stats.bootstrap import bootstrap
        from wmaudit.stats.stepdown import romano_wolf_stepdown

        runs = [bootstrap(scheme, banks, reps=reps, seed=seed, interval=interval, alpha=alpha,
                          family_size=len(members), keep_replicates=True) for banks in members]
        stepped = romano_wolf_stepdown(np.stack([np.asarray(r.bootstrap_distribution) for r in runs]), bounds, alpha)
        return _stepped([(r.point, r.low, r.high) for r in runs], scheme, asdict(stepped))


class ReferenceEngine:
    """Plain NumPy (:mod:`wmaudit.stats.reference`); nothing here calls the compiled core."""

    name = "reference"

    def bootstrap(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int, interval: tuple[float, float],
                  alpha: float = 0.05, family_size: int = 1) -> Summary:
        from wmaudit.stats import reference as ref

        # The core reads every array as its C-contiguous float64 copy; NumPy's reductions follow
        # the memory layout, so the reference is run on the same copy.
        banks = [np.ascontiguousarray(b, dtype=np.float64) for b in banks]
        point = self._point(scheme, banks)
        if scheme == "state-clustered":
            replicates = ref.clustered_replicates(banks[0], reps, seed, chunk=500)
        else:
            replicates = ref.scheme_replicates(scheme, banks, reps, seed)
        s = ref.summarize(point, replicates, interval, alpha, family_size)
        return Summary(s["point"], s["low"], s["high"], s["upper"], scheme)

    def bootstrap_shared(self, scheme: str, members: Sequence[Sequence[F64]], family_sizes: Sequence[int], *, reps: int,
                         seed: int, interval: tuple[float, float], alpha: float = 0.05) -> list[Summary]:
        """:meth:`bootstrap` of each member, one by one (the same seed, so the same resamples)."""
        return [self.bootstrap(scheme, banks, reps=reps, seed=seed, interval=interval, alpha=alpha, family_size=m)
                for banks, m in zip(members, family_sizes)]

    @staticmethod
    def _point(scheme: str, banks: Sequence[F64]) -> float:
        from wmaudit.stats import reference as ref

        if scheme == "state-clustered":
            if len(banks) != 1:
                raise ArgumentError(f"scheme: state-clustered takes one bank, got {len(banks)}")
            return float(ref.state_effects(banks[0]).mean())
        if scheme == "bank-stratified":
            return ref.stratified_point(banks)
        if scheme == "crossed-seed-state":
            return ref.crossed_point(banks)
        raise ArgumentError(f"scheme: unknown scheme {scheme!r}")

    def replicates(self, scheme: str, banks: Sequence[F64], *, reps: int, seed: int) -> tuple[float, F64]:
        from wmaudit.stats import reference as ref

        banks = [np.ascontiguousarray(b, dtype=np.float64) for b in banks]
        if scheme == "state-clustered":
            replicates = ref.clustered_replicates(banks[0], reps, seed, chunk=500)
        else:
            replicates = ref.scheme_replicates(scheme, banks, reps, seed)
        return self._point(scheme, banks), replicates

    def stepdown(self, scheme: str, members: Sequence[Sequence[F64]], bounds: Sequence[float | None], *, reps: int,
                 seed: int, interval: tuple[float, float], alpha: float) -> list[Stepped]:
        from wmaudit.stats import reference as ref

        runs = [self.replicates(scheme, banks, reps=reps, seed=seed) for banks in members]
        points = [(point, float(np.quantile(y, interval[0])), float(np.quantile(y, interval[1]))) for point, y in runs]
        stepped = ref.romano_wolf_stepdown(np.stack([y for _, y in runs]),
                                           [-np.inf if b is None else float(b) for b in bounds], alpha)
        return _stepped(points, scheme, stepped)

    def replay(self, scores: NDArray[np.float32], threshold: str) -> NDArray[np.bool_]:
        from wmaudit.stats import reference as ref

        if scores.dtype != np.float32:
            raise ArgumentTypeError(f"scores: must be float32, got {scores.dtype}")
        return ref.replay_thresholds(scores, threshold)

    def digest(self, mask: NDArray[np.bool_]) -> str:
        return hashlib.sha256(np.ascontiguousarray(mask).astype(np.uint8).tobytes()).hexdigest()

    def matched_count(self, medium: Sequence[F64], full: Sequence[F64], counts: Sequence[int], candidate_cost: float,
                      draws: int, seed: int) -> tuple[float, float]:
        from wmaudit.stats import reference as ref

        costs = ref.matched_count_draws(medium, full, counts, draws, seed)
        summary = ref.matched_count_summary(costs, candidate_cost)
        return float(summary["expected_cost"]), float(summary["tail_fraction"])

    def break_even(self, scheme: str, regret: Sequence[F64], latency: Sequence[F64], *, reps: int, seed: int,
                   interval: tuple[float, float]) -> dict[str, Any]:
        from wmaudit.stats import reference as ref
        from wmaudit.stats.break_even import BreakEven, status

        regret = [np.ascontiguousarray(b, dtype=np.float64) for b in regret]
        latency = [np.ascontiguousarray(b, dtype=np.float64) for b in latency]
        raw: dict[str, Any] = ref.break_even(scheme, regret, latency, reps, seed, interval)
        dr, dl = self._point(scheme, regret), self._point(scheme, latency)
        verdict = status(dr, dl)
        low, high = raw["interval"] if raw["interval"] is not None else (None, None)
        return BreakEven(dr, dl, verdict, -dr / dl if verdict == "crossing" else None, -dr / dl if dl > 0 else None,
                         low, high, int(raw["defined"]), int(raw["crossing"]), reps, seed, scheme).to_dict()


CORE = CoreEngine()
ENGINES: dict[str, Engine] = {"core": CORE, "reference": ReferenceEngine()}


def engine(name: str) -> Engine:
    if name not in ENGINES:
        raise ArgumentError(f"engine: {name!r} is not one of {', '.join(ENGINES)}")
    return ENGINES[name]
