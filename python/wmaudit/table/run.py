"""``wmaudit run`` for an audit of logged outcomes: develop → seal → audit → infer → report →
release, the same stages a simulator audit has, from the user's tables.

- **develop** reads the development table, splits each bank's states (the last
  ``validation_states`` in the order they first appear choose thresholds; the others fit the
  routers), fits every router declared with ``features`` (StandardScaler + MLP regressing
  Medium's minus Full's regret, per checkpoint pair), takes the user's scores for the others,
  and chooses every router's threshold per checkpoint pair and declared price on validation rows
  only. The development table is copied in, so the seal covers it.
- **seal** hashes all of it, the protocol, the code, and what the audit must be: its banks and
  states per bank, and the digest of the development table's states.
- **audit** reads the audit table once it is there (until then the run stops after the seal,
  saying so), refuses one whose states appear in the development table or whose size is not the
  sealed one, scores it with the frozen routers, and writes ``audit/rows.parquet``.
- **infer**, **report** and **release** are the simulator audit's, on the table's design.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from wmaudit._core import RNG_IDENTITY
from wmaudit._files import clear_staging_leftovers, sha256_file, write_bytes_atomically, write_text_atomically
from wmaudit.errors import ArgumentError
from wmaudit.pipeline import STAGES
from wmaudit.pipeline.log import Log
from wmaudit.pipeline.run import RunError, run_directory_lock
from wmaudit.pipeline.stages import StageDirectory, check_run_seal, developed_thresholds, sealed_thresholds, tree_hashes
from wmaudit.protocol import read_protocol_file
from wmaudit.routing import routers
from wmaudit.seal import SealError, Threshold, write_seal
from wmaudit.stats import select_threshold
from wmaudit.table.data import Table, TableError, read_table
from wmaudit.table.design import policy_paths
from wmaudit.table_protocol import TableProtocol, parse_any

DEVELOPMENT_COPY = "development.parquet"


def load_table_protocol(path: Path) -> TableProtocol:
    protocol = parse_any(read_protocol_file(path), path)
    if not isinstance(protocol, TableProtocol):
        raise ArgumentError(f"{path}: not a table audit (it declares no [data])")
    return protocol


class TableRun:
    """One table audit's run directory."""

    def __init__(self, protocol: TableProtocol, dir: Path, log: Log):
        self.protocol, self.dir, self.log = protocol, dir, log
        self.stages = StageDirectory(dir, log, self.check_seal)

    def thresholds(self) -> list[dict[str, Any]]:
        return developed_thresholds(self.dir)

    def sealed_thresholds(self) -> list[Threshold]:
        return sealed_thresholds(self.dir)

    def check_seal(self) -> Any:
        return check_run_seal(self.dir)

    # --- develop ---------------------------------------------------------------------------------

    def develop(self) -> None:
        p = self.protocol
        inputs = {"protocol_sha256": sha256_file(self.dir / "protocol.toml"), "development_sha256": sha256_file(p.development)}
        if (self.dir / "seal.json").exists():
            self.log("develop: sealed run; not redeveloped (the seal stage checks every frozen artifact)")
            return
        self.stages.stage("develop", inputs, self._build_development)

    def _build_development(self, staging: Path) -> None:
        p = self.protocol
        table = read_table(p.development, p)
        for name, states in table.banks:
            if states <= p.validation_states + p.planning_states:
                raise TableError(f"{p.development}: bank {name!r} has {states} development states; data.validation_states "
                                 f"= {p.validation_states} and data.planning_states = {p.planning_states} need more (some "
                                 "must fit the routers)")
        self.log(f"develop: {table.rows:,} development rows ({', '.join(f'{n}: {s} states' for n, s in table.banks)})")
        shutil.copyfile(p.development, staging / DEVELOPMENT_COPY)
        training, validation = (table.rows_of(part) for part in development_splits(p, table)[::2])
        checkpoint = _checkpoint_index(table)
        (staging / "routers").mkdir()
        artifacts = {DEVELOPMENT_COPY: sha256_file(staging / DEVELOPMENT_COPY)}
        scores: dict[tuple[str, int], np.ndarray] = {}
        groups = table.state_groups() if p.router_early_stopping == routers.STATES else None
        fits: list[dict[str, Any]] = []
        for router in p.routers:
            for r, seed in enumerate(p.checkpoint_seeds):
                train_rows, val_rows = training[checkpoint[training] == r], validation[checkpoint[validation] == r]
                if router.fitted:
                    features = np.column_stack([table.values[f] for f in router.features])
                    target = table.values["regret_medium"] - table.values["regret_full"]
                    fit = routers.fit_router_record(features[train_rows], target[train_rows], hidden=p.router_hidden,
                                                    seed=seed % 2**32, max_iter=p.router_max_iter,
                                                    early_stopping=p.router_early_stopping,
                                                    groups=None if groups is None else groups[train_rows])
                    name = f"routers/{router.name}-{seed}.json"
                    artifacts[name] = routers.save_router(fit.router, staging / name)
                    scores[(router.name, seed)] = routers.scores(fit.router, features[val_rows])
                    fits.append({"policy": router.name, "checkpoint": seed, **fit.to_dict()})
                    r2 = "" if fit.held_out_r2 is None else f", held-out {fit.mode} R² {fit.held_out_r2:.4f}"
                    self.log(f"develop: router {router.name} checkpoint {seed} fit on {train_rows.size:,} training rows × "
                             f"{features.shape[1]} features (early stopping {fit.mode}: epoch {fit.chosen_epoch} of "
                             f"{fit.epochs_run}{r2})")
                else:
                    scores[(router.name, seed)] = table.values[router.score or ""][val_rows].astype(np.float32)
        thresholds = self._thresholds(table, validation, checkpoint, scores)
        write_text_atomically(staging / "thresholds.json", json.dumps(thresholds, indent=2, sort_keys=True) + "\n")
        artifacts["thresholds.json"] = sha256_file(staging / "thresholds.json")
        record = {"format": "wmaudit-table-develop/1", "protocol": p.id,
                  "development": {"sha256": table.sha256, "rows": table.rows, "state_ids_sha256": table.state_ids_sha256(),
                                  "banks": [{"name": n, "states": s} for n, s in table.banks]},
                  "splits": {"validation_states": p.validation_states, "planning_states": p.planning_states},
                  "routers": [{"name": r.name, "kind": r.kind, "fitted": r.fitted} for r in p.routers],
                  "router_fits": fits,
                  "artifacts": artifacts}
        write_text_atomically(staging / "develop.json", json.dumps(record, indent=2, sort_keys=True) + "\n")

    def _thresholds(self, table: Table, validation: np.ndarray, checkpoint: np.ndarray,
                    scores: Mapping[tuple[str, int], np.ndarray]) -> list[dict[str, Any]]:
        """Every router's threshold per checkpoint pair and declared price, on validation rows only."""
        p = self.protocol
        frame = _latency_frame(p, table)
        out = []
        for router in p.routers:
            default_ms, escalated_ms = policy_paths(p, router.name, frame)
            for r, seed in enumerate(p.checkpoint_seeds):
                rows = validation[checkpoint[validation] == r]
                lm, lf = table.values["regret_medium"][rows], table.values["regret_full"][rows]
                for price in p.price_grid:
                    pick = select_threshold(scores[(router.name, seed)], lf + price * escalated_ms[rows],
                                            lm + price * default_ms[rows], quantiles=p.threshold_quantiles)
                    out.append({"policy": router.name, "checkpoint": seed, "price": price, "threshold": pick.threshold,
                                "validation_cost": pick.cost, "validation_escalations": pick.escalations, "rows": pick.rows})
        return out

    # --- seal ------------------------------------------------------------------------------------

    def seal(self) -> Any:
        seal_path = self.dir / "seal.json"
        if seal_path.exists():
            sealed = self.check_seal()
            self.log(f"seal: {seal_path} holds ({sealed.digest[:12]}…)")
            return sealed
        if (self.dir / "audit").exists():
            raise SealError(f"{self.dir}: audit outputs exist from before the seal; start a new run directory")
        p = self.protocol
        develop = self.dir / "develop"
        record = json.loads((develop / "develop.json").read_text())
        audit = {"source": "table", "banks": list(p.banks), "states_per_bank": p.audit_states,
                 "development_sha256": record["development"]["sha256"],
                 "development_state_ids_sha256": record["development"]["state_ids_sha256"]}
        bootstrap = {"scheme": p.scheme, "reps": p.reps, "seed": p.bootstrap_seed, "interval": list(p.interval),
                     "alpha": p.alpha, "correction": p.correction, "family_size": p.family_size,
                     "crossed_sensitivity": p.crossed_sensitivity, "matched_count_draws": p.matched_count_draws,
                     "rng": RNG_IDENTITY}
        from wmaudit.pipeline.plan import plan_seal_entry

        plan = plan_seal_entry(self.dir, {"protocol_sha256": sha256_file(self.dir / "protocol.toml"),
                                          "develop_sha256": sha256_file(develop / "develop.json")}, p.audit_states)
        sealed = write_seal(self.dir, protocol=self.dir / "protocol.toml",
                            artifacts={f"develop/{rel}": develop / rel for rel in tree_hashes(develop)},
                            thresholds=self.sealed_thresholds(), audit_seeds=audit, bootstrap=bootstrap, plan=plan)
        self.log(f"seal: wrote {seal_path} ({len(self.thresholds())} thresholds, sha256 {sealed.digest[:12]}…)")
        if plan is not None:
            self.log(f"seal: recorded the plan {plan['path']} (sha256 {plan['sha256'][:12]}…, audit N = "
                     f"{plan['states_per_bank']} states per bank)")
        return sealed

    # --- audit -----------------------------------------------------------------------------------

    def audit(self) -> Any:
        sealed = self.check_seal()
        p = self.protocol
        if not p.audit.is_file():
            self.log(f"audit: sealed; the audit table {p.audit} is not there yet — deliver it and rerun this command")
            return None
        inputs = {"seal_sha256": sealed.digest, "audit_sha256": sha256_file(p.audit)}
        if (self.dir / "audit").exists() and not self.stages.up_to_date("audit", inputs):
            raise SealError(f"{self.dir / 'audit'}: audit outputs exist that were not produced under this seal and table")
        self.stages.stage("audit", inputs, self._build_audit)
        return sealed

    def _build_audit(self, staging: Path) -> None:
        p = self.protocol
        table = read_table(p.audit, p)
        development = read_table(self.dir / "develop" / DEVELOPMENT_COPY, p)
        for (name, states), (_, before) in zip(table.banks, development.banks):
            if states != p.audit_states:
                raise TableError(f"{p.audit}: bank {name!r} has {states} states; the seal fixed {p.audit_states} "
                                 "(data.audit_states)")
            seen = set(development.states[name]) & set(table.states[name])
            if seen:
                example = sorted(seen, key=str)[0]
                raise TableError(f"{p.audit}: bank {name!r}: {len(seen)} of its states are development states (such as "
                                 f"{example!r}); an audit is of fresh states only")
        columns = scored_columns(p, table, self.dir / "develop")
        scored_frame(columns).write_parquet(staging / "rows.parquet")
        audit = {"banks": [{"name": n, "states": s} for n, s in table.banks], "rows": table.rows,
                 "audit_sha256": table.sha256, "state_ids_sha256": table.state_ids_sha256()}
        write_text_atomically(staging / "audit.json", json.dumps(audit, indent=2, sort_keys=True) + "\n")
        self.log(f"audit: {table.rows:,} audit rows of fresh states scored with the sealed routers")

    # --- infer, report, release --------------------------------------------------------------------

    def infer(self, sealed: Any) -> None:
        self.check_seal()
        audit_dir = self.dir / "audit"
        inputs = {"seal_sha256": sealed.digest, "rows_sha256": sha256_file(audit_dir / "rows.parquet"),
                  "audit_sha256": sha256_file(audit_dir / "audit.json")}

        def build(staging: Path) -> None:
            from wmaudit.pipeline.plan import sealed_plan
            from wmaudit.results import results_text
            from wmaudit.table.infer import infer_table

            results = infer_table(self.protocol, pl.read_parquet(audit_dir / "rows.parquet"),
                                  json.loads((audit_dir / "audit.json").read_text()), self.thresholds(),
                                  sha256_file(self.dir / "protocol.toml"), self.log)
            plan = sealed_plan(self.dir, sealed.record)
            if plan is not None:
                results["plan"] = plan
            write_text_atomically(staging / "results.json", results_text(results))

        self.stages.stage("infer", inputs, build)

    def report(self) -> None:
        results_path = self.dir / "infer" / "results.json"

        def build(staging: Path) -> None:
            from wmaudit.report import write_report

            write_report(json.loads(results_path.read_text()), staging)

        self.stages.stage("report", {"results_sha256": sha256_file(results_path)}, build)

    def release(self, sealed: Any) -> None:
        results_path = self.dir / "infer" / "results.json"
        inputs = {"results_sha256": sha256_file(results_path), "rows_sha256": sha256_file(self.dir / "audit" / "rows.parquet")}

        def build(staging: Path) -> None:
            from wmaudit.table.infer import write_table_release

            staging.rmdir()  # write_release creates its directory
            write_table_release(self.protocol, self.dir, staging, sealed.digest)

        self.stages.stage("release", inputs, build)


def development_splits(p: TableProtocol, table: Table) -> tuple[list[slice], list[slice], list[slice]]:
    """Per bank, the development states that fit the routers, those held out for planning, and
    the validation states that choose thresholds, in that order (the last ``validation_states``
    of each bank, and the ``planning_states`` before them)."""
    fit, plan, validation = [], [], []
    for _, n in table.banks:
        v, q = n - p.validation_states, n - p.validation_states - p.planning_states
        fit.append(slice(0, q))
        plan.append(slice(q, v))
        validation.append(slice(v, n))
    return fit, plan, validation


def scored_columns(p: TableProtocol, table: Table, develop: Path, rows: np.ndarray | None = None) -> dict[str, Any]:
    """The columns of ``audit/rows.parquet`` for ``table`` (or its ``rows``, in canonical order):
    layout, regrets, latencies and every router's float32 score from the frozen development
    under ``develop``."""
    take = np.arange(table.rows) if rows is None else rows
    n = take.size
    frame = _latency_frame(p, table)
    tasks = np.tile(np.arange(p.task_count), table.rows // p.task_count)
    columns: dict[str, Any] = {
        "bank": np.concatenate([np.full(s * len(p.checkpoint_seeds) * p.task_count, name, dtype=object)
                                for name, s in table.banks]).astype(str)[take],
        "checkpoint": _checkpoint_index(table)[take], "state": table.state_index()[take], "task": tasks[take],
        "profile": np.array(table.profiles, dtype=object)[tasks][take],
        "regret_medium": table.values["regret_medium"][take], "regret_full": table.values["regret_full"][take],
        "medium_ms": table.values["medium_ms"][take], "full_ms": table.values["full_ms"][take]}
    record = json.loads((develop / "develop.json").read_text())
    checkpoint = columns["checkpoint"]
    for router in p.routers:
        if isinstance(router.latency_ms, str):
            columns[f"router_ms.{router.name}"] = frame[f"router_ms.{router.name}"].to_numpy()[take]
        score = np.zeros(n, dtype=np.float32)
        for r, seed in enumerate(p.checkpoint_seeds):
            mine = checkpoint == r
            if router.fitted:
                name = f"routers/{router.name}-{seed}.json"
                model = routers.load_router(develop / name, record["artifacts"][name])
                features = np.column_stack([table.values[f][take] for f in router.features])
                score[mine] = routers.scores(model, features[mine])
            else:
                score[mine] = table.values[router.score or ""][take][mine].astype(np.float32)
        columns[f"score.{router.name}"] = score
    return columns


def scored_frame(columns: dict[str, Any]) -> pl.DataFrame:
    return pl.DataFrame(columns).with_columns(pl.col("checkpoint", "state", "task").cast(pl.Int64))


def _checkpoint_index(table: Table) -> np.ndarray:
    """Each row's checkpoint pair position (canonical order: banks, then pairs, then states)."""
    parts = []
    for _, states in table.banks:
        parts.append(np.repeat(np.arange(len(table.checkpoints)), states * table.tasks))
    return np.concatenate(parts).astype(np.int64)


def _latency_frame(p: TableProtocol, table: Table) -> pl.DataFrame:
    """The table's latencies as the columns :func:`wmaudit.table.design.policy_paths` reads."""
    columns = {"medium_ms": table.values["medium_ms"], "full_ms": table.values["full_ms"]}
    for router in p.routers:
        if isinstance(router.latency_ms, str):
            columns[f"router_ms.{router.name}"] = table.values[router.latency_ms]
    return pl.DataFrame(columns)


def prepare_table(protocol_path: Path, out: Path) -> TableProtocol:
    """Copy the protocol into the run directory; before the seal a changed protocol replaces the
    copy (what it changes is redone), after it a different text is refused."""
    protocol = load_table_protocol(protocol_path)
    copy = out / "protocol.toml"
    text = read_protocol_file(protocol_path)
    if copy.exists() and copy.read_bytes() != text:
        if (out / "seal.json").exists():
            raise RunError(f"{copy}: this sealed run directory belongs to a different protocol text; use a new --out")
    if not copy.exists() or copy.read_bytes() != text:
        write_bytes_atomically(copy, text)
    # the data paths stay relative to the protocol the user named, not to the copy
    return protocol


def run_table(protocol_path: str | os.PathLike[str], out: str | os.PathLike[str], *, until: str = "release",
              quiet: bool = False) -> Path:
    """Run a table audit's stages up to ``until``; returns the run directory."""
    if until not in STAGES:
        raise ArgumentError(f"until: must be one of {', '.join(STAGES)}")
    out_dir = Path(out)
    load_table_protocol(Path(protocol_path))  # validate before creating anything
    with run_directory_lock(out_dir):
        protocol = prepare_table(Path(protocol_path), out_dir)
        log = Log(out_dir / "run.log", quiet=quiet)
        for line in clear_staging_leftovers(out_dir):
            log(f"run: {line}")
        r = TableRun(protocol, out_dir, log)
        log(f"run: {protocol.summary()}")
        steps = STAGES[: STAGES.index(until) + 1]
        r.develop()
        if "seal" not in steps:
            return out_dir
        sealed = r.seal()
        if "audit" not in steps:
            return out_dir
        if r.audit() is None:
            return out_dir
        if "infer" in steps:
            r.infer(sealed)
        if "report" in steps:
            r.report()
        if "release" in steps:
            r.release(sealed)
    return out_dir


__all__ = ["TableRun", "load_table_protocol", "run_table"]
