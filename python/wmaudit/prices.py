"""Deprecated: the decision ledger lives in :mod:`wmaudit.routing.policies`, beside the policies
it prices. This module re-exports its names and will be removed in a later release."""

import warnings

from wmaudit.routing.policies import (
    PRICE_GRID,
    PRIMARY_PRICE,
    Latencies,
    clairvoyant_cost,
    fixed_cost,
    net_benefit,
    sequential_cost,
)

warnings.warn("wmaudit.prices is deprecated; import the ledger from wmaudit.routing.policies",
              DeprecationWarning, stacklevel=2)

__all__ = ["PRICE_GRID", "PRIMARY_PRICE", "Latencies", "clairvoyant_cost", "fixed_cost", "net_benefit", "sequential_cost"]
