"""Task families: a task maps a physical consequence (true or predicted) to a scalar loss.

Decisions take the first candidate with the minimum loss (NumPy's ``argmin`` convention) and
regret is ``loss(Y(A)) − min_a loss(Y(a))``, all vectorized over (states, candidates, tasks).
"""

from wmaudit.tasks.family import TaskFamily, decisions, regret

__all__ = ["TaskFamily", "decisions", "regret"]
