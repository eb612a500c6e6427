"""The report's figures, drawn with :class:`matplotlib.figure.Figure` (no pyplot, no backend switch).

Each figure is written as PNG and SVG. Rendering happens inside a matplotlib style context that
starts from matplotlib's defaults and fixes the SVG hash salt, so the user's ``matplotlibrc``
does not change the output and the SVG ids are stable; sizes and dpi are fixed, and the SVG
carries no date. The same results therefore give the same bytes (for one matplotlib version).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.style
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.typing import RcKeyType

from wmaudit.report import wording as w
from wmaudit.results import Comparison, Results

DPI = 150
WIDTH = 7.5  # inches

RC: dict[RcKeyType, Any] = {
    "svg.hashsalt": "wmaudit-report/1",
    "svg.fonttype": "path",
    "font.family": "DejaVu Sans",
    "font.size": 8.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.unicode_minus": True,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
}

PRIMARY = "#1f4e79"
SECONDARY = "#8c8c8c"
BOUND = "#b22222"
CANDIDATE = "#c0392b"

# (stem, title, caption) in the order the report shows them
FIGURES: tuple[tuple[str, str, str], ...] = (
    ("forest", "Comparison forest plot",
     "Candidate − reference priced decision cost at the frozen primary price: points with 95% percentile-bootstrap "
     "intervals, the one-sided upper bound corrected for the family (red tick) and, where recorded, the crossed empirical "
     "sensitivity quantiles (dotted). Primary comparisons are dark and filled, secondary ones grey and open; "
     "negative values favour the candidate."),
    ("heterogeneity", "Per-state heterogeneity",
     "Distribution of the task- and checkpoint-averaged candidate − reference effect per state for each "
     "primary comparison (all comparisons when none is primary); the dashed line is zero, the solid one the mean "
     "state effect."),
    ("regret_latency", "Regret and latency per policy",
     "Mean decision regret against mean latency per decision unit. Dotted lines are iso-cost lines "
     "(regret + λ × latency constant) at the frozen primary price through each policy; the red dashed line is the "
     "realized-loss clairvoyant lower bound, which uses unavailable audit outcomes and zero router overhead."),
    ("price_sensitivity", "Compute-price sensitivity and break-even prices",
     "Candidate − reference differences with 95% intervals at each separately declared price with thresholds "
     "re-selected there (discrete points, not joined); dashed lines hold every threshold at its primary-price value, "
     "where the difference is exactly linear in λ, and a cross marks where that line reaches zero (the break-even "
     "price λ*; the bar along the bottom of the panel is the 95% interval of the replicate roots). Comparisons with the clairvoyant bound have their "
     "own panel; the grey column is the frozen primary price."),
    ("state_profile", "Per-state effect profile",
     "Empirical CDF of the task- and checkpoint-averaged candidate − reference effect per state for each "
     "primary comparison (step line), with a pointwise 95% bootstrap band at the deciles of the effects (red bars; "
     "states resampled under the primary scheme, each point separately, not a simultaneous band); the dashed "
     "line is zero, and the CDF's height there is the share of states on which the candidate is cheaper."),
)


def _new_figure(height: float, width: float = WIDTH) -> tuple[Figure, FigureCanvasAgg]:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    return fig, FigureCanvasAgg(fig)


def _empty(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _ordered_comparisons(results: Results) -> list[Comparison]:
    return w.primary_comparisons(results) + w.secondary_comparisons(results)


def forest(results: Results) -> Figure:
    comps = _ordered_comparisons(results)
    fig, _ = _new_figure(1.6 + 0.42 * max(len(comps), 1))
    ax = fig.add_subplot()
    if not comps:
        _empty(ax, "no comparisons recorded")
        return fig
    n = len(comps)
    any_crossed = False
    labels = []
    for i, c in enumerate(comps):
        y = float(n - 1 - i)
        color = PRIMARY if c.primary else SECONDARY
        ax.hlines(y, float(c.low), float(c.high), colors=color, linewidth=2.2)
        ax.plot([float(c.point)], [y], marker="o", markersize=6, color=color,
                markerfacecolor=color if c.primary else "white", markeredgewidth=1.4, linestyle="none")
        ax.plot([float(c.upper)], [y], marker="|", markersize=11, markeredgewidth=2.0, color=BOUND,
                linestyle="none")
        crossed = c.crossed
        if crossed:
            any_crossed = True
            ax.hlines(y - 0.25, float(crossed.low), float(crossed.high), colors=color, linewidth=1.0,
                      linestyles="dotted")
        labels.append(f"{w.comparison_label(results, c)}\n{c.name} ({'primary' if c.primary else 'secondary'})")
    ax.axvline(0.0, color="black", linewidth=0.8, linestyle="--")
    ax.set_yticks([float(n - 1 - i) for i in range(n)], labels)
    ax.set_ylim(-0.8, n - 0.4)
    ax.set_xlabel(f"candidate − reference priced decision cost at λ = {w.price(results.primary_price)} per ms\n"
                  f"(negative favours the candidate)")
    ax.set_title("Comparisons: point, 95% interval and one-sided upper bound")
    handles = [
        Line2D([], [], color=PRIMARY, marker="o", linewidth=2.2, label="primary: point and 95% interval"),
        Line2D([], [], color=SECONDARY, marker="o", markerfacecolor="white", linewidth=2.2,
               label="secondary: point and 95% interval"),
        Line2D([], [], color=BOUND, marker="|", markersize=10, markeredgewidth=2.0, linestyle="none",
               label="one-sided upper bound (Romano–Wolf stepdown)"
               if any(c.correction == "romano-wolf" for c in results.comparisons) else "one-sided Bonferroni upper bound"),
    ]
    if any_crossed:
        handles.append(Line2D([], [], color=SECONDARY, linestyle="dotted", linewidth=1.0,
                              label="crossed: empirical sensitivity quantiles"))
    ax.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.06), ncols=2, frameon=False)
    ax.grid(axis="x", linewidth=0.3, alpha=0.6)
    return fig


def heterogeneity(results: Results) -> Figure:
    comps = w.primary_comparisons(results) or list(results.comparisons)
    k = max(len(comps), 1)
    cols = 1 if k == 1 else 2
    rows = math.ceil(k / cols)
    fig, _ = _new_figure(0.4 + 2.8 * rows, WIDTH if cols == 2 else 5.0)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(k)]
    if not comps:
        _empty(axes[0], "no comparisons recorded")
        return fig
    for ax, c in zip(axes, comps):
        e = np.asarray(c.state_effects, dtype=np.float64)
        if e.size == 0:
            ax.set_title(f"{w.comparison_label(results, c)}\n{c.name}")
            _empty(ax, "no state effects recorded")
            continue
        mean = float(e.mean())
        ax.set_title(f"{w.comparison_label(results, c)}\n{c.name}\nmean {w.signed(mean)}; "
                     f"{w.pct(float(np.mean(e < 0)))} < 0 (n = {e.size})")
        span = float(e.max() - e.min())
        bins: int | list[float] = 40 if span > 1e-9 * max(1.0, abs(mean)) else [mean - 0.5, mean + 0.5]  # constant effects
        ax.hist(e, bins=bins, color=PRIMARY if c.primary else SECONDARY, alpha=0.85)
        ax.axvline(0.0, color="black", linewidth=0.8, linestyle="--")
        ax.axvline(mean, color=BOUND, linewidth=1.2)
        ax.set_xlabel("state effect (candidate − reference)")
        ax.set_ylabel("states")
    return fig


_MARKERS = {"fixed": "s", "sequential-router": "o", "input-router": "^", "random": "D", "bound": "*"}


def _place_labels(points: list[tuple[float, float]], texts: list[str], width_pt: float,
                  height_pt: float) -> list[tuple[float, float, str, str]]:
    """Greedy, deterministic label offsets (points) that avoid earlier labels and the markers.
    ``points`` are in points from the axes' lower left corner."""
    char_w, line_h = 7.0 * 0.56, 7.0 * 1.25
    options = [(6.0, 3.0, "left", "bottom"), (6.0, -3.0, "left", "top"), (-6.0, 3.0, "right", "bottom"),
               (-6.0, -3.0, "right", "top"), (6.0, 16.0, "left", "bottom"), (6.0, -16.0, "left", "top"),
               (-6.0, 16.0, "right", "bottom"), (-6.0, -16.0, "right", "top")]
    placed: list[tuple[float, float, float, float]] = []
    out: list[tuple[float, float, str, str]] = []
    for i, ((px, py), text) in enumerate(zip(points, texts)):
        lines = text.split("\n")
        bw, bh = max(len(line) for line in lines) * char_w, len(lines) * line_h
        choice = options[0]
        for dx, dy, ha, va in options:
            x0 = px + dx if ha == "left" else px + dx - bw
            y0 = py + dy if va == "bottom" else py + dy - bh
            box = (x0, y0, x0 + bw, y0 + bh)
            inside = 0.0 <= box[0] and box[2] <= width_pt and 0.0 <= box[1] and box[3] <= height_pt
            hits = any(not (box[2] < b[0] or b[2] < box[0] or box[3] < b[1] or b[3] < box[1]) for b in placed)
            covers = any(box[0] - 3 <= qx <= box[2] + 3 and box[1] - 3 <= qy <= box[3] + 3
                         for j, (qx, qy) in enumerate(points) if j != i)
            if inside and not hits and not covers:
                choice = (dx, dy, ha, va)
                break
        dx, dy, ha, va = choice
        x0 = px + dx if ha == "left" else px + dx - bw
        y0 = py + dy if va == "bottom" else py + dy - bh
        placed.append((x0, y0, x0 + bw, y0 + bh))
        out.append(choice)
    return out


def regret_latency(results: Results) -> Figure:
    fig, _ = _new_figure(5.0)
    ax = fig.add_subplot()
    policies = sorted(results.policies, key=lambda p: (float(p.latency_ms), float(p.regret), p.name))
    lam = float(results.primary_price)
    xs = [float(p.latency_ms) for p in policies]
    x_hi = max(xs) * 1.25 if max(xs) > 0 else 1.0
    grid = np.array([0.0, x_hi])
    cv = results.clairvoyant
    ys = [float(p.regret) for p in policies]
    if cv:
        ys += [float(cv.cost) - lam * x_hi, float(cv.cost)]
    lo, hi = min(ys), max(ys)
    pad = (hi - lo) * 0.12 if hi > lo else max(abs(hi), 1e-3) * 0.2
    y_lo, y_hi = lo - pad, hi + pad
    ax.set_xlim(0.0, x_hi)
    ax.set_ylim(y_lo, y_hi)
    for p in policies:
        if p.kind == "bound":
            continue
        ax.plot(grid, float(p.cost) - lam * grid, color=SECONDARY, linewidth=0.6, linestyle="dotted", zorder=1)
    if cv:
        ax.plot(grid, float(cv.cost) - lam * grid, color=BOUND, linewidth=1.2, linestyle="--", zorder=2,
                label=f"realized-loss clairvoyant lower bound (cost {w.num(cv.cost)}):\n"
                      f"unavailable audit outcomes, zero router overhead")
    ax.plot([], [], color=SECONDARY, linewidth=0.6, linestyle="dotted",
            label=f"iso-cost lines (regret + λ × latency)\nat λ = {w.price(lam)} per ms")
    # axes size in points, for the label placement (the constrained layout margins are approximate)
    width_pt, height_pt = (WIDTH - 1.1) * 72.0, (5.0 - 1.5) * 72.0
    marks = [((float(p.latency_ms) - 0.0) / x_hi * width_pt,
              (float(p.regret) - y_lo) / (y_hi - y_lo) * height_pt) for p in policies]
    texts = [f"{p.label}{' (candidate)' if p.name == results.candidate else ''}\ncost {w.num(p.cost)}"
             for p in policies]
    for p, text, (dx, dy, ha, va) in zip(policies, texts, _place_labels(marks, texts, width_pt, height_pt)):
        is_cand = p.name == results.candidate
        color = CANDIDATE if is_cand else (SECONDARY if p.kind == "bound" else PRIMARY)
        ax.plot([float(p.latency_ms)], [float(p.regret)], marker=_MARKERS[p.kind],
                markersize=9 if is_cand else 7, color=color, linestyle="none", zorder=3)
        ax.annotate(text, (float(p.latency_ms), float(p.regret)), xytext=(dx, dy), textcoords="offset points",
                    ha=ha, va=va, fontsize=7, color=CANDIDATE if is_cand else "black")
    for kind, marker in _MARKERS.items():
        if any(p.kind == kind for p in policies):
            ax.plot([], [], marker=marker, color=PRIMARY if kind != "bound" else SECONDARY, linestyle="none",
                    label=kind)
    ax.set_xlabel("mean latency per decision unit (ms)")
    ax.set_ylabel("mean decision regret (task-loss units)")
    ax.set_title("Regret and latency per policy (decision cost = regret + λ × latency)")
    fig.legend(loc="outside lower center", ncols=3, frameon=False)
    ax.grid(linewidth=0.3, alpha=0.6)
    return fig


def _is_bound(results: Results, name: str) -> bool:
    c = results.comparison(name)
    ref = results.policy(c.reference) if c is not None else None
    return ref is not None and ref.kind == "bound"


def _sensitivity_panel(ax: Axes, results: Results, names: list[str], offset0: int) -> None:
    """Re-selected points with intervals, the frozen-threshold line and its break-even price."""
    points = list(results.price_sensitivity)
    frozen = {float(pt.price): pt for pt in results.frozen_price_sensitivity or []}
    prices = sorted({float(pt.price) for pt in points} | set(frozen))
    span = (max(prices) - min(prices)) if len(prices) > 1 else 1.0
    dodge = span * 0.012
    cmap = matplotlib.colormaps["tab10"]
    lam = float(results.primary_price)
    ax.axvline(lam, color="#bbbbbb", linewidth=6, alpha=0.5, zorder=0)
    for j, name in enumerate(names):
        color = cmap((offset0 + j) % 10)
        shift = (j - (len(names) - 1) / 2) * dodge
        xs, ys, lo, hi = [], [], [], []
        for pt in points:
            d = pt.differences.get(name)
            if d is not None:
                xs.append(float(pt.price) + shift)
                ys.append(float(d.point))
                lo.append(max(float(d.point) - float(d.low), 0.0))
                hi.append(max(float(d.high) - float(d.point), 0.0))
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", markersize=4, capsize=2.5, color=color, linestyle="none", label=name)
        line = [(price, frozen[price].differences[name].point) for price in sorted(frozen)
                if name in frozen[price].differences]
        if line:
            ax.plot([x for x, _ in line], [y for _, y in line], color=color, linewidth=1.0, linestyle="--")
        c = results.comparison(name)
        b = c.break_even if c is not None else None
        if b and b.price is not None:
            ax.plot([float(b.price)], [0.0], marker="x", markersize=8, markeredgewidth=2.0, color=color,
                    linestyle="none", zorder=4)
            if b.low is not None and b.high is not None:  # the interval, in a strip along the bottom of the panel
                strip = 0.03 + 0.035 * j
                ax.hlines(strip, float(b.low), float(b.high), colors=color, linewidth=2.5, alpha=0.6,
                          transform=ax.get_xaxis_transform(), zorder=3)
                ax.plot([float(b.price)], [strip], marker="x", markersize=5, color=color, linestyle="none",
                        transform=ax.get_xaxis_transform(), zorder=4)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xlim(min(prices) - 3 * dodge * max(len(names), 1), max(prices) + 3 * dodge * max(len(names), 1))
    ax.set_ylabel("candidate − reference\ndecision cost")
    ax.grid(linewidth=0.3, alpha=0.6)


def price_sensitivity(results: Results) -> Figure:
    points = list(results.price_sensitivity)
    names = [c.name for c in results.comparisons if any(c.name in pt.differences for pt in points)]
    names += sorted({n for pt in points for n in pt.differences} - set(names))
    bounds = [n for n in names if _is_bound(results, n)]
    main = [n for n in names if n not in bounds]
    panels = [group for group in (main, bounds) if group]
    fig, _ = _new_figure(1.9 + 2.4 * max(len(panels), 1) + 0.16 * len(names))
    if not points or not panels:
        _empty(fig.add_subplot(), "no price-sensitivity points recorded")
        return fig
    axes = [fig.add_subplot(len(panels), 1, k + 1) for k in range(len(panels))]
    offset = 0
    for ax, group in zip(axes, panels):
        _sensitivity_panel(ax, results, group, offset)
        offset += len(group)
        ax.set_title("comparisons with the realized-loss clairvoyant bound" if group is bounds
                     else "comparisons of deployable policies", fontsize=8)
    axes[-1].set_xlabel(f"compute price λ per ms (grey: frozen primary price {w.price(results.primary_price)})")
    fig.suptitle("Compute-price sensitivity: declared points (thresholds re-selected) and the frozen-threshold lines",
                 fontsize=9)
    style = [Line2D([], [], color="black", marker="o", markersize=4, linestyle="none",
                    label="thresholds re-selected at each declared price (95% interval)"),
             Line2D([], [], color="black", linewidth=1.0, linestyle="--", label="thresholds fixed at the primary price"),
             Line2D([], [], color="black", marker="x", markeredgewidth=2.0, linestyle="none",
                    label="break-even price λ* of the fixed thresholds (bars at the bottom: 95% interval)")]
    handles = [h for ax in axes for h in ax.get_legend_handles_labels()[0]]
    fig.legend(handles=handles + style, loc="outside lower center", ncols=2, frameon=False, fontsize=6.5)
    return fig


def state_profile(results: Results) -> Figure:
    comps = w.primary_comparisons(results) or list(results.comparisons)
    profiles = {p.comparison: p for p in results.gain.profiles} if results.gain is not None else {}
    k = max(len(comps), 1)
    cols = 1 if k == 1 else 2
    rows = math.ceil(k / cols)
    fig, _ = _new_figure(0.4 + 2.6 * rows, WIDTH if cols == 2 else 5.0)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(k)]
    if not comps:
        _empty(axes[0], "no comparisons recorded")
        return fig
    for ax, c in zip(axes, comps):
        ax.set_title(f"{w.comparison_label(results, c)}\n{c.name}")
        e = np.sort(np.asarray(c.state_effects, dtype=np.float64))
        if e.size == 0:
            _empty(ax, "no state effects recorded")
            continue
        ax.step(e, np.arange(1, e.size + 1) / e.size, where="post", color=PRIMARY, linewidth=1.2,
                label="empirical CDF")
        p = profiles.get(c.name)
        if p is not None:
            x, cdf = np.asarray(p.x, dtype=float), np.asarray(p.cdf, dtype=float)
            low, high = np.asarray(p.low, dtype=float), np.asarray(p.high, dtype=float)
            ax.errorbar(x, cdf, yerr=[np.maximum(cdf - low, 0), np.maximum(high - cdf, 0)], fmt="o", markersize=2.5,
                        color=BOUND, ecolor=BOUND, elinewidth=1.2, capsize=2.5, label="pointwise 95% band (deciles)")
        ax.axvline(0.0, color="black", linewidth=0.8, linestyle="--")
        ax.set_ylim(0.0, 1.0)
        ax.set_xlabel("state effect (candidate − reference)")
        ax.set_ylabel("share of states ≤ x")
        ax.legend(loc="upper left", frameon=False)
        ax.grid(linewidth=0.3, alpha=0.6)
    return fig


_DRAW = {"forest": forest, "heterogeneity": heterogeneity, "regret_latency": regret_latency,
         "price_sensitivity": price_sensitivity, "state_profile": state_profile}


def render_figures(results: Results, fig_dir: Path) -> list[Path]:
    """Write ``<stem>.png`` and ``<stem>.svg`` for every entry of :data:`FIGURES` into
    ``fig_dir`` (created) and return the paths, PNG before SVG, in figure order."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with matplotlib.style.context("default"), matplotlib.rc_context(RC):
        for stem, _title, _caption in FIGURES:
            fig = _DRAW[stem](results)
            png, svg = fig_dir / f"{stem}.png", fig_dir / f"{stem}.svg"
            fig.savefig(png, format="png", dpi=DPI)
            fig.savefig(svg, format="svg", metadata={"Date": None})
            written += [png, svg]
    return written


__all__ = ["DPI", "FIGURES", "forest", "heterogeneity", "price_sensitivity", "regret_latency", "render_figures",
           "state_profile"]
