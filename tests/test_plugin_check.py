"""``wmaudit protocol check`` imports every plugin a protocol names and tries it on a few generated
states, and ``wmaudit run`` does the same before it creates anything: each mistake a user makes in
their own module (the example ``wmaudit/examples/byo.py``, copied beside a protocol and broken in
one place) is one line on stderr naming the field, the plugin and what to fix, and exit status 2.

A failed run costs nothing: one refused before the seal leaves ``--out`` reusable after the fix,
Ctrl-C is one line and exit 130 and the rerun resumes, and no message shows a NumPy scalar's repr.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("gymnasium")

import wmaudit
from wmaudit.cli import main

EXAMPLES = Path(wmaudit.__file__).parent / "examples"
BYO, BYO_PROTOCOL = EXAMPLES / "byo.py", EXAMPLES / "byo-puck.toml"
PYTHON = Path(wmaudit.__file__).parent.parent
_names = itertools.count()


@pytest.fixture
def module_names() -> Iterator[list[str]]:
    """Unique module names for the users' modules a test writes (a module, once imported, stays
    in ``sys.modules``), forgotten again after the test."""
    names: list[str] = []
    yield names
    for name in names:
        sys.modules.pop(name, None)


def users_module(directory: Path, names: list[str], module: tuple[tuple[str, str], ...] = (),
                 protocol: tuple[tuple[str, str], ...] = (), protocol_directory: Path | None = None) -> Path:
    """The byo example as a user's own module in ``directory`` (with ``module``'s replacements)
    and its protocol naming it (with ``protocol``'s), in ``protocol_directory`` or beside it."""
    name = f"users_byo_{os.getpid()}_{next(_names)}"
    names.append(name)
    source = BYO.read_text()
    for old, new in module:
        assert old in source, old
        source = source.replace(old, new)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f"{name}.py").write_text(source)
    text = BYO_PROTOCOL.read_text().replace("wmaudit.examples.byo:", f"{name}:")
    for old, new in protocol:
        old, new = old.replace("MODULE", name), new.replace("MODULE", name)
        assert old in text, old
        text = text.replace(old, new)
    where = protocol_directory or directory
    where.mkdir(parents=True, exist_ok=True)
    path = where / "protocol.toml"
    path.write_text(text)
    return path


def check(path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str, str]:
    status = main(["protocol", "check", str(path), *extra])
    out, err = capsys.readouterr()
    return status, out, err


PREDICTOR_OUT = "return z + torch.sigmoid(self.gate(x)) * self.update(x)"

MISTAKES = {
    "misspelled module": ((), (('name = "MODULE:ADAPTER"', 'name = "MODULEx:ADAPTER"'),),
                          r"environment.name: cannot import module '\w+x' \(searched the protocol's directory .*; put the "
                          r"module there or pass --plugin-path DIR\)"),
    "misspelled object": ((), (('family = "MODULE:TASKS"', 'family = "MODULE:TASK"'),),
                          r"tasks.family: module '\w+' has no 'TASK' \(did you mean 'TASKS'\?\)"),
    "task count": ((), (("count = 16", "count = 15"),),
                   r"tasks.count: 15, but '\w+:TASKS' has 16 tasks; declare count = 16 or fix the family"),
    "scale": ((), (("position_scale = 10.0", "position_scale = 5.0"),),
              r"tasks.position_scale: 5.0, but '\w+:TASKS' measures losses with 10.0; declare position_scale = 10.0"),
    "predictor shape": (((PREDICTOR_OUT, PREDICTOR_OUT.replace("return ", "return (") + ")[:, :32]"),), (),
                        r"models.medium.architecture: '\w+:predictor': forward\(z, a, context\) on a dummy batch of 8 "
                        r"returned shape \(8, 32\), expected \(8, 64\): one predicted future latent of latent_dim = 64"),
    "nan predictions": (((PREDICTOR_OUT, PREDICTOR_OUT + ' * float("nan")'),), (),
                        r"models.medium.architecture: '\w+:predictor': forward\(z, a, context\) returned a non-finite "
                        r"value"),
    "loss width": ((("reshape(*miss.shape[:-1], 16)", "reshape(*miss.shape[:-1], 16)[..., :15]"),), (),
                   r"tasks.family: '\w+:TASKS': loss\(outcomes \(3, 5, 4\), states\) returned shape \(3, 5, 15\), "
                   r"expected \(3, 5, 16\); return one loss per candidate and task"),
    "inexact reset": (((' name=name, version="1")', ' name=name, version="1", check_states=0)'),
                       ("        x, v = self.state[:2], self.state[2:]\n",
                        "        x, v = self.state[:2], self.state[2:]\n        self.drift = getattr(self, 'drift', 0.0) + 1e-9\n"
                        "        v = v + self.drift\n")), (),
                      r"environment.name: '\w+:ADAPTER': execute is not an exact reset: candidate 0 of state seed \d+ "
                      r"executed twice from the same state gave x = .*, then .*; set the whole simulator state"),
    "nondeterministic state": ((("rng = np.random.default_rng(seed)", "rng = np.random.default_rng()"),), (),
                               r"environment.name: '\w+:ADAPTER': sample_state\(\d+\) gave a different state when called "
                               r"again; derive everything it draws from the seed"),
}


@pytest.mark.parametrize("mistake", list(MISTAKES))
def test_each_mistake_in_a_users_plugin_is_one_line_and_exit_2(mistake: str, tmp_path: Path, module_names: list[str],
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    module, protocol, words = MISTAKES[mistake]
    path = users_module(tmp_path / "mine", module_names, module, protocol)
    status, out, err = check(path, capsys)
    assert status == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith(f"wmaudit: error: {path}: "), err
    import re

    assert re.search(words, err), err


def test_a_correct_users_module_passes_every_check(tmp_path: Path, module_names: list[str],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = users_module(tmp_path / "mine", module_names)
    status, out, err = check(path, capsys)
    assert status == 0 and err == "", err
    lines = out.splitlines()
    assert lines[0].startswith("ok  byo-puck: ")
    assert [line.split()[0] for line in lines[1:]] == ["environment.name", "tasks.family", "models.medium.architecture",
                                                       "models.full.architecture"]
    assert "every candidate replayed bit for bit" in lines[1]


def test_a_module_off_the_path_says_how_to_fix_it_and_plugin_path_fixes_it(tmp_path: Path, module_names: list[str],
                                                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = users_module(tmp_path / "code", module_names, protocol_directory=tmp_path / "protocols")
    status, _, err = check(path, capsys)
    assert status == 2 and err.count("\n") == 1
    assert f"searched the protocol's directory {(tmp_path / 'protocols').resolve()} and sys.path" in err
    assert "pass --plugin-path DIR" in err
    status, out, err = check(path, capsys, "--plugin-path", str(tmp_path / "code"))
    assert status == 0 and err == "" and f"--plugin-path" not in out
    assert str(tmp_path / "code") not in sys.path  # importable only while plugins were imported
    status, _, err = check(path, capsys, "--plugin-path", str(tmp_path / "nowhere"))
    assert status == 2 and err == f"wmaudit: error: --plugin-path: {tmp_path / 'nowhere'} is not a directory\n"


def test_a_run_directory_is_never_made_importable(tmp_path: Path, module_names: list[str],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A protocol read from a directory wmaudit wrote (which may come from anyone) does not make
    the files beside it importable."""
    path = users_module(tmp_path / "run", module_names)
    (tmp_path / "run" / "seal.json").write_text("{}")
    status, _, err = check(path, capsys)
    assert status == 2 and "which wmaudit wrote (a run directory or release)" in err, err


def test_the_shipped_protocols_pass_and_import_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    builtin = sorted((PYTHON / "wmaudit" / "protocols").glob("*.toml"))
    assert builtin
    # What checking imports beyond reading the protocols: wmaudit's own checker, no environment, no torch.
    script = ("import sys\nfrom wmaudit.cli import main\nfrom wmaudit.protocol import load_protocol\n"
              f"files = {[str(p) for p in builtin]!r}\n"
              "for f in files: load_protocol(f)\n"
              "before = set(sys.modules)\n"
              "status = main(['protocol', 'check', *files])\n"
              "new = sorted(set(sys.modules) - before)\n"
              "assert 'wmaudit.plugin_check' in new, new\n"
              "assert not [m for m in new if m.split('.')[0] in ('torch', 'gymnasium', 'pymunk', 'pybullet', 'timm')\n"
              "            or m.startswith(('wmaudit.world.', 'wmaudit.models', 'wmaudit.envs'))], new\n"
              "sys.exit(status)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(PYTHON)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [line for line in done.stdout.splitlines() if line.startswith("ok  ")]
    assert len(done.stdout.splitlines()) == len(builtin)
    status, out, err = check(BYO_PROTOCOL, capsys)
    assert status == 0 and err == "" and len(out.splitlines()) == 5


def test_a_run_checks_before_it_creates_anything_and_the_fixed_run_uses_the_same_out(
        tmp_path: Path, module_names: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    path = users_module(tmp_path / "mine", module_names, protocol=(("count = 16", "count = 15"),))
    out = tmp_path / "run"
    for command in ("run", "develop"):
        assert main([command, str(path), "--out", str(out)]) == 2
        assert capsys.readouterr().err.count("\n") == 1
        assert not out.exists()  # refused before any work: --out not even created
    # Refused after the run directory was made (dinov2 without its weights): fixable in place.
    path.write_text(path.read_text().replace("count = 15", "count = 16").replace('name = "efficientnet-lite0"',
                                                                                 'name = "dinov2-vits14"'))
    assert main(["-q", "develop", str(path), "--out", str(out)]) == 2
    assert "pass --encoder-weights PATH" in capsys.readouterr().err
    assert (out / "protocol.toml").is_file() and not (out / "seal.json").exists()
    path.write_text(path.read_text().replace('name = "dinov2-vits14"', 'name = "efficientnet-lite0"'))
    assert main(["-q", "develop", str(path), "--out", str(out)]) == 0, capsys.readouterr().err
    assert (out / "protocol.toml").read_bytes() == path.read_bytes()
    assert "replaced by the new text" in (out / "run.log").read_text()
    assert (out / "develop" / "develop.json").is_file()
    # Another protocol (another id) is still refused there.
    other = tmp_path / "other.toml"
    other.write_text(path.read_text().replace('id = "byo-puck"', 'id = "byo-other"'))
    assert main(["-q", "develop", str(other), "--out", str(out)]) == 2
    assert "belongs to protocol 'byo-puck', not 'byo-other'; use a new --out" in capsys.readouterr().err


def test_ctrl_c_is_one_line_and_exit_130_and_the_rerun_resumes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    command = [sys.executable, "-m", "wmaudit.cli", "-q", "develop", str(BYO_PROTOCOL), "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(PYTHON)}
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                               start_new_session=True)  # its own process group, as a terminal's Ctrl-C reaches
    log = out / "run.log"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None:
        if log.is_file() and "features features/shard-00000" in log.read_text():
            break
        time.sleep(0.05)
    assert process.poll() is None, "develop finished before it could be interrupted"
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.count("\n") == 1 and stderr.startswith("wmaudit: interrupted; finished stages and bank shards are kept"), stderr
    assert not (out / "develop").exists()
    rerun = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    second = log.read_text().split("plugin check: environment.name")[-1]
    assert "shard 0: up to date, skipped" in second and "shard 0: 24 states written" not in second
    assert (out / "develop" / "develop.json").is_file()


def test_a_numpy_scalar_in_a_message_is_a_plain_number(tmp_path: Path, module_names: list[str],
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from wmaudit._text import plain_numbers
    from wmaudit.errors import WmauditError

    assert plain_numbers(f"{np.float64(0.25)!r} {np.int64(-3)!r} {np.float32(np.nan)!r} {np.True_!r}") == "0.25 -3 nan True"
    assert str(WmauditError(f"x: {np.float64(1.5)!r}, expected {np.uint8(2)!r}")) == "x: 1.5, expected 2"
    # A user's sample_state that raises with NumPy scalars in its message: plain numbers on stderr.
    raising = ("    rng = np.random.default_rng(seed)\n",
               "    raise ValueError(f'seed {np.int64(seed)!r} gives x = {np.float64(0.5)!r}')\n")
    path = users_module(tmp_path / "mine", module_names, module=(raising,))
    status, _, err = check(path, capsys)
    assert status == 2 and err.count("\n") == 1 and "raised ValueError: seed 0 gives x = 0.5" in err, err
    assert "np." not in err


def test_nan_predictions_the_check_cannot_see_name_the_capacity_and_seed(tmp_path: Path, module_names: list[str],
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """A predictor that is finite on the check's dummy batch but not on the run's batches: the
    run stops at the calibrator with one line naming the capacity and checkpoint seed, exit 2."""
    nan_on_big_batches = (PREDICTOR_OUT, PREDICTOR_OUT.replace("return ", "out = ")
                          + '\n            return out * float("nan") if z.shape[0] > 8 else out')
    path = users_module(tmp_path / "mine", module_names, module=(nan_on_big_batches,))
    assert check(path, capsys)[0] == 0
    assert main(["-q", "develop", str(path), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "models.medium: checkpoint seed 0 (" in err, err
    assert "predicts a non-finite latent for 60 of 60 calibration rows; lower models.learning_rate" in err, err


def test_wmaudit_bank_imports_a_users_environment_from_plugin_path(tmp_path: Path, module_names: list[str],
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = users_module(tmp_path / "code", module_names)
    name = module_names[-1]
    args = ["bank", f"{name}:ADAPTER", "--states", "2", "--shards", "1", "--seed", "1"]
    assert main([*args, "--out", str(tmp_path / "nowhere")]) == 2
    assert "pass --plugin-path DIR" in capsys.readouterr().err and not (tmp_path / "nowhere").exists()
    assert main([*args, "--out", str(tmp_path / "bank"), "--plugin-path", str(path.parent)]) == 0
    assert (tmp_path / "bank" / "shard-00000.json").is_file()
