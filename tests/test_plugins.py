"""Bring your own: a protocol names a user's environment, task family and predictor architecture
as ``module:object`` (the example in ``wmaudit/examples/byo.py``, the README's), and every stage
runs — with one bank, or with a registry entry's regimes (one bank each) under the bank-stratified
scheme; verification never imports them; a checkpoint cannot make wmaudit import a module."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("gymnasium")

import wmaudit
from wmaudit.pipeline.run import run
from wmaudit.protocol import ProtocolError, load_protocol

BYO = Path(wmaudit.__file__).parent / "examples" / "byo-puck.toml"
BYO_REGIMES = Path(__file__).parent / "protocols" / "byo-regimes.toml"


@pytest.fixture(scope="module")
def byo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("byo") / "run"
    run(BYO, out, quiet=True)
    return out


@pytest.fixture(scope="module")
def byo_regimes_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("byo-regimes") / "run"
    run(BYO_REGIMES, out, quiet=True)
    return out


def test_a_bring_your_own_protocol_runs_every_stage(byo_run: Path) -> None:
    import json

    results = json.loads((byo_run / "infer" / "results.json").read_text())
    assert results["protocol"]["environment"] == "wmaudit.examples.byo:ADAPTER"
    assert (byo_run / "banks" / "byo-puck").is_dir()
    develop = json.loads((byo_run / "develop" / "develop.json").read_text())
    assert {m["architecture"] for m in develop["models"]} == {"wmaudit.examples.byo:predictor"}
    assert all(m["macs_per_candidate"] > 0 for m in develop["models"])
    assert wmaudit.verify(byo_run / "release" / "manifest.json").ok


def test_a_users_regimes_get_a_bank_each_and_the_stratified_scheme(byo_regimes_run: Path) -> None:
    import json

    from wmaudit.banks import read_shard

    results = json.loads((byo_regimes_run / "infer" / "results.json").read_text())
    assert [b["name"] for b in results["design"]["banks"]] == ["low-drag", "high-drag"]
    for comparison in results["comparisons"]:
        assert comparison["scheme"] == "bank-stratified" and comparison["crossed"] is not None
        assert [row["bank"] for row in comparison["per_bank"]] == ["low-drag", "high-drag"]
    for regime, horizon in (("low-drag", 20), ("high-drag", 24)):  # a regime may set its own horizon
        manifest, _ = read_shard(byo_regimes_run / "audit-banks" / regime, 3)
        assert (manifest["bank"]["environment"], manifest["bank"]["horizon"]) == (f"byo-puck-on-ice/{regime}", horizon)
    seal = json.loads((byo_regimes_run / "seal.json").read_text())
    assert seal["audit_seeds"]["banks"] == ["low-drag", "high-drag"]
    assert wmaudit.verify(byo_regimes_run / "release" / "manifest.json").ok


@pytest.mark.parametrize("which", ["one bank", "regimes"])
def test_verify_never_imports_the_users_modules(which: str, request: pytest.FixtureRequest) -> None:
    run_dir = request.getfixturevalue("byo_run" if which == "one bank" else "byo_regimes_run")
    script = ("import sys; sys.modules['wmaudit.examples.byo'] = None\n"  # any import of it fails
              "import wmaudit\n"
              f"report = wmaudit.verify({str(run_dir / 'release' / 'manifest.json')!r})\n"
              "assert 'wmaudit.examples.byo' not in [m for m, v in sys.modules.items() if v is not None]\n"
              "print(report.ok)\n")
    done = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


def test_a_checkpoint_naming_a_module_is_refused_unless_the_caller_names_it(byo_run: Path) -> None:
    from wmaudit.models.predictors import load_checkpoint

    path = next((byo_run / "develop" / "models").glob("medium-*.safetensors"))
    with pytest.raises(ValueError, match="user module the caller did not name"):
        load_checkpoint(path)
    assert load_checkpoint(path, plugins=("wmaudit.examples.byo:predictor",)).spec.architecture == "wmaudit.examples.byo:predictor"


@pytest.mark.parametrize(("old", "new", "words"), [
    ('name = "wmaudit.examples.byo:ADAPTER"', 'name = "wmaudit.examples.byo"', "environment.name"),
    ('family = "wmaudit.examples.byo:TASKS"\ncount = 16\n', 'family = "wmaudit.examples.byo:TASKS"\n', "tasks.count"),
    ('architecture = "wmaudit.examples.byo:predictor", width = 64', 'architecture = "not a name:x", width = 64', "architecture"),
])
def test_bad_plugin_names_are_one_line_errors(tmp_path: Path, old: str, new: str, words: str) -> None:
    text = BYO.read_text()
    assert old in text
    path = tmp_path / "byo.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ProtocolError, match=words) as err:
        load_protocol(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("protocol", "old", "new", "words"), [
    (BYO_REGIMES, '"high-drag"]', '"no-drag"]', "environment.regimes: 'no-drag' is not a regime of byo-puck"),
    (BYO_REGIMES, 'byo:WORLD"', 'byo:ADAPTER"', "environment.regimes: byo-puck has no regimes"),
    (BYO, 'horizon = 20\n', 'horizon = 20\nregimes = ["low-drag"]\n', "environment.regimes: byo-puck has no regimes"),
])
def test_what_the_users_entry_does_not_declare_is_refused_before_anything_runs(tmp_path: Path, protocol: Path, old: str,
                                                                               new: str, words: str) -> None:
    text = protocol.read_text()
    assert old in text
    path = tmp_path / "byo.toml"
    path.write_text(text.replace(old, new, 1))
    load_protocol(path)  # well formed: only the user's entry, imported by the run, says otherwise
    with pytest.raises(ProtocolError, match=words) as err:
        run(path, tmp_path / "run", quiet=True)
    assert "\n" not in str(err.value) and not (tmp_path / "run" / "banks").exists()


def test_a_missing_module_names_the_field(tmp_path: Path) -> None:
    from wmaudit.plugins import PluginError

    path = tmp_path / "byo.toml"
    path.write_text(BYO.read_text().replace("wmaudit.examples.byo:TASKS", "wmaudit.examples.nothing_here:TASKS"))
    with pytest.raises(PluginError, match=r"tasks.family: cannot import module 'wmaudit.examples.nothing_here'"):
        run(path, tmp_path / "run", quiet=True)
    assert not (tmp_path / "run" / "develop").exists()


def test_wmaudit_bank_builds_a_users_regime(tmp_path: Path) -> None:
    import json

    from wmaudit.cli import main

    args = ["bank", "wmaudit.examples.byo:WORLD", "--states", "3", "--shards", "1", "--seed", "1"]
    assert main([*args, "--regime", "high-drag", "--out", str(tmp_path / "bank")]) == 0
    manifest = json.loads((tmp_path / "bank" / "shard-00000.json").read_text())
    assert (manifest["bank"]["environment"], manifest["bank"]["horizon"]) == ("byo-puck-on-ice/high-drag", 24)
    assert main([*args, "--regime", "calm", "--out", str(tmp_path / "calm")]) == 2
    assert not (tmp_path / "calm").exists()
