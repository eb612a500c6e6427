"""What the candidate recovers (issue 21 items 3, 4): the projects' formulas bit for bit, intervals
under both schemes on a small synthetic design, ties counted half, and existing numbers unchanged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wmaudit.analysis.design import Design, PolicyColumns
from wmaudit.analysis.engines import CORE, ENGINES
from wmaudit.analysis.gain import AUDIT_GRID, VALIDATION_GRID, Gain, GainError, Resampling, aiq, routellm_metrics
from wmaudit.errors import WmauditError

# --- the reference formulas, written out from the projects' definitions --------------------------------


def routellm_reference(strong_percentage: np.ndarray, accuracy: np.ndarray, weak_accuracy: float,
                       strong_accuracy: float) -> tuple[float, list[float]]:
    """RouteLLM (Ong et al. 2024), routellm/evals/evaluate.py: the router's results sorted by
    ``strong_percentage``; ``AUC = trapz(accuracy, strong_percentage / 100)``; APGR is
    ``(AUC − weak_AUC) / (strong_AUC − weak_AUC)`` with the constant weak and strong accuracies
    integrated over the same percentages; CPT(pct) is ``np.interp(pct·(strong − weak) + weak,
    accuracy, strong_percentage)``. (``np.trapz`` is NumPy 2's ``np.trapezoid``.)"""
    order = np.argsort(strong_percentage, kind="stable")
    x, acc = strong_percentage[order], accuracy[order]
    area = np.trapezoid(acc, x / 100)
    weak = np.zeros([len(x)], dtype=float)
    weak.fill(weak_accuracy)
    weak_auc = np.trapezoid(weak, x / 100)
    strong = np.zeros([len(x)], dtype=float)
    strong.fill(strong_accuracy)
    strong_auc = np.trapezoid(strong, x / 100)
    cpt = [float(np.interp(pct * (strong_accuracy - weak_accuracy) + weak_accuracy, acc, x)) for pct in (0.5, 0.8)]
    return float((area - weak_auc) / (strong_auc - weak_auc)), cpt


def aiq_reference(cost: np.ndarray, performance: np.ndarray) -> float:
    """RouterBench (Hu et al. 2024), evaluation/AIQ.py, for points with distinct costs: the
    non-decreasing convex hull takes at every interior cost the highest of the point itself and
    every chord between two points on either side of it, keeps the two end points, drops every
    point lower than its predecessor, is extended flat to the largest cost on the hull (``calc_AIQ``'s
    ``max_x_value``, over the one router's hull), and AIQ is its trapezoid area divided by that cost."""
    order = np.argsort(cost)
    x, y = cost[order], performance[order]
    hull = [[x[0], y[0]]]
    for k in range(1, len(x) - 1):
        best = y[k]
        for i in range(k):
            for j in range(k + 1, len(x)):
                best = max(best, float(np.interp(x[k], [x[i], x[j]], [y[i], y[j]])))
        hull.append([x[k], best])
    if y[-1] >= hull[-1][1]:
        hull.append([x[-1], y[-1]])
    h = np.array(hull, dtype=float)
    h = np.delete(h, [i for i in range(1, len(h)) if h[i][1] < h[i - 1][1]], axis=0)
    top = h[:, 0].max()
    h = np.vstack((h, [top, h[-1, 1]]))
    return float(np.trapezoid(h[:, 1], h[:, 0]) / top)


def test_apgr_and_cpt_equal_routellm_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        k = int(rng.integers(3, 12))
        share = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, k)])
        quality = -(0.04 - 0.003 * share + rng.normal(0, 0.0005, share.size))
        weak, strong = -0.04, -0.037
        apgr, cpt = routellm_metrics(share, quality, weak, strong)
        ref_apgr, ref_cpt = routellm_reference(share * 100, quality, weak, strong)
        assert apgr == ref_apgr and cpt == ref_cpt
    # the random line has APGR 1/2 over [0, 1], as RouteLLM's random router does in expectation
    share = np.linspace(0, 1, 11)
    assert routellm_metrics(share, -((1 - share) * 0.04 + share * 0.037), -0.04, -0.037)[0] == pytest.approx(0.5, abs=1e-12)


def test_aiq_equals_routerbench_bit_for_bit() -> None:
    rng = np.random.default_rng(8)
    for _ in range(50):
        k = int(rng.integers(3, 10))
        cost = rng.uniform(0.3, 1.5, k)
        performance = -rng.uniform(0.03, 0.045, k)
        assert aiq(cost, performance) == aiq_reference(cost, performance)
    # a concave, increasing curve is its own hull: AIQ is the trapezoid area over the largest cost
    x, y = np.array([1.0, 2.0, 3.0]), np.array([0.0, 2.0, 3.0])
    assert aiq(x, y) == (1.0 + 2.5) / 3


# --- a small synthetic design ----------------------------------------------------------------------------


def design(banks: tuple[tuple[str, int], ...], seed: int = 0, ties: bool = False) -> Design:
    rng = np.random.default_rng(seed)
    pairs, tasks = 2, 3
    n = pairs * sum(s for _, s in banks) * tasks
    lm = rng.gamma(2.0, 0.02, n)
    lf = np.clip(lm - rng.normal(0.004, 0.01, n), 0, None)
    if ties:
        lf[: n // 3] = lm[: n // 3]
    score = (lm - lf + rng.normal(0, 0.01, n)).astype(np.float32)
    cm, cf, r = 0.3, 0.5, 0.05
    fixed = PolicyColumns("fixed-medium", "medium", np.full(n, cm), np.full(n, cf))
    thresholds = {0.0: ("0.0", "0.001"), 0.002: ("0.002", "0.003"), 0.01: ("0.01", "0.02")}
    router = PolicyColumns("prediction-router", "threshold", np.full(n, cm + r), np.full(n, cm + r + cf), score, thresholds)
    bound = PolicyColumns("clairvoyant", "cheaper", np.full(n, cm), np.full(n, cf))
    return Design(banks, (11, 12), tasks, lm, lf, {p.name: p for p in (fixed, router, bound)}, 0.002)


def priced(d: Design, name: str, mask: Any = None) -> np.ndarray:
    from wmaudit.routing.policies import price_rows

    p = d.policies[name]
    return price_rows(p.rule, d.regret_medium, d.regret_full, p.default_ms, p.escalated_ms, d.price, mask=mask).cost


def state_means(d: Design, values: np.ndarray) -> list[np.ndarray]:
    return [b.mean(axis=2).mean(axis=0) for b in d.bank_arrays(values)]


def literal_replicates(scheme: str, per_state: list[np.ndarray], reps: int, seed: int) -> np.ndarray:
    """The comparisons' resampling written out: one index vector per bank and replicate, in bank order."""
    rng = np.random.default_rng(seed)
    if scheme == "state-clustered":
        (v,) = per_state
        return v[rng.integers(0, v.size, size=(reps, v.size))].mean(axis=1)
    return np.array([np.mean([v[rng.integers(0, v.size, size=v.size)].mean() for v in per_state]) for _ in range(reps)])


SCHEMES = [("state-clustered", (("pusht", 40),)), ("bank-stratified", (("in", 25), ("out", 15)))]


@pytest.mark.parametrize("scheme,banks", SCHEMES)
def test_gap_recovered_interval_is_the_percentile_of_replicate_ratios(scheme: str, banks: Any) -> None:
    d = design(banks)
    r = Resampling(scheme, 400, 5, (0.025, 0.975))
    g = Gain(d, CORE, r)
    medium, full = priced(d, "fixed-medium"), d.regret_full + d.price * d.policies["fixed-medium"].escalated_ms
    router = d.policies["prediction-router"]
    mask = np.zeros(medium.size, dtype=bool)
    for rows, text in zip(d.checkpoint_rows, router.thresholds[0.002]):
        mask[rows] = router.score[rows] > np.float32(text)  # type: ignore[index]
    cand, clair = priced(d, "prediction-router", mask), priced(d, "clairvoyant")
    out = g.gap_recovered(cand, clair)
    num = literal_replicates(scheme, state_means(d, medium - cand), r.reps, r.seed)
    den = literal_replicates(scheme, state_means(d, medium - clair), r.reps, r.seed)
    ratio = num / den
    got = out["clairvoyant"]
    assert got["replicates_defined"] == r.reps
    assert got["low"] == pytest.approx(np.quantile(ratio, 0.025), rel=1e-12)
    assert got["high"] == pytest.approx(np.quantile(ratio, 0.975), rel=1e-12)
    point = np.mean([v.mean() for v in state_means(d, medium - cand)]) / np.mean([v.mean() for v in state_means(d, medium - clair)])
    assert got["point"] == pytest.approx(point, rel=1e-12)
    # the NumPy reference engine gives the same bits as the core
    assert Gain(d, ENGINES["reference"], r).gap_recovered(cand, clair) == out
    # a denominator that is not positive in some replicate: no interval, the count says how many were defined
    noise = np.random.default_rng(1).normal(0, 1e-3, medium.size)
    flat = Gain(d, CORE, r).gap_recovered(cand, medium - (noise - noise.mean() + 1e-7))["clairvoyant"]
    assert flat["low"] is None and flat["high"] is None and (flat["point"] is None) == (flat["denominator"] <= 0)
    assert 0 < flat["replicates_defined"] < r.reps


@pytest.mark.parametrize("scheme,banks", SCHEMES)
def test_probability_of_improvement_counts_ties_half(scheme: str, banks: Any) -> None:
    d = design(banks)
    r = Resampling(scheme, 300, 9, (0.025, 0.975))
    g = Gain(d, CORE, r)
    effects = [np.array([-1.0, 0.0, 0.0, 2.0] * (b.shape[1] // 4) + [-1.0] * (b.shape[1] % 4))
               for b in d.bank_arrays(d.regret_medium)]
    out = g.improvement(effects)
    wins = [(e < 0) + 0.5 * (e == 0) for e in effects]
    assert out["point"] == pytest.approx(np.mean([w.mean() for w in wins]), rel=1e-15)
    reps = literal_replicates(scheme, [w.astype(float) for w in wins], r.reps, r.seed)
    assert (out["low"], out["high"]) == pytest.approx((np.quantile(reps, 0.025), np.quantile(reps, 0.975)), rel=1e-12)
    assert out["tie_rate"] == pytest.approx(np.mean(np.concatenate(effects) == 0))
    # every state a tie: exactly one half, whatever the resample
    half = g.improvement([np.zeros_like(e) for e in effects])
    assert half["point"] == half["low"] == half["high"] == 0.5 and half["tie_rate"] == 1.0


@pytest.mark.parametrize("scheme,banks", SCHEMES)
def test_state_profile_band_brackets_the_cdf(scheme: str, banks: Any) -> None:
    d = design(banks)
    g = Gain(d, CORE, Resampling(scheme, 300, 3, (0.025, 0.975)))
    effects = state_means(d, d.regret_full - d.regret_medium)
    p = g.state_profile(effects)
    assert p["cdf"][-1] == 1.0 and all(lo <= c <= hi for lo, c, hi in zip(p["low"], p["cdf"], p["high"]))
    assert p["x"] == sorted(p["x"])


def _mask(d: Design) -> Any:
    def mask_of(p: PolicyColumns, texts: tuple[str, ...]) -> np.ndarray:
        out = np.zeros(p.score.shape, dtype=bool)  # type: ignore[union-attr]
        for rows, text in zip(d.checkpoint_rows, texts):
            out[rows] = CORE.replay(np.ascontiguousarray(p.score[rows]), text)  # type: ignore[index]
        return out
    return mask_of


@pytest.mark.parametrize("scheme,banks", SCHEMES)
def test_sweep_metrics_follow_the_formulas_on_the_replayed_curve(scheme: str, banks: Any) -> None:
    d = design(banks, seed=3)
    r = Resampling(scheme, 200, 4, (0.025, 0.975))
    g = Gain(d, CORE, r)
    s = g.sweep("prediction-router", _mask(d), VALIDATION_GRID)
    assert [p["label"] for p in s["points"]] == ["never", "always", "price 0", "price 0.002", "price 0.01"]
    share = np.array([p["escalation_rate"] for p in s["points"]])
    cost = np.array([p["cost"] for p in s["points"]])
    apgr, cpt = routellm_reference(share * 100, -cost, -s["weak_cost"], -s["strong_cost"])
    assert s["apgr"]["point"] == apgr and [s["cpt50"]["point"], s["cpt80"]["point"]] == [c / 100 for c in cpt]
    assert s["aiq"]["point"] == aiq(np.array([p["latency_ms"] for p in s["points"]]),
                                    -np.array([p["regret"] for p in s["points"]]))
    assert s["aiq"]["low"] <= s["aiq"]["point"] <= s["aiq"]["high"]  # five settings: the hull per replicate is cheap
    if s["replicates_defined"] == r.reps:
        assert s["apgr"]["low"] <= s["apgr"]["high"]
    # audit-score quantiles: the endpoints and the float32 quantiles of the audit scores, points only
    a = g.sweep("prediction-router", _mask(d), AUDIT_GRID, 21, intervals=False)
    assert a["grid_points"] == len(g.grid_points("prediction-router", AUDIT_GRID, 21)) and a["points"] == []
    assert a["apgr"]["low"] is None and a["replicates_defined"] is None
    with pytest.raises(GainError):
        g.grid_points("prediction-router", "test-set", 21)


def test_gain_needs_fixed_medium_and_says_so() -> None:
    d = design((("pusht", 8),))
    bare = Design(d.banks, d.checkpoints, d.tasks, d.regret_medium, d.regret_full,
                  {k: v for k, v in d.policies.items() if k != "fixed-medium"}, d.price)
    g = Gain(bare, CORE, Resampling("state-clustered", 10, 1, (0.025, 0.975)))
    with pytest.raises(WmauditError, match="fixed-medium"):
        g.gap_recovered(d.regret_medium, d.regret_full)
    assert g.improvement([np.array([-1.0, 1.0, 0.0, -2.0, 3.0, 1.0, 1.0, -1.0])])["point"] == 0.4375


# --- in a run: existing numbers unchanged ---------------------------------------------------------------


def test_existing_numbers_are_unchanged_by_the_gain_record(frozen_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import polars as pl

    from wmaudit._files import sha256_file
    from wmaudit.pipeline import infer as stage
    from wmaudit.protocol import load_protocol

    run = frozen_run
    protocol = load_protocol(run / "protocol.toml")
    args = (protocol, pl.read_parquet(run / "audit" / "rows.parquet"), json.loads((run / "audit" / "audit.json").read_text()),
            json.loads((run / "develop" / "develop.json").read_text()),
            json.loads((run / "develop" / "thresholds.json").read_text()), sha256_file(run / "protocol.toml"), lambda _: None)
    with_gain = stage.infer(*args)
    monkeypatch.setattr(stage, "gain_record", lambda protocol, analysis, grid=None: None)
    without = stage.infer(*args)
    assert with_gain["gain"] is not None and without["gain"] is None
    assert {k: v for k, v in with_gain.items() if k != "gain"} == {k: v for k, v in without.items() if k != "gain"}
    recorded = json.loads((run / "infer" / "results.json").read_text())
    assert recorded["gain"] == json.loads(json.dumps(with_gain["gain"]))


def test_gain_frames_of_a_run(frozen_run: Path) -> None:
    import polars as pl

    import wmaudit

    frames = wmaudit.load_results(frozen_run)
    g = frames.results.gain
    assert g is not None
    gap = frames.gain.filter(pl.col("statistic") == "gap_recovered").row(0, named=True)
    assert (gap["point"], gap["low"], gap["high"]) == (g.gap_recovered.point, g.gap_recovered.low, g.gap_recovered.high)
    improvement = frames.gain.filter(pl.col("statistic") == "improvement")
    assert improvement["comparison"].to_list() == [i.comparison for i in g.improvement]
    assert frames.state_profiles.height == sum(len(p.x) for p in g.profiles)
    assert frames.sweep.height == (len(g.sweep.points) if g.sweep is not None else 0)


# --- the release: verify recomputes the gap shares and probabilities of improvement ----------------------


def _edited_release(frozen_run: Path, tmp_path: Path, change: Any) -> Path:
    import hashlib
    import shutil

    release = tmp_path / "release"
    shutil.copytree(frozen_run / "release", release)
    manifest = release / "manifest.json"
    data = json.loads(manifest.read_text())
    change(data)
    manifest.write_text(json.dumps(data, indent=2) + "\n")
    sums = release / "SHA256SUMS"
    lines = [line for line in sums.read_text().splitlines() if not line.endswith("  manifest.json")]
    lines.append(f"{hashlib.sha256(manifest.read_bytes()).hexdigest()}  manifest.json")
    sums.write_text("\n".join(lines) + "\n")
    return manifest


def test_verify_recomputes_the_gain_with_its_work_counted(frozen_run: Path, verify_counting: Any) -> None:
    from wmaudit.release import load_manifest, work

    manifest = frozen_run / "release" / "manifest.json"
    m = load_manifest(manifest)
    assert m.gain is not None and m.gain.improvement
    results = json.loads((frozen_run / "infer" / "results.json").read_text())["gain"]
    assert m.gain.gap_recovered["point"] == results["gap_recovered"]["point"]
    assert [r["point"] for r in m.gain.improvement] == [r["point"] for r in results["improvement"]]
    released = [{"comparison": c.comparison, **{k: list(c[k]) for k in ("levels", "x", "cdf", "low", "high")}}
                for c in m.gain.profiles]
    assert released == results["profiles"]  # the release's state profiles are the results'
    jobs = [j for j in work.schedule(m) if type(j).__name__ in ("GainShares", "Improvement", "StateProfile")]
    assert len(jobs) == 1 + len(m.gain.improvement) + len(m.gain.profiles)
    points = sum(len(c.levels) for c in m.gain.profiles)
    for engine in ("core", "reference"):
        report = verify_counting(manifest, engine)
        gain_checks = [c for c in report.checks if c.name.startswith("gain ") and not c.name.startswith("gain sweep ")]
        assert report.ok and len(gain_checks) == 12 + 4 * len(m.gain.improvement) + 4 * points


def test_the_release_carries_the_sweeps_of_the_results_and_verify_recomputes_them(frozen_run: Path) -> None:
    import wmaudit
    from wmaudit.release import load_manifest

    m = load_manifest(frozen_run / "release" / "manifest.json")
    results = json.loads((frozen_run / "infer" / "results.json").read_text())["gain"]
    assert m.gain is not None and [s.grid for s in m.gain.sweeps] == [results["sweep"]["grid"], results["optimism"]["grid"]]
    for sweep, recorded in zip(m.gain.sweeps, (results["sweep"], results["optimism"])):
        assert len(sweep.settings) == recorded["grid_points"] and sweep.intervals == bool(recorded["points"])
        assert [s.label for s in sweep.settings][:2] == ["never", "always"]
        for key in ("apgr", "cpt50", "cpt80", "aiq"):
            assert dict(sweep[key]) == recorded[key]  # the release's sweep is the results', bit for bit
        assert [dict(p) for p in sweep.points] == recorded["points"]
        assert (sweep.weak_cost, sweep.strong_cost, sweep.random_apgr) == (recorded["weak_cost"], recorded["strong_cost"],
                                                                           recorded["random_apgr"])
    assert m.gain.sweeps[1].quantiles == 101 and m.gain.sweeps[0].quantiles is None
    report = wmaudit.verify(frozen_run / "release" / "manifest.json")
    checks = {c.name: c for c in report.checks if c.name.startswith("gain sweep ")}
    assert report.ok and "gain sweep audit-score-quantiles settings" in checks
    assert "gain sweep validation-selected settings" in checks  # its thresholds are the policy's, price by price
    assert "gain sweep validation-selected always cost" in checks


def _first_threshold_setting(d: dict[str, Any]) -> dict[str, Any]:
    return d["gain"]["sweeps"][1]["settings"][2]


@pytest.mark.parametrize("edit,check", [
    (lambda d: d["gain"]["sweeps"][0]["apgr"].__setitem__("point", 0.25), "gain sweep validation-selected apgr point"),
    (lambda d: d["gain"]["sweeps"][0]["points"][1].__setitem__("cost", 1.0), "gain sweep validation-selected always cost"),
    (lambda d: d["gain"]["sweeps"][1]["aiq"].__setitem__("point", 0.0), "gain sweep audit-score-quantiles aiq point"),
    (lambda d: _first_threshold_setting(d).__setitem__("thresholds", ["1e9"] * len(_first_threshold_setting(d)["thresholds"])),
     "gain sweep audit-score-quantiles settings"),
])
def test_verify_catches_an_edited_sweep(frozen_run: Path, tmp_path: Path, edit: Any, check: str) -> None:
    import wmaudit

    report = wmaudit.verify(_edited_release(frozen_run, tmp_path, edit))
    failed = [c.name for c in report.checks if not c.ok]
    assert failed and all(name.startswith("gain sweep ") for name in failed) and check in failed


@pytest.mark.parametrize("edit,message", [
    (lambda d: d["gain"]["sweeps"][0]["settings"][0].__setitem__("thresholds", ["inf"] * 9),
     r"gain.sweeps\[0\].settings\[0\].thresholds: lists 9 thresholds"),
    (lambda d: d["gain"]["sweeps"][0]["settings"][1].__setitem__("thresholds", d["gain"]["sweeps"][0]["settings"][0]["thresholds"]),
     r"gain.sweeps\[0\].settings\[1\]: repeats"),
    (lambda d: d["gain"]["sweeps"][0]["settings"][0].__setitem__("thresholds", ["0x1p3"] * 3), "is not a threshold"),
    (lambda d: d["gain"]["sweeps"][0]["points"].pop(), r"gain.sweeps\[0\].points: must list one point per setting"),
    (lambda d: d["gain"]["sweeps"][1].pop("quantiles"), "quantiles"),
    (lambda d: d["gain"].__setitem__("candidate", "fixed-full"), "not a threshold policy"),
    (lambda d: d["gain"]["sweeps"][0].__setitem__("grid", "audit-scores"), "grid"),
])
def test_a_malformed_sweep_is_refused_in_one_line(frozen_run: Path, tmp_path: Path, edit: Any, message: str) -> None:
    import wmaudit
    from wmaudit.release import ManifestError

    with pytest.raises(ManifestError, match=message) as err:
        wmaudit.verify(_edited_release(frozen_run, tmp_path, edit))
    assert "\n" not in str(err.value)


def test_a_sweep_too_big_for_the_budget_is_refused_and_never_written(frozen_run: Path, tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    import wmaudit
    from wmaudit.release import ManifestError, load_manifest, work
    from wmaudit.release import write as writer

    def many(d: dict[str, Any]) -> None:  # 1,000 distinct settings: RouterBench's hull alone is C(1000, 3) chords
        sweep = d["gain"]["sweeps"][1]
        pairs = len(sweep["settings"][0]["thresholds"])
        sweep["settings"] = sweep["settings"][:2] + [{"label": f"quantile {k}", "thresholds": [repr(k / 1000)] * pairs}
                                                     for k in range(998)]
    with pytest.raises(ManifestError, match="units of work"):
        wmaudit.verify(_edited_release(frozen_run, tmp_path, many))
    # the writer leaves out what verify would refuse: first the intervals, then the sweeps
    m = load_manifest(frozen_run / "release" / "manifest.json")
    assert m.gain is not None and m.gain.sweeps[0].intervals
    points_only = m.replace(gain=m.gain.replace(sweeps=tuple(s.replace(intervals=False) for s in m.gain.sweeps)))
    without = m.replace(gain=m.gain.replace(sweeps=()))
    assert work.work_units(without) < work.work_units(points_only) < work.work_units(m)
    monkeypatch.setattr(work, "MAX_WORK_UNITS", work.work_units(points_only))
    kept = writer._sweeps_within_budget(m)
    assert kept.gain is not None and [s.intervals for s in kept.gain.sweeps] == [False, False]
    monkeypatch.setattr(work, "MAX_WORK_UNITS", work.work_units(points_only) - 1)
    dropped = writer._sweeps_within_budget(m)
    assert dropped.gain is not None and dropped.gain.sweeps == ()


@pytest.mark.parametrize("edit,check", [
    (lambda d: d["gain"]["gap_recovered"].__setitem__("point", d["gain"]["gap_recovered"]["point"] + 1e-12),
     "gain gap_recovered point"),
    (lambda d: d["gain"]["improvement"][0].__setitem__("low", 0.0), "low"),
    (lambda d: d["gain"]["full_gap_recovered"].__setitem__("replicates_defined", 1), "gain full_gap_recovered replicates_defined"),
    (lambda d: d["gain"]["profiles"][0]["high"].__setitem__(3, 0.0), "gain profile prediction-vs-fixed-medium high at 0.3"),
])
def test_verify_catches_an_edited_gain_value(frozen_run: Path, tmp_path: Path, edit: Any, check: str) -> None:
    import wmaudit

    report = wmaudit.verify(_edited_release(frozen_run, tmp_path, edit))
    failed = [c.name for c in report.checks if not c.ok]
    assert failed and all(name.startswith("gain ") for name in failed) and any(check in name for name in failed)


def test_a_gain_naming_an_unlisted_policy_is_refused(frozen_run: Path, tmp_path: Path) -> None:
    import wmaudit
    from wmaudit.release import ManifestError

    manifest = _edited_release(frozen_run, tmp_path, lambda d: d["gain"].__setitem__("clairvoyant", "oracle"))
    with pytest.raises(ManifestError, match="gain.clairvoyant"):
        wmaudit.verify(manifest)


# --- the report -------------------------------------------------------------------------------------------


def test_report_opens_with_the_summary_and_shows_the_gain(frozen_run: Path, tmp_path: Path) -> None:
    from wmaudit.report import write_report
    from wmaudit.results import read_results

    results = read_results(frozen_run / "infer" / "results.json")
    write_report(results, tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    sections = [line for line in text.splitlines() if line.startswith("## ")]
    assert sections[:2] == ["## Summary", "## Design"]
    summary = text.split("## Summary", 1)[1].split("## Design", 1)[0].strip().splitlines()
    prefixes = ["- Decision:", "- Primary effect, ", "- Break-even price λ*:", "- Gap recovered:", "- Power:"]
    assert len(summary) == 5 and all(line.startswith(p) for line, p in zip(summary, prefixes))
    assert "Power: not planned" in summary[4]
    g = results.gain
    assert g is not None and g.gap_recovered.point is not None
    assert f"{100 * g.gap_recovered.point:.1f}%" in summary[3]
    assert "## Gain recovered and paired probability of improvement" in text
    for i in g.improvement:
        assert f"| {i.comparison} |" in text
    assert (tmp_path / "report" / "figures" / "state_profile.png").is_file()
    assert "figures/state_profile.png" in text


def test_a_recorded_validation_grid_is_the_sweep(frozen_run: Path) -> None:
    """Development records the whole validation grid (``develop.json`` ``threshold_grid``); the
    sweep then replays every candidate of it, setting ``k`` the ``k``-th candidate of every pair."""
    import polars as pl

    from wmaudit._files import sha256_file
    from wmaudit.pipeline.infer import infer, validation_grid
    from wmaudit.protocol import load_protocol

    run = frozen_run
    protocol = load_protocol(run / "protocol.toml")
    develop = json.loads((run / "develop" / "develop.json").read_text())
    thresholds = json.loads((run / "develop" / "thresholds.json").read_text())
    assert "threshold_grid" not in develop  # the frozen run predates it: its sweep is the per-price winners
    seeds = protocol.checkpoint_seeds
    candidate = protocol.router_candidate
    per_seed = {s: ["inf", "-inf"] + [t["threshold"] for t in thresholds if t["policy"] == candidate and t["checkpoint"] == s]
                for s in seeds}
    develop["threshold_grid"] = [{"policy": candidate, "checkpoint": s, "candidates": per_seed[s]} for s in seeds]
    grid = validation_grid(develop, seeds)
    assert grid is not None and grid[candidate][2] == tuple(per_seed[s][2] for s in seeds)
    results = infer(protocol, pl.read_parquet(run / "audit" / "rows.parquet"), json.loads((run / "audit" / "audit.json").read_text()),
                    develop, thresholds, sha256_file(run / "protocol.toml"), lambda _: None)
    sweep = results["gain"]["sweep"]
    assert sweep["grid"] == "validation-candidates"
    distinct = list(dict.fromkeys(grid[candidate]))
    assert sweep["grid_points"] == len(distinct) and [p["label"] for p in sweep["points"]][:2] == ["never", "always"]
    assert all(p["label"].startswith("candidate ") for p in sweep["points"][2:])
    before = json.loads((run / "infer" / "results.json").read_text())
    assert before["gain"]["sweep"]["grid"] == "validation-selected"
    assert {k: v for k, v in results.items() if k != "gain"} == {k: v for k, v in before.items() if k != "gain"}
