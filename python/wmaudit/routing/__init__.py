"""Routers and reference policies: interfaces, learned score routers, thresholds and costs."""
