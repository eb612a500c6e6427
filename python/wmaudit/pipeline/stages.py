"""A run directory's stages: each built in a staging directory and renamed into place, recorded
with the hashes of what it read and wrote, and skipped on a rerun while both still hold.

``DIR/<stage>/`` is a stage's output and ``DIR/stages/<stage>.json`` its record (its inputs and
the SHA-256 of every file it wrote). A stage that finishes under a seal is checked against the
seal again before its record is written, so a stage whose inputs moved while it ran is never
"up to date".
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from wmaudit._files import sha256_file, staged_directory, write_text_atomically
from wmaudit.seal import Threshold, check_seal


def tree_hashes(root: Path) -> dict[str, str]:
    """Every file below ``root`` by relative path, with its SHA-256."""
    return {p.relative_to(root).as_posix(): sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()}


def developed_thresholds(run_dir: Path) -> list[dict[str, Any]]:
    """The thresholds a run's development chose (``develop/thresholds.json``)."""
    return json.loads((run_dir / "develop" / "thresholds.json").read_text())  # type: ignore[no-any-return]


def sealed_thresholds(run_dir: Path) -> list[Threshold]:
    """The development's thresholds as the seal records them."""
    return [Threshold(t["policy"], int(t["checkpoint"]), float(t["price"]), t["threshold"])
            for t in developed_thresholds(run_dir)]


def check_run_seal(run_dir: Path) -> Any:
    """The run directory's seal, re-checked against every artifact and the development's thresholds."""
    return check_seal(run_dir / "seal.json", thresholds=sealed_thresholds(run_dir))


class StageDirectory:
    """The stages of the run directory ``dir``; ``check_seal`` re-checks the seal (called after
    a stage moves into place once ``seal.json`` exists); ``log`` takes one line per step."""

    def __init__(self, dir: Path, log: Callable[[str], None], check_seal: Callable[[], Any]):
        self.dir, self.log, self.check_seal = dir, log, check_seal

    def record_path(self, stage: str) -> Path:
        return self.dir / "stages" / f"{stage}.json"

    def up_to_date(self, stage: str, inputs: dict[str, Any]) -> bool:
        path = self.record_path(stage)
        if not path.is_file():
            return False
        try:
            record = json.loads(path.read_text())
        except ValueError:
            return False
        target = self.dir / stage
        return record.get("inputs") == inputs and target.is_dir() and tree_hashes(target) == record.get("outputs")

    def stage(self, stage: str, inputs: dict[str, Any], build: Callable[[Path], None]) -> Path:
        """Build ``DIR/<stage>`` with ``build(staging)`` and rename it into place, or skip it."""
        target = self.dir / stage
        if self.up_to_date(stage, inputs):
            self.log(f"{stage}: up to date, skipped")
            return target
        with staged_directory(target) as staging:
            build(staging)
            outputs = tree_hashes(staging)
        if (self.dir / "seal.json").exists():
            self.check_seal()  # before the record: a stage that fails its postcheck is never "up to date"
        write_text_atomically(self.record_path(stage), json.dumps({"stage": stage, "inputs": inputs, "outputs": outputs},
                                                                 indent=2, sort_keys=True) + "\n")
        self.log(f"{stage}: done ({len(outputs)} files)")
        return target


__all__ = ["StageDirectory", "check_run_seal", "developed_thresholds", "sealed_thresholds", "tree_hashes"]
