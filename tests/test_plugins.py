"""Bring your own: a protocol names a user's environment, task family and predictor architecture
as ``module:object`` (the example in ``wmaudit/examples/byo.py``, the README's), and every stage
runs; verification never imports them; a checkpoint cannot make wmaudit import a module."""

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


@pytest.fixture(scope="module")
def byo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("byo") / "run"
    run(BYO, out, quiet=True)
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


def test_verify_never_imports_the_users_modules(byo_run: Path) -> None:
    script = ("import sys; sys.modules['wmaudit.examples.byo'] = None\n"  # any import of it fails
              "import wmaudit\n"
              f"report = wmaudit.verify({str(byo_run / 'release' / 'manifest.json')!r})\n"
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


def test_a_missing_module_names_the_field(tmp_path: Path) -> None:
    from wmaudit.plugins import PluginError

    path = tmp_path / "byo.toml"
    path.write_text(BYO.read_text().replace("wmaudit.examples.byo:TASKS", "wmaudit.examples.nothing_here:TASKS"))
    with pytest.raises(PluginError, match=r"tasks.family: cannot import 'wmaudit.examples.nothing_here'"):
        run(path, tmp_path / "run", quiet=True)
    assert not (tmp_path / "run" / "develop").exists()
