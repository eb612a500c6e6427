"""What a uniformly random candidate's regret is, per development bank, in the family's units:
the scale against which loss units are judged (README, "Loss units").

    python studies/random_regret.py RUN_DIR

Reads ``RUN_DIR/protocol.toml`` and the development shards under ``RUN_DIR/banks/`` (nothing
else, and writes nothing); the regret of a random candidate is the exact expectation over the
candidates of the true loss minus the oracle's, averaged over states and tasks.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from wmaudit.adapters import adapter
from wmaudit.banks import read_shard
from wmaudit.evaluation.bank_data import bank_names, column_matrix
from wmaudit.evaluation.quality import random_candidate_regret
from wmaudit.protocol import load_protocol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args()
    protocol = load_protocol(args.run_dir / "protocol.toml")
    family = adapter(protocol.environment, protocol.task_family).family
    print(f"{protocol.id}: {family.name}, {family.units}")
    for name, _ in bank_names(protocol):
        losses = []
        for shard in protocol.development_shards:
            _, table = read_shard(args.run_dir / "banks" / name, shard)
            base = column_matrix(table["base_state"])
            outcomes = column_matrix(table["outcomes"]).reshape(base.shape[0], protocol.candidates, -1)
            losses.append(family.losses(outcomes, base))  # (states, candidates, tasks)
        loss = np.concatenate(losses)
        random_regret = random_candidate_regret([loss])
        print(f"  {name:20s} {loss.shape[0]:6,d} states  random-candidate regret {random_regret:.5f}  mean loss {loss.mean():.5f}")


if __name__ == "__main__":
    main()
