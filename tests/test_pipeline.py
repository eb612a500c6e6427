"""``wmaudit run`` end to end on tiny protocols of both environments, and the seal's teeth:
every stage, rerun skipping, tampering caught by the right stage or by ``verify``, thresholds
that audit rows cannot move, masks that replay to their digests, information restrictions."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest

pytest.importorskip("torch")
pytest.importorskip("sklearn")

import wmaudit  # noqa: E402
from wmaudit.cli import main  # noqa: E402
from wmaudit.pipeline.run import RunError, run  # noqa: E402
from wmaudit.routing import interfaces  # noqa: E402
from wmaudit.seal import SealError  # noqa: E402
from wmaudit.stats import mask_digest, replay_thresholds  # noqa: E402

PROTOCOLS = Path(__file__).parent / "protocols"
TINY = PROTOCOLS / "pusht-tiny.toml"
EVERY_PUSHT_POLICY = {"fixed-medium", "fixed-full", "prediction-router", "task-only-router", "medium-margin-router",
                      "matched-random", "clairvoyant"}


@pytest.fixture(scope="module")
def pusht_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("pusht") / "run"
    run(TINY, out, quiet=True)
    return out


def test_every_stage_writes_its_outputs(pusht_run: Path) -> None:
    for stage in ("develop", "audit", "infer", "report", "release"):
        assert (pusht_run / "stages" / f"{stage}.json").is_file()
    assert (pusht_run / "seal.json").is_file()
    assert (pusht_run / "report" / "report.md").read_text().strip()
    assert {p.suffix for p in (pusht_run / "report" / "figures").iterdir()} == {".png", ".svg"}
    assert not list(pusht_run.glob(".*staging*"))


def test_the_release_verifies_from_its_arrays_alone(pusht_run: Path, capsys: pytest.CaptureFixture[str],
                                                    verify_counting: Callable[..., Any]) -> None:
    report = verify_counting(pusht_run / "release" / "manifest.json")
    assert report.ok, [c for c in report.checks if not c.ok]
    manifest = json.loads((pusht_run / "release" / "manifest.json").read_text())
    results = json.loads((pusht_run / "infer" / "results.json").read_text())
    released = {c["name"]: c["recorded"] for c in manifest["comparisons"]}
    for c in results["comparisons"]:  # the report's numbers are the release's numbers
        assert released[c["name"]] == {k: c[k] for k in ("point", "low", "high", "upper")}
        assert released[f"{c['name']}.crossed"] == c["crossed"]
    assert main(["verify", str(pusht_run / "release" / "manifest.json")]) == 0


def _forge(release: Path, change) -> None:  # type: ignore[no-untyped-def]
    import hashlib

    manifest = release / "manifest.json"
    data = json.loads(manifest.read_text())
    change(data, release)
    for entry in data["files"]:  # a forger records the new hashes too
        entry.update(bytes=(release / entry["path"]).stat().st_size,
                     sha256=hashlib.sha256((release / entry["path"]).read_bytes()).hexdigest())
    manifest.write_text(json.dumps(data))
    (release / "SHA256SUMS").unlink()


def test_the_release_proves_its_preregistration(pusht_run: Path, tmp_path: Path) -> None:
    report = wmaudit.verify(pusht_run / "release")
    names = [c.name for c in report.checks]
    assert report.ok and "seal sha256 (study.seal_sha256)" in names
    assert any(n.startswith("threshold prediction-router checkpoint 1 price 0.05 is sealed") for n in names)
    manifest = json.loads((pusht_run / "release" / "manifest.json").read_text())
    assert {f["path"] for f in manifest["files"]} == {"arrays/rows.parquet", "seal.json", "protocol.toml"}

    def failed_after(change) -> list[str]:  # type: ignore[no-untyped-def]
        release = tmp_path / f"r{len(list(tmp_path.iterdir()))}"
        shutil.copytree(pusht_run / "release", release)
        _forge(release, change)
        return [c.name for c in wmaudit.verify(release).checks if not c.ok]

    def threshold(d, release):  # type: ignore[no-untyped-def]
        router = next(p for p in d["policies"] if p["name"] == "prediction-router")
        router["thresholds_by_price"]["0.05"][0] = "0.125"
    assert "threshold prediction-router checkpoint 0 price 0.05 is sealed" in failed_after(threshold)
    assert "gates are the declared ones (name, comparison, kind, bound)" in failed_after(
        lambda d, release: d["gates"][0].update(bound=1.0))
    assert any(n.startswith("comparison prediction-vs-fixed-full is the declared one") for n in failed_after(
        lambda d, release: next(c for c in d["comparisons"] if c["name"] == "prediction-vs-fixed-full").update(reps=300)))

    def seal(d, release):  # type: ignore[no-untyped-def]
        (release / "seal.json").write_text((release / "seal.json").read_text().replace('"reps": 200', '"reps": 201'))
    assert "seal sha256 (study.seal_sha256)" in failed_after(seal)


def test_policy_table_has_every_reference_and_costs_add_up(pusht_run: Path) -> None:
    results = json.loads((pusht_run / "infer" / "results.json").read_text())
    policies = {p["name"]: p for p in results["policies"]}
    assert set(policies) == EVERY_PUSHT_POLICY
    price = results["primary_price"]
    for p in policies.values():
        assert p["cost"] == pytest.approx(p["regret"] + price * p["latency_ms"], rel=1e-9, abs=1e-12)
    # The clairvoyant bound is a lower bound on every policy's cost.
    assert all(policies["clairvoyant"]["cost"] <= p["cost"] + 1e-12 for p in policies.values())
    assert len(results["comparisons"]) == 6 and results["matched_count"]["draws"] == 50


def test_break_even_price_is_the_root_of_the_frozen_threshold_line(pusht_run: Path) -> None:
    results = json.loads((pusht_run / "infer" / "results.json").read_text())
    frozen = {pt["price"]: pt for pt in results["frozen_price_sensitivity"]}
    assert all(not pt["thresholds_reselected"] for pt in frozen.values())
    for c in results["comparisons"]:
        b = c["break_even"]
        if not c["primary"]:
            assert b is None
            continue
        # With the primary thresholds frozen, D(λ) = ΔR + λ ΔL at every declared price.
        for price, pt in frozen.items():
            expected = b["regret_difference"] + price * b["latency_difference_ms"]
            assert pt["differences"][c["name"]]["point"] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert frozen[results["primary_price"]]["differences"][c["name"]]["point"] == pytest.approx(c["point"], abs=1e-12)
        if b["price"] is not None:
            assert b["status"] == "crossing" and b["price"] == pytest.approx(-b["regret_difference"] / b["latency_difference_ms"])
        assert b["reps"] == 200 and 0 <= b["replicates_crossing"] <= b["replicates_slower"] <= 200


def test_p90_sensitivity_prices_the_sealed_p90_latencies(pusht_run: Path) -> None:
    results = json.loads((pusht_run / "infer" / "results.json").read_text())
    p90 = results["p90_sensitivity"]
    assert p90["price"] == results["primary_price"] and not p90["thresholds_reselected"]
    medians = {p["name"]: p for p in results["policies"]}
    for name in ("fixed-medium", "fixed-full"):
        assert p90["costs"][name] >= medians[name]["cost"]  # a p90 is never below the median of its rounds
    for seed, entry in p90["latency"].items():
        assert entry["medium"] >= results["latency"][seed]["medium"]


def test_capacity_reversals_per_state_and_model_quality(pusht_run: Path) -> None:
    results = json.loads((pusht_run / "infer" / "results.json").read_text())
    state = results["capacity"]["state_level"]
    assert state["states"] == results["design"]["states"]
    assert state["full_better_rate"] + state["medium_better_rate"] + state["tie_rate"] == pytest.approx(1.0)
    q = results["model_quality"]
    assert q["random_candidate_regret"] > 0 and [r["checkpoint"] for r in q["per_checkpoint"]] == [0, 1]
    policies = {p["name"]: p for p in results["policies"]}
    medium_regret = np.mean([r["medium"]["regret"] for r in q["per_checkpoint"]])
    assert medium_regret == pytest.approx(policies["fixed-medium"]["regret"])
    for row in q["per_checkpoint"]:
        assert row["clairvoyant_regret"] <= min(row["medium"]["regret"], row["full"]["regret"])
        for capacity in ("medium", "full"):
            assert 0 <= row[capacity]["oracle_agreement"] <= 1
            assert {"block_dx", "block_dy", "orientation"} <= set(row[capacity]["r2"])
    check = results["latency_check"]
    assert check["threshold"] == 0.1 and check["measurement"]["torch_threads"] == 1
    assert set(check["round_spread"]) >= {"task", "margin", "medium/0", "full/1"}
    report = (pusht_run / "report" / "report.md").read_text()
    for heading in ("## Break-even compute price", "## Model quality", "p90 latency sensitivity",
                    "thresholds fixed at the primary price", "Per unique physical state"):
        assert heading in report


def test_development_records_the_validation_grid_the_sweep_replays(pusht_run: Path) -> None:
    """Every sealed threshold of a score router is one of the validation candidates development
    records (``threshold_grid``), and the results' sweep replays that whole grid."""
    from wmaudit.protocol import load_protocol

    protocol = load_protocol(TINY)
    develop = json.loads((pusht_run / "develop" / "develop.json").read_text())
    grid = {(e["policy"], e["checkpoint"]): e["candidates"] for e in develop["threshold_grid"]}
    assert set(grid) == {(p, s) for p in protocol.score_routers for s in protocol.checkpoint_seeds}
    assert all(c[:2] == ["inf", "-inf"] and len(c) == protocol.threshold_quantiles + 2 for c in grid.values())
    for t in json.loads((pusht_run / "develop" / "thresholds.json").read_text()):
        if (t["policy"], t["checkpoint"]) in grid:
            assert t["threshold"] in grid[(t["policy"], t["checkpoint"])]
    sweep = json.loads((pusht_run / "infer" / "results.json").read_text())["gain"]["sweep"]
    assert sweep["grid"] == "validation-candidates" and 2 <= sweep["grid_points"] <= protocol.threshold_quantiles + 2


def test_models_report_parameter_and_mac_counts(pusht_run: Path) -> None:
    develop = json.loads((pusht_run / "develop" / "develop.json").read_text())
    counts = {m["capacity"]: (m["parameters"], m["macs_per_candidate"]) for m in develop["models"]}
    assert counts == {"medium": (99_392, 98_816), "full": (592_448, 590_848)}  # the protocol's table


def test_replayed_masks_match_the_recorded_digests(pusht_run: Path) -> None:
    rows = pl.read_parquet(pusht_run / "audit" / "rows.parquet")
    masks = json.loads((pusht_run / "audit" / "audit.json").read_text())["masks"]
    seeds = [0, 1]
    assert masks
    for entry in masks:
        r = seeds.index(entry["checkpoint"])
        scores = rows.filter(pl.col("checkpoint") == r)[f"score.{entry['policy']}"].to_numpy()
        mask = replay_thresholds(scores, entry["threshold"])
        assert mask_digest(mask) == entry["mask_sha256"] and int(mask.sum()) == entry["escalations"]


def test_rerun_skips_every_stage(pusht_run: Path) -> None:
    def stamps() -> dict[Path, int]:
        unchanging = (p for p in pusht_run.rglob("*") if p.is_file() and p.name not in ("run.log", ".wmaudit.lock"))
        return {p: p.stat().st_mtime_ns for p in unchanging}

    before = stamps()
    run(TINY, pusht_run, quiet=True)
    log = (pusht_run / "run.log").read_text()
    for stage in ("develop", "audit", "infer", "report", "release"):
        assert f"{stage}: up to date, skipped" in log
    assert stamps() == before


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    target = tmp_path / "copy"
    shutil.copytree(run_dir, target, symlinks=True)
    return target


def test_changed_threshold_string_after_the_seal_is_caught(pusht_run: Path, tmp_path: Path) -> None:
    run_dir = _copy(pusht_run, tmp_path)
    path = run_dir / "develop" / "thresholds.json"
    entries = json.loads(path.read_text())
    entries[0]["threshold"] = "0.125"
    path.write_text(json.dumps(entries))
    shutil.rmtree(run_dir / "audit")
    with pytest.raises(SealError, match="develop/thresholds.json"):
        run(TINY, run_dir, quiet=True)


def test_changed_router_after_the_seal_is_caught(pusht_run: Path, tmp_path: Path) -> None:
    run_dir = _copy(pusht_run, tmp_path)
    router = run_dir / "develop" / "routers" / "prediction-router-0.json"
    data = bytearray(router.read_bytes())
    data[-10] ^= 1
    router.write_bytes(bytes(data))
    with pytest.raises(SealError, match="prediction-router-0.json"):
        run(TINY, run_dir, quiet=True)


def test_one_changed_array_byte_fails_verify(pusht_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    release = tmp_path / "release"
    shutil.copytree(pusht_run / "release", release)
    table = release / "arrays" / "rows.parquet"
    data = bytearray(table.read_bytes())
    data[len(data) // 2] ^= 0x01
    table.write_bytes(bytes(data))
    assert main(["verify", str(release / "manifest.json")]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_a_stage_is_checked_against_the_seal_after_it_moves_into_place(pusht_run: Path, tmp_path: Path) -> None:
    from wmaudit.pipeline.log import Log
    from wmaudit.pipeline.run import Run, prepare

    run_dir = _copy(pusht_run, tmp_path)
    r = Run(prepare(run_dir / "protocol.toml", run_dir), run_dir, Log(quiet=True))
    record = run_dir / "stages" / "report.json"
    before = record.read_text()

    def build(staging: Path) -> None:
        (staging / "report.md").write_text("x")
        (run_dir / "develop" / "pca.json").write_text("{}")  # a sealed artifact changes while the stage runs

    with pytest.raises(SealError, match="pca.json"):
        r.stage("report", {"changed": True}, build)
    assert record.read_text() == before  # not recorded as done: a rerun redoes it


def test_audit_outputs_from_before_the_seal_are_refused(pusht_run: Path, tmp_path: Path) -> None:
    run_dir = _copy(pusht_run, tmp_path)
    (run_dir / "seal.json").unlink()
    with pytest.raises(SealError, match="before the seal"):
        run(TINY, run_dir, quiet=True)


def test_a_sealed_run_will_not_redevelop(pusht_run: Path, tmp_path: Path) -> None:
    run_dir = _copy(pusht_run, tmp_path)
    (run_dir / "develop" / "pca.json").write_text("{}")
    with pytest.raises(SealError, match="develop/pca.json"):
        run(TINY, run_dir, quiet=True)
    assert (run_dir / "develop" / "pca.json").read_text() == "{}"  # left as found, not silently redeveloped


def test_another_protocol_text_is_refused_in_the_same_directory(pusht_run: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.toml"
    other.write_text(TINY.read_text().replace("reps = 200", "reps = 300"))
    with pytest.raises(RunError, match="different protocol"):
        run(other, pusht_run, quiet=True)


def test_audit_rows_cannot_move_thresholds_or_models(pusht_run: Path, tmp_path: Path) -> None:
    """Development with different sealed audit shards (and a different audit bank seed is
    not even possible: the seed is shared) gives byte-identical models, routers and thresholds."""
    other = tmp_path / "other-audit.toml"
    other.write_text(TINY.read_text().replace("audit = [3, 4]", "audit = [5, 6, 7]"))
    out = tmp_path / "run"
    run(other, out, until="develop", quiet=True)
    ours = json.loads((pusht_run / "develop" / "develop.json").read_text())["artifacts"]
    theirs = json.loads((out / "develop" / "develop.json").read_text())["artifacts"]
    frozen = {k: v for k, v in ours.items() if k != "latency.json" and k != "thresholds.json"}
    assert frozen == {k: theirs[k] for k in frozen}  # training is deterministic for a seed
    strings = lambda d: [(t["policy"], t["checkpoint"], t["price"]) for t in json.loads((d / "develop" / "thresholds.json").read_text())]  # noqa: E731
    assert strings(pusht_run) == strings(out)
    assert not (out / "audit-banks").exists()


def test_restricted_interfaces_reject_forbidden_groups() -> None:
    task = np.zeros((3, 4))
    for forbidden in ("true_future", "realized_losses", "oracle_action", "full_prediction", "simulator_state", "regret"):
        with pytest.raises(interfaces.InformationRestrictionError, match=forbidden):
            interfaces.build_rows(interfaces.TASK_ONLY, {"task": task, forbidden: np.zeros((2, 5))}, states=2)
    with pytest.raises(interfaces.InformationRestrictionError, match="full_prediction"):
        interfaces.Interface("sneaky", ("task", "full_prediction"), routes_before_medium=False)


def test_prediction_interface_has_the_protocols_width() -> None:
    rows = interfaces.build_rows(
        interfaces.PREDICTION,
        {"task": np.zeros((39, 22)), "medium_consequence": np.zeros((2, 5, 7)), "medium_losses": np.zeros((2, 5, 39))},
        states=2,
    )
    assert rows.shape == (2 * 39, 65)  # 22 task features + the 43-D Medium-derived block


def test_pybullet_end_to_end(tmp_path: Path, verify_counting: Callable[..., Any]) -> None:
    pytest.importorskip("pybullet")
    out = tmp_path / "run"
    run(PROTOCOLS / "pybullet-tiny.toml", out, quiet=True)
    results = json.loads((out / "infer" / "results.json").read_text())
    assert [b["name"] for b in results["design"]["banks"]] == ["in-distribution", "more-obstacles"]
    assert results["comparisons"][0]["scheme"] == "bank-stratified"
    # V104E's decision rule: the global gate, seed replication and bank robustness, jointly.
    gates = {g["name"]: g for g in results["gates"]}
    assert results["decision"]["requires"] == ["all-four-upper-bounds-negative", "seed-replication",
                                               "six-bank-points-negative", "no-bank-interval-above-zero"]
    assert results["decision"]["verdict"] == ("pass" if all(g["verdict"] == "pass" for g in gates.values()) else "fail")
    by_name = {c["name"]: c for c in results["comparisons"]}
    banks = by_name["prediction-vs-fixed-medium"]["per_bank"]
    assert [b["bank"] for b in banks] == ["in-distribution", "more-obstacles"] and all(b["low"] <= b["high"] for b in banks)
    expected = all(b["point"] < 0 for n in ("prediction-vs-fixed-medium", "prediction-vs-matched-random")
                   for b in by_name[n]["per_bank"])
    assert (gates["six-bank-points-negative"]["verdict"] == "pass") == expected
    report = verify_counting(out / "release" / "manifest.json", "reference")
    assert report.ok
    assert any(c.name.startswith("gate no-bank-interval-above-zero") for c in report.checks)


def test_confirmation_reuses_the_frozen_development(pusht_run: Path, tmp_path: Path) -> None:
    confirm = PROTOCOLS / "pusht-tiny-confirm.toml"
    with pytest.raises(RunError, match="--development-from"):
        run(confirm, tmp_path / "no-source", quiet=True)
    out = tmp_path / "confirm"
    run(confirm, out, development_from=str(pusht_run), quiet=True)
    results = json.loads((out / "infer" / "results.json").read_text())
    assert [c["name"] for c in results["comparisons"] if c["primary"]] == ["prediction-vs-current-state-actions"]
    assert {g["kind"] for g in results["gates"]} == {"point_below", "upper_below", "every_checkpoint_point_below"}
    ours = json.loads((pusht_run / "develop" / "develop.json").read_text())["artifacts"]
    theirs = json.loads((out / "develop" / "develop.json").read_text())["artifacts"]
    assert ours == theirs  # frozen, copied and hashed, not refit
    assert wmaudit.verify(out / "release" / "manifest.json").ok


def test_demo_runs_the_packaged_protocol_and_verifies_its_release(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                  verify_counting: Callable[..., Any]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "report:" in printed and "checks pass" in printed
    core = verify_counting(out / "release" / "manifest.json")
    reference = verify_counting(out / "release" / "manifest.json", "reference")
    assert core.ok and [(c.name, c.recomputed) for c in core.checks] == [(c.name, c.recomputed) for c in reference.checks]
    packaged = Path(wmaudit.__file__).parent / "protocols" / "pusht-demo.toml"
    assert (out / "protocol.toml").read_bytes() == packaged.read_bytes()
    missing = readme_transcript_misses(README_DEMO, (out / "run.log").read_text() + printed, out)
    assert not missing, "README demo transcript lines the demo did not print:\n" + "\n".join(missing)


README_DEMO = "$ wmaudit demo"
#: Lines whose numbers are measured (latency, and what depends on it: priced costs, seal digest,
#: wall time) are matched with every number as a wildcard; the rest must appear exactly.
MEASURED = ("latency:", "infer:", "seal:", "wmaudit: pusht-demo.toml finished")


def readme_transcript_misses(marker: str, output: str, out: Path) -> list[str]:
    """README transcript lines (after ``marker``, to the end of its code block) that ``output``
    lacks; timestamps are ignored, a trailing ``…`` matches any rest of the line."""
    import re

    block = (Path(__file__).resolve().parent.parent / "README.md").read_text().split(marker, 1)[1].split("```", 1)[0]
    printed = [re.sub(r"^\S+ \[ *[0-9.]+s\] ", "", line).replace(str(out), "wmaudit-demo") for line in output.splitlines()]
    printed = [re.sub(r"^\[ *[0-9.]+s\] ", "", line) for line in printed]
    missing = []
    for line in block.splitlines()[1:]:
        text = re.sub(r"^\[ *[0-9.]+s\] ", "", line.rstrip())
        if not text:
            continue
        pattern = re.escape(text.removesuffix("…"))
        if text.lstrip().startswith(MEASURED):
            pattern = re.sub(r"(\\[-+])?\d[\d,]*(\\\.\d+)?", r"[-+]?[\\d,]+(?:\\.\\d+)?", pattern)
        if not any(re.fullmatch(pattern + (".*" if text.endswith("…") else ""), p) for p in printed):
            missing.append(line)
    return missing


def test_dinov2_encoder_from_a_local_weights_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import timm
    import torch

    protocol = tmp_path / "dino.toml"
    protocol.write_text(TINY.read_text().replace('name = "efficientnet-lite0"', 'name = "dinov2-vits14"')
                        .replace("input_size = 64", "input_size = 56"))
    # No weights file: one line naming what is missing, exit 2.
    assert main(["run", str(protocol), "--out", str(tmp_path / "none"), "--until", "develop"]) == 2
    last = capsys.readouterr().err.splitlines()[-1]
    assert last.startswith("wmaudit: error: ") and "--encoder-weights" in last and "dinov2-vits14" in last
    # Randomly initialised weights in the official naming, saved to a file: the pipeline runs on them.
    torch.manual_seed(0)
    net = timm.create_model("vit_small_patch14_dinov2", pretrained=False, num_classes=0, img_size=518)
    state = {k: v.clone() for k, v in net.state_dict().items()}
    state["mask_token"] = torch.zeros(1, 384)
    weights = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(state, weights)
    out = tmp_path / "run"
    run(protocol, out, encoder_weights=str(weights), until="develop", quiet=True)
    develop = json.loads((out / "develop" / "develop.json").read_text())
    assert develop["encoder"]["name"] == "dinov2-vits14" and develop["encoder"]["feature_dim"] == 384


def test_development_on_ray_writes_the_same_bytes(tmp_path: Path) -> None:
    """Bank shards of both regimes and every predictor and router fit as Ray tasks (a local Ray
    instance): the frozen artifacts are byte-identical to the local run's (the latency ledger,
    and the thresholds priced with it, are measured and differ between any two runs)."""
    pytest.importorskip("pybullet")
    pytest.importorskip("ray")
    protocol = PROTOCOLS / "pybullet-tiny.toml"
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    run(protocol, local, until="develop", quiet=True)
    run(protocol, on_ray, until="develop", quiet=True, ray="local")
    ours = json.loads((local / "develop" / "develop.json").read_text())["artifacts"]
    theirs = json.loads((on_ray / "develop" / "develop.json").read_text())["artifacts"]
    measured = {"latency.json", "thresholds.json"}
    assert {k: v for k, v in ours.items() if k not in measured} == {k: v for k, v in theirs.items() if k not in measured}
    assert any(k.startswith("routers/") for k in ours) and any(k.startswith("models/") for k in ours)
    shards = lambda root: {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "banks").rglob("shard-*"))}  # noqa: E731
    assert shards(local) == shards(on_ray)
    assert "training 4 predictors" in (on_ray / "run.log").read_text() and "(ray)" in (on_ray / "run.log").read_text()
