"""Inference and release of a table audit: the simulator audit's, on the table's design.

The results have the ``wmaudit-results/1`` form every audit's have; what a table cannot know is
left out or null — no frozen models are described (they are the user's), no model quality on
audit states (no candidate-complete bank), no latency measurement settings (the latencies are
the rows' own) and no p90 sensitivity.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import polars as pl

from wmaudit.pipeline.audit_design import threshold_keys
from wmaudit.pipeline.infer import Context, compared, results, serialization_audit
from wmaudit.pipeline.publish import write_design_release
from wmaudit.table.design import latency_totals, table_design
from wmaudit.table_protocol import TableProtocol

def table_policies(protocol: TableProtocol) -> list[str]:
    """The policies the release carries: those a comparison names, in table order."""
    return compared(protocol, protocol.policy_names)


def infer_table(protocol: TableProtocol, rows: pl.DataFrame, audit_record: Mapping[str, Any],
                thresholds: Sequence[Mapping[str, Any]], protocol_sha256: str, log: Any) -> dict[str, Any]:
    """The results of a table audit from its sealed audit rows and thresholds."""
    design = table_design(protocol, rows, audit_record, threshold_keys(thresholds))
    context = Context(
        protocol={"id": protocol.id, "description": protocol.description, "environment": protocol.environment,
                  "backend": protocol.backend, "sha256": protocol_sha256, "task_family": protocol.task_family,
                  "units": protocol.units},
        latency=latency_totals(protocol, design), latency_check=None, models=[], model_quality=None,
        serialization_audit=serialization_audit(protocol, rows, design, thresholds),
        labels={name: protocol.label(name) for name in protocol.policy_names},
        kinds={name: protocol.kind(name) for name in protocol.policy_names})
    return results(protocol, design, context, table_policies(protocol), log)


def write_table_release(protocol: TableProtocol, run_dir: Path, out: Path, seal_sha256: str) -> Path:
    """The release of a table audit's run directory (what ``wmaudit verify`` re-audits)."""
    rows = pl.read_parquet(run_dir / "audit" / "rows.parquet")
    thresholds = threshold_keys(json.loads((run_dir / "develop" / "thresholds.json").read_text()))
    design = table_design(protocol, rows, json.loads((run_dir / "audit" / "audit.json").read_text()), thresholds)
    return write_design_release(protocol, design, table_policies(protocol), run_dir, out, seal_sha256)


__all__ = ["infer_table", "table_policies", "write_table_release"]
