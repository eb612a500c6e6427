"""What every statistic of an audit is computed from: its design and its policies' columns.

A :class:`Design` is the rows of an audit in the canonical order — banks (in order), then
checkpoint pair, state and task — with both capacities' realized regrets and, per policy, what
prices it: the latency of its default and escalated paths per row, and for a threshold router
its float32 scores and the threshold strings per checkpoint pair at every price they were
selected at. Inference builds one from the sealed audit's rows and the latency ledger
(:func:`wmaudit.pipeline.audit_design.audit_design`); ``verify`` builds one from a release's
arrays (:func:`wmaudit.release.recompute.release_design`). Both then call the same functions
(:mod:`wmaudit.analysis.compute`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PolicyColumns:
    """One policy's per-row inputs. ``rule`` is how it picks a path per row (one of
    :data:`wmaudit.routing.policies.RULES`). ``thresholds[price]`` holds one threshold string per
    checkpoint pair (in design order) selected at ``price``; a ``matched`` policy follows the
    escalation rate of the threshold policy ``rate_of``."""

    name: str
    rule: str
    default_ms: F64
    escalated_ms: F64
    score: NDArray[np.float32] | None = None
    thresholds: Mapping[float, tuple[str, ...]] = field(default_factory=dict)
    rate_of: str | None = None


@dataclass(frozen=True, eq=False)
class Design:
    """An audit's rows, banks × checkpoint pairs × states × tasks in canonical order.
    ``checkpoints`` are the checkpoint pairs' labels (their seeds); ``profiles`` each task's
    weight profile; ``price`` the primary compute price (per ms)."""

    banks: tuple[tuple[str, int], ...]
    checkpoints: tuple[int, ...]
    tasks: int
    regret_medium: F64
    regret_full: F64
    policies: Mapping[str, PolicyColumns]
    price: float
    profiles: tuple[str, ...] | None = None

    @property
    def rows(self) -> int:
        return len(self.checkpoints) * self.states * self.tasks

    @property
    def states(self) -> int:
        return sum(n for _, n in self.banks)

    @cached_property
    def checkpoint_rows(self) -> list[NDArray[np.int64]]:
        """Each checkpoint pair's row positions, from the canonical order."""
        out: list[list[NDArray[np.int64]]] = [[] for _ in self.checkpoints]
        at, pairs = 0, len(self.checkpoints)
        for _, states in self.banks:
            block = states * self.tasks
            for r in range(pairs):
                out[r].append(np.arange(at + r * block, at + (r + 1) * block, dtype=np.int64))
            at += pairs * block
        return [np.concatenate(parts) for parts in out]

    @cached_property
    def checkpoint(self) -> NDArray[np.int64]:
        """Each row's checkpoint pair index (0 .. pairs - 1)."""
        out = np.empty(self.rows, dtype=np.int64)
        for r, rows in enumerate(self.checkpoint_rows):
            out[rows] = r
        return out

    def checkpoint_means(self, values: NDArray[np.float64] | NDArray[np.bool_]) -> list[float]:
        """The mean of ``values`` over each checkpoint pair's rows, in design order."""
        return [float(values[rows].mean()) for rows in self.checkpoint_rows]

    def take(self, rows: NDArray[np.int64], banks: tuple[tuple[str, int], ...]) -> Design:
        """The design of ``rows`` of this one (positions, in the canonical order of a design of
        ``banks`` with the same checkpoint pairs and tasks): a pseudo-audit drawn from a pool."""
        policies = {name: replace(p, default_ms=p.default_ms[rows], escalated_ms=p.escalated_ms[rows],
                                  score=None if p.score is None else p.score[rows])
                    for name, p in self.policies.items()}
        return Design(banks, self.checkpoints, self.tasks, self.regret_medium[rows], self.regret_full[rows], policies,
                      self.price, self.profiles)

    def bank_arrays(self, values: F64) -> list[F64]:
        """``values`` per row as one ``(checkpoints, states, tasks)`` array per bank (views)."""
        out, at, pairs = [], 0, len(self.checkpoints)
        for _, states in self.banks:
            size = pairs * states * self.tasks
            out.append(values[at:at + size].reshape(pairs, states, self.tasks))
            at += size
        return out


class Compared(Protocol):
    """What a comparison declares: its two policies and how it is bootstrapped."""

    @property
    def name(self) -> str: ...
    @property
    def candidate(self) -> str: ...
    @property
    def reference(self) -> str: ...
    @property
    def scheme(self) -> str: ...
    @property
    def seed(self) -> int: ...
    @property
    def reps(self) -> int: ...
    @property
    def interval(self) -> tuple[float, float]: ...
    @property
    def alpha(self) -> float: ...
    @property
    def family_size(self) -> int: ...
    @property
    def correction(self) -> str: ...
    @property
    def hypothesis_bound(self) -> float | None: ...


#: How a family's upper bounds are corrected: Bonferroni's ``1 − α/m`` (with ``m = 1`` also
#: no correction), or the Romano–Wolf stepdown over the family's joint replicates.
BONFERRONI, ROMANO_WOLF = "bonferroni", "romano-wolf"
CORRECTIONS = (BONFERRONI, ROMANO_WOLF)


@dataclass(frozen=True)
class ComparisonSpec:
    """A comparison: its two policies, how it is bootstrapped and how its upper bound is corrected
    (a release records the same fields)."""

    name: str
    candidate: str
    reference: str
    scheme: str
    seed: int
    reps: int = 20_000
    interval: tuple[float, float] = (0.025, 0.975)
    alpha: float = 0.05
    family_size: int = 1
    #: A Romano–Wolf member's upper bound is stepped down with the other members of its scheme,
    #: testing ``theta >= hypothesis_bound`` (None: never rejected, only bounded).
    correction: str = BONFERRONI
    hypothesis_bound: float | None = None


def profile_names(profiles: Sequence[str] | None) -> list[str]:
    """Task profiles in first-seen order (the order per-profile rows are recorded in)."""
    return list(dict.fromkeys(profiles or ()))


__all__ = ["BONFERRONI", "CORRECTIONS", "ROMANO_WOLF", "Compared", "ComparisonSpec", "Design", "PolicyColumns", "profile_names"]
