"""Per-state seeds of a bank: what every environment's ``sample_state`` and ``candidates`` are
called with. Below banks and environments alike, so both (and a fidelity check) derive the same
state from the same bank seed."""

from __future__ import annotations

import numpy as np


def state_seed(bank_seed: int, shard: int, index: int) -> int:
    """The 64-bit seed of state ``index`` of ``shard``: NumPy SeedSequence with spawn key
    ``(shard, index)`` under the bank seed."""
    words = np.random.SeedSequence(bank_seed, spawn_key=(shard, index)).generate_state(2, np.uint32)
    return int(words[0]) | (int(words[1]) << 32)
