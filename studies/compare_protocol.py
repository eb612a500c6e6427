"""Our run beside the protocol's published numbers: a Markdown table for the README.

    python studies/compare_protocol.py RUN_DIR

RUN_DIR is a finished ``wmaudit run`` of ``pusht-v106``, ``pusht-v107``, ``pybullet-v104e`` or
``pybullet-v104e-cpu`` (chosen by the protocol id in its results). The protocol's values are
quoted from ``paired-exact-reset-protocol.tex`` (line numbers in ``PUBLISHED``; collected in
``shared/notes/protocol-numbers.md``); ours are read from ``RUN_DIR/infer/results.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

# protocol id -> (policies: name -> (regret, latency ms, cost, escalation or None),
#                 comparisons: name -> (point, low, high), state-level Full-wins rate, tex lines)
PUBLISHED: dict[str, dict[str, Any]] = {
    "pusht-v106": {
        "policies": {"prediction-router": (0.02907, 0.651, 0.03037, 0.420), "fixed-medium": (0.03411, 0.281, 0.03468, None),
                     "fixed-full": (0.03222, 0.364, 0.03295, None), "clairvoyant": (0.02031, None, None, None)},
        "comparisons": {"prediction-vs-fixed-medium": (-0.004308, -0.004759, -0.003857),
                        "prediction-vs-fixed-full": (-0.002577, -0.003001, -0.002159),
                        "prediction-vs-task-only": (-0.002620, -0.003037, -0.002213),
                        "prediction-vs-medium-margin": (-0.003294, -0.0037, -0.0029),
                        "prediction-vs-matched-random": (-0.003591, -0.0039, -0.0033)},
        "full_wins_states": 0.549, "lines": "843–950, 768–777",
    },
    "pusht-v107": {
        "policies": {"prediction-router": (0.02849, 0.664, 0.02981, 0.472),
                     "current-state-actions-router": (0.03110, 0.630, 0.03236, 0.662)},
        "comparisons": {"prediction-vs-current-state-actions": (-0.002549, -0.002867, -0.002238)},
        "full_wins_states": None, "lines": "799–824",
    },
    "pybullet-v104e": {
        "policies": {"prediction-router": (0.02309, 1.320, 0.02573, 0.178), "fixed-medium": (0.02759, 0.909, 0.02941, None),
                     "fixed-full": (0.02727, 1.103, 0.02948, None)},
        "comparisons": {"prediction-vs-fixed-medium": (-0.003677, -0.003805, -0.003553),
                        "prediction-vs-fixed-full": (-0.003746, -0.003880, -0.003613),
                        "prediction-vs-medium-margin": (-0.002800, -0.002902, -0.002698),
                        "prediction-vs-matched-random": (-0.003668, -0.003773, -0.003565)},
        "full_wins_states": 0.481, "lines": "862–947, 768–777",
    },
}
PUBLISHED["pybullet-v104e-cpu"] = PUBLISHED["pybullet-v104e"]


def _num(x: float | None, digits: int = 5) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}%"


def _interval(point: float, low: float, high: float) -> str:
    return f"{point:+.6f} [{low:+.6f}, {high:+.6f}]"


def policy_rows(results: dict[str, Any], published: dict[str, Any]) -> list[str]:
    ours = {p["name"]: p for p in results["policies"]}
    lines = ["| policy | regret (protocol / ours) | latency ms | decision cost | escalation |", "|---|---|---|---|---|"]
    for name, p in ours.items():
        theirs = published["policies"].get(name, (None, None, None, None))
        lines.append(f"| {p['label']} | {_num(theirs[0])} / {_num(p['regret'])} | {_num(theirs[1], 3)} / {_num(p['latency_ms'], 3)} "
                     f"| {_num(theirs[2])} / {_num(p['cost'])} | {_pct(theirs[3])} / {_pct(p.get('escalation_rate'))} |")
    return lines


def comparison_rows(results: dict[str, Any], published: dict[str, Any]) -> list[str]:
    lines = ["| comparison (primary) | protocol: point [95% interval] | ours: point [95% interval] | ours: one-sided upper | ours: λ* per ms [95%] |",
             "|---|---|---|---|---|"]
    for c in results["comparisons"]:
        if not c["primary"]:
            continue
        theirs = published["comparisons"].get(c["name"])
        be = c.get("break_even") or {}
        lam = (f"{be['price']:.4f} [{be['low']:.4f}, {be['high']:.4f}]" if be.get("price") is not None
               else (be.get("status") or "–"))
        lines.append(f"| {c['name']} | {_interval(*theirs) if theirs else '–'} | {_interval(c['point'], c['low'], c['high'])} "
                     f"| {c['upper']:+.6f} | {lam} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args()
    results = json.loads((args.run_dir / "infer" / "results.json").read_text())
    ident = results["protocol"]["id"]
    if ident not in PUBLISHED:
        raise SystemExit(f"{args.run_dir}: protocol {ident!r} has no published numbers here (known: {', '.join(PUBLISHED)})")
    published = PUBLISHED[ident]
    print(f"{ident} at λ = {results['primary_price']} per ms: protocol (tex lines {published['lines']}) / ours\n")
    print("\n".join(policy_rows(results, published)) + "\n")
    print("\n".join(comparison_rows(results, published)) + "\n")
    state = (results.get("capacity") or {}).get("state_level")
    if state and published["full_wins_states"] is not None:
        print(f"Full cheaper per unique state (tasks and seeds averaged, decision cost): protocol "
              f"{_pct(published['full_wins_states'])}, ours {_pct(state['full_better_rate'])}")
    decision = results.get("decision") or {}
    print(f"Decision (required gates jointly): ours {decision.get('verdict', '–')}")


if __name__ == "__main__":
    main()
