"""Sealing: a seal re-hashes what it names, and names whatever changed."""

from pathlib import Path

import pytest

from wmaudit.seal import SealError, Threshold, check_seal, claim_outputs, write_seal

AUDIT = Path(__file__).resolve().parents[1] / "audit"


@pytest.fixture
def run(tmp_path):
    (tmp_path / "develop").mkdir()
    (tmp_path / "protocol.toml").write_text((AUDIT / "pusht-demo.toml").read_text())
    artifacts = {}
    for name in ("router-ckpt0", "calibrator-medium-ckpt0", "projection", "latency-ledger"):
        path = tmp_path / "develop" / f"{name}.bin"
        path.write_bytes(name.encode() * 10)
        artifacts[name] = path
    thresholds = [Threshold("prediction-router", r, 0.002, f"0.01{r}") for r in range(3)]
    seal = write_seal(
        tmp_path, protocol=tmp_path / "protocol.toml", artifacts=artifacts, thresholds=thresholds,
        audit_seeds={"shards": [4, 5], "seed": 2026}, bootstrap={"scheme": "state-clustered", "seed": 2026, "reps": 2000},
    )
    return tmp_path, seal, thresholds


def test_unchanged_seal_checks(run):
    root, seal, thresholds = run
    assert check_seal(seal.path, thresholds=thresholds).digest == seal.digest
    with pytest.raises(FileExistsError):
        write_seal(root, protocol=root / "protocol.toml", artifacts={}, thresholds=[], audit_seeds={}, bootstrap={})


@pytest.mark.parametrize("target,words", [
    ("protocol.toml", "protocol (protocol.toml) changed"),
    ("develop/router-ckpt0.bin", "artifact router-ckpt0 (develop/router-ckpt0.bin) changed"),
    ("develop/projection.bin", "artifact projection (develop/projection.bin) changed"),
])
def test_changed_artifact_is_named(run, target, words):
    root, seal, _ = run
    with open(root / target, "ab") as handle:
        handle.write(b"x")
    with pytest.raises(SealError, match=words.replace("(", r"\(").replace(")", r"\)")):
        check_seal(seal.path)


def test_missing_artifact_and_changed_threshold_are_named(run):
    root, seal, thresholds = run
    changed = [*thresholds[:2], Threshold("prediction-router", 2, 0.002, "0.0121")]
    with pytest.raises(SealError, match="threshold prediction-router checkpoint 2 price 0.002 changed"):
        check_seal(seal.path, thresholds=changed)
    (root / "develop" / "latency-ledger.bin").unlink()
    with pytest.raises(SealError, match=r"artifact latency-ledger \(develop/latency-ledger.bin\) is missing"):
        check_seal(seal.path)


def test_outputs_from_before_the_seal_are_refused(run):
    root, seal, _ = run
    audit = claim_outputs(seal, root / "audit")
    assert claim_outputs(seal, audit) == audit  # a rerun under the same seal
    (root / "stale").mkdir()
    with pytest.raises(SealError, match="not produced under a seal"):
        claim_outputs(seal, root / "stale")


def test_paths_outside_the_run_are_refused(tmp_path):
    outside = tmp_path / "elsewhere.bin"
    outside.write_bytes(b"x")
    run = tmp_path / "run"
    run.mkdir()
    (run / "p.toml").write_text("x")
    with pytest.raises(ValueError, match="outside the run directory"):
        write_seal(run, protocol=run / "p.toml", artifacts={"a": outside}, thresholds=[], audit_seeds={}, bootstrap={})


def test_changed_code_is_named(run, monkeypatch):
    root, seal, _ = run
    import wmaudit.seal as sealing

    fingerprint = sealing.code_fingerprint()
    monkeypatch.setattr(sealing, "code_fingerprint", lambda: {**fingerprint, "sources_sha256": "0" * 64})
    with pytest.raises(SealError, match=r"code \(wmaudit sources\) changed"):
        check_seal(seal.path)
    assert check_seal(seal.path, check_code=False).digest == seal.digest
