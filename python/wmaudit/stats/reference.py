"""Plain NumPy versions of every statistic the core computes: the oracle of the tests and the
baseline of ``benchmarks/``. Kept deliberately literal; do not optimize.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from wmaudit.errors import ArgumentError


def state_effects(effects: NDArray[np.float64]) -> NDArray[np.float64]:
    return effects if effects.ndim == 1 else effects.mean(axis=2).mean(axis=0)


def seed_state_effects(bank: NDArray[np.float64]) -> NDArray[np.float64]:
    return bank if bank.ndim == 2 else bank.mean(axis=2)


def clustered_replicates(effects: NDArray[np.float64], reps: int, seed: int, chunk: int | None = None) -> NDArray[np.float64]:
    """``state[default_rng(seed).integers(0, n, size=(reps, n))].mean(axis=1)``.

    With ``chunk`` the index matrix is drawn ``chunk`` replicates at a time; NumPy's PCG64
    keeps the unused half of a draw, so the stream is the same.
    """
    state = state_effects(effects)
    rng = np.random.default_rng(seed)
    if chunk is None:
        idx = rng.integers(0, state.size, size=(reps, state.size))
        return state[idx].mean(axis=1)
    out = np.empty(reps)
    for start in range(0, reps, chunk):
        stop = min(start + chunk, reps)
        idx = rng.integers(0, state.size, size=(stop - start, state.size))
        out[start:stop] = state[idx].mean(axis=1)
    return out


def stratified_replicates(banks: Sequence[NDArray[np.float64]], reps: int, seed: int) -> NDArray[np.float64]:
    bank_states = [state_effects(e) for e in banks]
    rng = np.random.default_rng(seed)
    replicates = np.empty(reps)
    for b in range(reps):
        replicates[b] = np.mean([e[rng.integers(0, e.size, size=e.size)].mean() for e in bank_states])
    return replicates


def stratified_point(banks: Sequence[NDArray[np.float64]]) -> float:
    return float(np.mean([state_effects(e).mean() for e in banks]))


def crossed_replicates(banks: Sequence[NDArray[np.float64]], reps: int, seed: int) -> NDArray[np.float64]:
    matrices = [seed_state_effects(e) for e in banks]
    n_seeds = matrices[0].shape[0]
    rng = np.random.default_rng(seed)
    replicates = np.empty(reps)
    for b in range(reps):
        s = rng.integers(0, n_seeds, size=n_seeds)
        replicates[b] = np.mean(
            [E[s][:, rng.integers(0, E.shape[1], size=E.shape[1])].mean(axis=1).mean() for E in matrices]
        )
    return replicates


def crossed_point(banks: Sequence[NDArray[np.float64]]) -> float:
    return float(np.mean([seed_state_effects(e).mean(axis=1).mean() for e in banks]))


def summarize(
    point: float,
    replicates: NDArray[np.float64],
    interval: tuple[float, float] = (0.025, 0.975),
    alpha: float = 0.05,
    family_size: int = 1,
) -> dict[str, float]:
    return {
        "point": float(point),
        "low": float(np.quantile(replicates, interval[0])),
        "high": float(np.quantile(replicates, interval[1])),
        "upper": float(np.quantile(replicates, 1 - alpha / family_size)),
    }


def romano_wolf_stepdown(replicates: NDArray[np.float64], bounds: Sequence[float], alpha: float) -> dict[str, list]:
    """Romano–Wolf stepdown on the rows of ``replicates`` (the family's joint replicates), each
    balanced by its own upper-tail ranks ``v[j, k] = #{l: y[j, l] >= y[j, k]}``. At each step the
    active comparisons' level is ``1 − a``, ``a`` the largest tail level whose family tail (share
    of replicates with an active ``v <= a·R``) is at most ``alpha``, or ``alpha / |active|`` if
    larger, never above ``alpha``; bounds below ``bounds[j]`` are rejected and leave. See ``crates/wmaudit-core/src/stepdown.rs``."""
    y = np.asarray(replicates, dtype=np.float64)
    members, reps = y.shape
    ordered = np.sort(y, axis=1)
    tail = np.stack([reps - np.searchsorted(ordered[j], y[j], side="left") for j in range(members)])
    keep = int(np.floor(alpha * reps))
    out: dict[str, list] = {"level": [None] * members, "upper": [None] * members, "step": [0] * members,
                            "rejected": [False] * members}
    active, step = list(range(members)), 1
    while True:
        minima = np.sort(tail[active].min(axis=0))
        t = reps if keep >= reps else int(minima[keep]) - 1
        if t / reps >= alpha:
            level = 1 - alpha
        elif t / reps > alpha / len(active):
            level = 1.0 - t / reps
        else:
            level = 1 - alpha / len(active)
        uppers = {j: float(np.quantile(ordered[j], level)) for j in active}
        rejected = {j for j in active if uppers[j] < bounds[j]}
        for j in active:
            if j in rejected or not rejected:
                out["level"][j], out["upper"][j], out["step"][j], out["rejected"][j] = level, uppers[j], step, j in rejected
        active = [j for j in active if j not in rejected]
        if not rejected or not active:
            return out
        step += 1


def matched_count_draws(
    cost_medium: Sequence[NDArray[np.float64]],
    cost_full: Sequence[NDArray[np.float64]],
    counts: Sequence[int],
    draws: int,
    seed: int,
) -> NDArray[np.float64]:
    rng = np.random.default_rng(seed)
    out = np.empty(draws)
    for d in range(draws):
        per_seed = []
        for medium, full, count in zip(cost_medium, cost_full, counts):
            chosen = rng.choice(medium.size, size=count, replace=False)
            routed = medium.copy()
            routed[chosen] = full[chosen]
            per_seed.append(routed.mean())
        out[d] = np.mean(per_seed)
    return out


def matched_count_summary(draw_costs: NDArray[np.float64], candidate_cost: float) -> dict[str, float]:
    return {
        "expected_cost": float(draw_costs.mean()),
        "tail_fraction": (1 + int(np.sum(draw_costs <= candidate_cost))) / (draw_costs.size + 1),
    }


# threshold = [sign] ( number | "inf" ) (docs/release-format.md). [0-9], not \d: in a str pattern \d
# matches every script's digits, as float() accepts them (and white space, and "_").
THRESHOLD = re.compile(r"[+-]?(inf|([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?)")


def threshold_float64(text: str, argument: str = "threshold") -> float:
    """``float(text)`` for a string of the threshold grammar whose float32 value is finite, or
    ``inf``; anything else is refused with a ValueError naming ``argument``."""
    match = THRESHOLD.fullmatch(text)
    if match is None:
        raise ArgumentError(f"{argument}: {ascii(text)} is not a threshold (a decimal number or inf, optionally signed)")
    wide = float(text)
    with np.errstate(over="ignore"):
        narrow = np.float32(wide)
    if np.isinf(narrow) and match.group(1) != "inf":
        sign = "-" if wide < 0 else ""
        raise ArgumentError(f"{argument}: {ascii(text)} overflows float32 (write {sign}inf for an infinite threshold)")
    return wide


def parse_threshold(text: str, argument: str = "threshold") -> np.float32:
    """``np.float32(text)`` for a string of the threshold grammar (float64 first, then float32)."""
    return np.float32(threshold_float64(text, argument))


def replay_thresholds(scores: NDArray[np.float32], thresholds: str | Sequence[str]) -> NDArray[np.bool_]:
    if isinstance(thresholds, str):
        return scores > parse_threshold(thresholds, "thresholds")
    return scores > np.array([parse_threshold(t, f"thresholds[{i}]") for i, t in enumerate(thresholds)], dtype=np.float32)


def replay_divergence(scores: NDArray[np.float32], thresholds: str | Sequence[str]) -> dict[str, int]:
    if isinstance(thresholds, str):
        narrow = np.full(scores.size, parse_threshold(thresholds, "thresholds"), dtype=np.float32)
        wide = np.full(scores.size, threshold_float64(thresholds, "thresholds"), dtype=np.float64)
    else:
        narrow = np.array([parse_threshold(t, f"thresholds[{i}]") for i, t in enumerate(thresholds)], dtype=np.float32)
        wide = np.array([threshold_float64(t, f"thresholds[{i}]") for i, t in enumerate(thresholds)], dtype=np.float64)
    mask32 = scores > narrow
    mask64 = scores.astype(np.float64) > wide
    return {
        "rows": int(scores.size),
        "equalities": int(np.sum(scores == narrow)),
        "flips": int(np.sum(mask32 != mask64)),
        "escalations_float32": int(mask32.sum()),
        "escalations_float64": int(mask64.sum()),
    }


def select_threshold(
    scores: NDArray[np.float32], cost_escalated: NDArray[np.float64], cost_default: NDArray[np.float64], quantiles: int = 101
) -> tuple[int, list[np.float32], list[float]]:
    """Endpoints (+inf never escalates, -inf always does), then float32 quantiles; first minimum."""
    candidates = [np.float32(np.inf), np.float32(-np.inf)]
    candidates += [np.float32(q) for q in np.quantile(scores.astype(np.float64), np.linspace(0, 1, quantiles))]
    costs = [float(np.where(scores > t, cost_escalated, cost_default).mean()) for t in candidates]
    return int(np.argmin(costs)), candidates, costs


def mask_digest(mask: NDArray[np.bool_]) -> str:
    return hashlib.sha256(mask.astype(np.uint8).tobytes()).hexdigest()


def scheme_replicates(scheme: str, banks: Sequence[NDArray[np.float64]], reps: int, seed: int) -> NDArray[np.float64]:
    if scheme == "state-clustered":
        return clustered_replicates(banks[0], reps, seed)
    if scheme == "bank-stratified":
        return stratified_replicates(banks, reps, seed)
    if scheme == "crossed-seed-state":
        return crossed_replicates(banks, reps, seed)
    raise ArgumentError(f"scheme: unknown scheme {scheme!r}")


def break_even(
    scheme: str, regret: Sequence[NDArray[np.float64]], latency: Sequence[NDArray[np.float64]], reps: int, seed: int,
    interval: tuple[float, float] = (0.025, 0.975),
) -> dict[str, object]:
    """Replicate roots ``-ΔR_b / ΔL_b`` from the same seed (hence the same resampled states) for
    both differences; their percentile interval only when every ``ΔL_b > 0``."""
    r = scheme_replicates(scheme, regret, reps, seed)
    lat = scheme_replicates(scheme, latency, reps, seed)
    slower = lat > 0
    roots = np.full(reps, np.nan)
    roots[slower] = -r[slower] / lat[slower]
    bounds = None
    if slower.all():
        bounds = (float(np.quantile(roots, interval[0])), float(np.quantile(roots, interval[1])))
    return {"roots": roots, "defined": int(slower.sum()), "crossing": int(np.sum(slower & (r < 0))), "interval": bounds}
