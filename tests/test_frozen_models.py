"""Frozen models as they are: a protocol names a user's loader and weights files instead of an
architecture (``wmaudit/examples/byo_frozen.py`` + ``byo-frozen.toml``). wmaudit trains nothing,
runs no encoder and renders nothing for them; the weights are read as data, copied into the run,
sealed and re-checked before the audit; the latency ledger times the user's own ``predict``; a
loader that returns the wrong thing is one line naming the capacity, checkpoint and loader, exit 2;
``verify`` never imports the user's modules."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("safetensors")
pytest.importorskip("sklearn")

import wmaudit
from wmaudit.cli import main
from wmaudit.errors import WmauditError
from wmaudit.models.frozen import FrozenModelError, read_weights
from wmaudit.pipeline.run import run
from wmaudit.protocol import ProtocolError, load_protocol
from wmaudit.seal import SealError, check_seal

EXAMPLES = Path(wmaudit.__file__).parent / "examples"
PROTOCOL = EXAMPLES / "byo-frozen.toml"
WEIGHTS = EXAMPLES / "byo-frozen-weights"
MEDIUM_LOADER = 'frozen = "wmaudit.examples.byo_frozen:load_medium"'

LOADERS = '''
import numpy as np
from wmaudit.examples.byo_frozen import load_medium

CALLS = []  # (checkpoint, states in the call) of every predict


class Wrapped:
    def __init__(self, inner, mode, checkpoint):
        self.inner, self.mode, self.checkpoint = inner, mode, checkpoint

    def predict(self, observations, actions):
        CALLS.append((self.checkpoint, actions.shape[0]))
        out = self.inner.predict(observations, actions)
        if self.mode == "shape":
            return out[:, :, :3]
        if self.mode == "nan":
            out = out.copy()
            out[1, 2, 0] = np.nan
            return out
        if self.mode == "float32":
            return out.astype(np.float32)
        if self.mode == "list":
            return out.tolist()
        if self.mode == "raises":
            raise RuntimeError("my model broke")
        return out


def counting(weights, spec):
    return Wrapped(load_medium(weights, spec), "ok", spec.checkpoint)


def wrong_shape(weights, spec):
    return Wrapped(load_medium(weights, spec), "shape", spec.checkpoint)


def nan(weights, spec):
    return Wrapped(load_medium(weights, spec), "nan", spec.checkpoint)


def float32(weights, spec):
    return Wrapped(load_medium(weights, spec), "float32", spec.checkpoint)


def a_list(weights, spec):
    return Wrapped(load_medium(weights, spec), "list", spec.checkpoint)


def raises(weights, spec):
    return Wrapped(load_medium(weights, spec), "raises", spec.checkpoint)


def no_predict(weights, spec):
    return object()


class FromFrames:
    """The example's Medium behind a frame reader: the puck's position from the red disc's
    centroid, its velocity from the blue trace half a second behind it (byo.render)."""

    def __init__(self, inner):
        self.inner = inner

    def predict(self, frames, actions):
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise TypeError(f"expected (N, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
        size = frames.shape[1]
        ys, xs = np.mgrid[0:size, 0:size] * (10.0 / size)

        def centroid(mask, fallback):
            count = mask.sum((1, 2))
            at = np.stack([(mask * xs).sum((1, 2)), (mask * ys).sum((1, 2))], -1) / np.maximum(count, 1)[:, None]
            return np.where(count[:, None] > 0, at, fallback)

        red = (frames[..., 0] == 220) & (frames[..., 2] == 40)
        blue = (frames[..., 2] == 220) & (frames[..., 0] == 40)
        position = centroid(red, np.zeros((len(frames), 2)))
        velocity = (position - centroid(blue, position)) / 0.5
        return self.inner.predict(np.concatenate([position, velocity], -1), actions)


def frames_medium(weights, spec):
    from wmaudit.examples.byo_frozen import LinearPuck

    assert spec.observation == "frames"
    return FromFrames(LinearPuck("medium", weights["coef"], weights["intercept"], int(weights["horizon"])))
'''


@pytest.fixture(scope="module")
def loaders(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """A module of test loaders wrapping the example's Medium, importable as ``frozen_test_loaders``."""
    folder = tmp_path_factory.mktemp("loaders")
    (folder / "frozen_test_loaders.py").write_text(LOADERS)
    sys.path.insert(0, str(folder))
    import importlib

    module = importlib.import_module("frozen_test_loaders")
    try:
        yield module
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("frozen_test_loaders", None)


def example_copy(folder: Path, old: str | None = None, new: str | None = None) -> Path:
    """The example protocol and its weights folder copied into ``folder`` (the protocol's text
    with ``old`` replaced by ``new``)."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copytree(WEIGHTS, folder / WEIGHTS.name)
    text = PROTOCOL.read_text()
    if old is not None:
        assert old in text
        text = text.replace(old, new or "", 1)
    path = folder / "byo-frozen.toml"
    path.write_text(text)
    return path


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    status = main(list(args))
    return status, capsys.readouterr().err


@pytest.fixture(scope="module")
def example_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """The example run from the shipped protocol, through `wmaudit run` and `wmaudit verify`."""
    out = tmp_path_factory.mktemp("frozen") / "run"
    start = time.perf_counter()
    assert main(["--quiet", "run", str(PROTOCOL), "--out", str(out)]) == 0
    assert main(["verify", str(out / "release" / "manifest.json")]) == 0
    return out, time.perf_counter() - start


def test_the_example_runs_every_stage_and_verifies_in_well_under_two_minutes(example_run: tuple[Path, float]) -> None:
    out, seconds = example_run
    assert seconds < 120, f"the frozen-model example took {seconds:.0f} s through verify (done means under two minutes)"
    assert wmaudit.verify(out / "release" / "manifest.json").ok
    develop = json.loads((out / "develop" / "develop.json").read_text())
    assert develop["encoder"] is None
    # nothing trained, no encoder, no PCA, nothing rendered or encoded
    assert not (out / "develop" / "models").exists() and not (out / "develop" / "pca.json").exists()
    projection = json.loads((out / "develop" / "projection.json").read_text())  # of the state features: 4 + 5 × 2
    assert projection["dim"] == 14 and develop["routers"] == ["prediction-router", "task-only-router",
                                                                "current-state-actions-router"]
    assert not any((out / "banks" / "byo-puck" / "features").glob("*.npy"))
    assert not any((out / "audit-banks" / "byo-puck" / "features").glob("*.npy"))
    medium, full = develop["models"]
    assert (medium["capacity"], full["capacity"]) == ("medium", "full")
    assert medium["architecture"] == "wmaudit.examples.byo_frozen:load_medium" and medium["training"] == []
    assert (medium["parameters"], full["parameters"]) == (20, 272)  # what the loaders' objects report
    assert not medium["frozen"]["calibrate"] and full["frozen"]["calibrate"]
    assert sorted((out / "develop" / "calibrators").iterdir()) == [out / "develop" / "calibrators" / f"full-{s}.json"
                                                                   for s in (0, 1)]
    from wmaudit._files import sha256_file

    seal = json.loads((out / "seal.json").read_text())
    sealed = {a["name"]: a["sha256"] for a in seal["artifacts"]}
    for model in (medium, full):
        for entry in model["frozen"]["weights"]:
            shipped = sha256_file(EXAMPLES / entry["path"])
            assert entry["sha256"] == shipped == sealed[f"weights/{entry['path']}"]
    results = json.loads((out / "infer" / "results.json").read_text())
    assert [m["frozen"]["loader"] for m in results["models"]] == [medium["architecture"], full["architecture"]]
    report = (out / "report" / "report.md").read_text()
    assert "frozen: wmaudit.examples.byo_frozen:load_full" in report and "`byo-frozen-weights/full-1.safetensors`" in report
    # the cascade informs decisions: both models far below a random candidate, Full below Medium
    quality = json.loads((out / "audit" / "audit.json").read_text())["model_quality"]
    for checkpoint in quality["per_checkpoint"]:
        assert checkpoint["full"]["regret"] < checkpoint["medium"]["regret"] < 0.5 * quality["random_candidate_regret"]


def test_the_latency_ledger_has_the_frozen_models_components(example_run: tuple[Path, float]) -> None:
    out, _ = example_run
    from wmaudit.latency import Ledger

    ledger = Ledger.load(out / "develop" / "latency.json")
    protocol = load_protocol(PROTOCOL)
    for capacity in ("medium", "full"):
        for seed in protocol.checkpoint_seeds:
            c = ledger.components[f"{capacity}/{seed}"]
            assert c.median_ms > 0 and c.p90_ms >= c.median_ms
            assert (c.warmups, c.rounds, c.repeats, c.queries) == (2, 2, 5, 8)
            assert len(c.round_medians_ms) == 2
    develop = json.loads((out / "develop" / "develop.json").read_text())
    assert develop["latency"]["0"]["medium"] == ledger.components["medium/0"].median_ms


def test_the_ledger_times_the_users_own_predict_calls(tmp_path: Path, loaders: object) -> None:
    path = example_copy(tmp_path / "p", MEDIUM_LOADER, 'frozen = "frozen_test_loaders:counting"')
    loaders.CALLS.clear()  # type: ignore[attr-defined]
    run(path, tmp_path / "run", until="develop", quiet=True)
    single = Counter(checkpoint for checkpoint, states in loaders.CALLS if states == 1)  # type: ignore[attr-defined]
    # one state per timed call: warm-ups + rounds × repeats of the ledger, per checkpoint; banks are predicted batched
    assert single == {0: 2 + 2 * 5, 1: 2 + 2 * 5}
    assert Counter(states for _, states in loaders.CALLS if states > 1) == {72: 2}  # type: ignore[attr-defined]


def test_a_frozen_model_may_observe_frames_which_are_then_rendered_and_nothing_encoded(tmp_path: Path,
                                                                                        loaders: object) -> None:
    path = example_copy(tmp_path / "p", f'{MEDIUM_LOADER}, observation = "state"',
                        'frozen = "frozen_test_loaders:frames_medium", observation = "frames"')
    path.write_text(path.read_text().replace('fit = ["current-state-actions-router"]', "fit = []"))
    out = run(path, tmp_path / "run", quiet=True)
    assert wmaudit.verify(out / "release" / "manifest.json").ok
    for banks in ("banks", "audit-banks"):
        cached = sorted(p.name for p in (out / banks / "byo-puck" / "features").glob("*.npy"))
        assert cached and all(name.endswith(".frames.npy") for name in cached), cached  # frames kept, nothing encoded
    frames = np.load(out / "banks" / "byo-puck" / "features" / "shard-00000.frames.npy")
    assert frames.shape == (24, 64, 64, 3) and frames.dtype == np.uint8
    develop = json.loads((out / "develop" / "develop.json").read_text())
    assert develop["encoder"] is None and develop["models"][0]["frozen"]["observation"] == "frames"
    assert "parameters" not in develop["models"][0]  # the loader's object does not report them: not recorded
    report = (out / "report" / "report.md").read_text()
    assert "| Medium | frozen: frozen_test_loaders:frames_medium | not reported | not reported | 0, 1 |" in report
    quality = json.loads((out / "audit" / "audit.json").read_text())["model_quality"]
    for checkpoint in quality["per_checkpoint"]:  # read from frames, Medium still informs decisions
        assert checkpoint["medium"]["regret"] < 0.5 * quality["random_candidate_regret"]


@pytest.mark.parametrize(("loader", "words"), [
    ("wrong_shape", "returned consequences of shape (72, 5, 3); the adapter's consequence space needs (72, 5, 4) "
                    "(states, candidates, fields dx, dy, vx, vy)"),
    ("nan", "returned 1 non-finite consequence(s), the first nan at state 1, candidate 2, field 'dx'; every consequence "
            "must be finite"),
    ("float32", "returned consequences of dtype float32; the adapter's consequence space is float64 (return "
                ".astype(np.float64))"),
    ("a_list", "returned a list, not a NumPy array"),
    ("raises", "predict raised RuntimeError: my model broke"),
    ("no_predict", "returned a object with no predict(observations, actions) method"),
])
def test_a_loader_that_returns_the_wrong_thing_is_one_line_naming_it(tmp_path: Path, loaders: object, loader: str,
                                                                      words: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = example_copy(tmp_path / "p", MEDIUM_LOADER, f'frozen = "frozen_test_loaders:{loader}"')
    status, err = cli(capsys, "--quiet", "run", str(path), "--out", str(tmp_path / "run"))
    assert status == 2, err
    line = err.strip()
    assert "\n" not in line and "internal error" not in line and "np.float64(" not in line
    assert f"medium checkpoint 0: frozen_test_loaders:{loader}" in line, line
    assert words in line, line
    assert not (tmp_path / "run" / "develop").exists() and not (tmp_path / "run" / "seal.json").exists()


def test_weights_changed_after_the_seal_are_refused_naming_the_file(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = example_copy(tmp_path / "p")
    out = tmp_path / "run"
    assert main(["--quiet", "run", str(path), "--out", str(out), "--until", "seal"]) == 0
    rel = "byo-frozen-weights/full-1.safetensors"
    seal = json.loads((out / "seal.json").read_text())
    assert f"weights/{rel}" in {a["name"] for a in seal["artifacts"]}
    original, copy = path.parent / rel, out / "weights" / rel
    data = original.read_bytes()

    # the run's sealed copy changed: the seal names it
    copy.write_bytes(data + b" ")
    with pytest.raises(SealError, match=f"artifact weights/{rel} \\(weights/{rel}\\) changed since the seal"):
        check_seal(out / "seal.json")
    # the user's file changed under a run that copied it: refused before anything runs, naming it
    copy.write_bytes(data)
    original.write_bytes(data + b" ")
    status, err = cli(capsys, "--quiet", "run", str(path), "--out", str(out))
    assert status == 2 and "\n" not in err.strip()
    assert f"models.full.weights: {original} changed since this run directory copied it" in err, err
    # both changed alike (new weights dropped into the sealed run): the seal refuses the audit
    copy.write_bytes(data + b" ")
    status, err = cli(capsys, "--quiet", "run", str(path), "--out", str(out))
    assert status == 2 and "\n" not in err.strip()
    assert f"weights/{rel}) changed since the seal" in err, err
    assert not (out / "audit").exists() and not (out / "audit-banks").exists()
    # restored: the audit goes on under the seal
    original.write_bytes(data)
    copy.write_bytes(data)
    assert main(["--quiet", "run", str(path), "--out", str(out), "--until", "audit"]) == 0


def test_the_audit_refuses_weights_that_are_not_the_developments(tmp_path: Path) -> None:
    """Even a seal rewritten around new weights does not get them audited: the development
    recorded what it used, and the audit compares before loading."""
    from wmaudit.pipeline.audit import Frozen
    from wmaudit.examples.byo import ADAPTER

    path = example_copy(tmp_path / "p")
    out = tmp_path / "run"
    run(path, out, until="seal", quiet=True)
    seal = json.loads((out / "seal.json").read_text())
    hashes = {a["name"]: a["sha256"] for a in seal["artifacts"]}
    hashes["weights/byo-frozen-weights/medium-0.npz"] = "0" * 64
    develop = json.loads((out / "develop" / "develop.json").read_text())
    frozen = Frozen(out / "develop", hashes, develop["routers"], None, None, protocol=load_protocol(out / "protocol.toml"),
                    weights_root=out / "weights", develop=develop)
    with pytest.raises(WmauditError, match="models.medium.weights of checkpoint 0 is not the file the development used"):
        frozen.view(ADAPTER, "medium", 0, [], [], [])


def test_weights_are_read_as_data_and_pickles_are_refused(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")

    torch.save(torch.nn.Sequential(torch.nn.Linear(2, 2)), tmp_path / "model.pt")  # a whole module, pickled
    with pytest.raises(FrozenModelError, match=r"model.pt is a pickle that torch.load\(weights_only=True\) refuses") as err:
        read_weights(tmp_path / "model.pt")
    assert "\n" not in str(err.value) and "np.savez or safetensors.numpy.save_file" in str(err.value)
    np.savez(tmp_path / "objects.npz", coef=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FrozenModelError, match="objects.npz is a pickle or holds pickled objects"):
        read_weights(tmp_path / "objects.npz")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(FrozenModelError, match="junk.safetensors is not a safetensors file"):
        read_weights(tmp_path / "junk.safetensors")
    # a state dict of tensors is data: read, nested names flattened
    torch.save({"encoder": {"weight": torch.ones(2, 3)}, "scale": 2.0}, tmp_path / "state.pt")
    arrays = read_weights(tmp_path / "state.pt")
    assert sorted(arrays) == ["encoder.weight", "scale"] and arrays["encoder.weight"].shape == (2, 3)
    arrays = read_weights(WEIGHTS / "medium-0.npz", sha256=None)
    with pytest.raises(FrozenModelError, match="changed since it was recorded"):
        read_weights(WEIGHTS / "medium-0.npz", sha256="0" * 64)


def test_a_pickle_only_pt_file_in_a_protocol_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    torch = pytest.importorskip("torch")
    path = example_copy(tmp_path / "p", '"byo-frozen-weights/medium-0.npz", "byo-frozen-weights/medium-1.npz"',
                        '"byo-frozen-weights/medium.pt"')
    torch.save(torch.nn.Linear(2, 2), path.parent / "byo-frozen-weights" / "medium.pt")
    status, err = cli(capsys, "--quiet", "run", str(path), "--out", str(tmp_path / "run"))
    assert status == 2 and "\n" not in err.strip() and "internal error" not in err
    assert "medium.pt is a pickle that torch.load(weights_only=True) refuses" in err, err
    assert not (tmp_path / "run" / "develop").exists()


@pytest.mark.parametrize(("declared", "words"), [
    ("/etc/medium.npz", "must be a relative path below the protocol file's directory"),
    ("../medium.npz", "must be a relative path below the protocol file's directory"),
    ("byo-frozen-weights/medium.pkl", "is not a .safetensors, .npz, .pt, .pth file"),
])
def test_weights_paths_must_be_relative_and_inside(tmp_path: Path, declared: str, words: str) -> None:
    path = example_copy(tmp_path / "p", '"byo-frozen-weights/medium-0.npz", "byo-frozen-weights/medium-1.npz"',
                        f'"{declared}"')
    with pytest.raises(ProtocolError, match="models.medium.weights") as err:
        load_protocol(path)
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("kind", ["symlink", "directory", "missing", "linked folder"])
def test_weights_files_must_be_regular_files_reached_through_no_link(tmp_path: Path, kind: str,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = example_copy(tmp_path / "p")
    target = path.parent / "byo-frozen-weights" / "medium-1.npz"
    if kind == "symlink":
        shutil.move(target, tmp_path / "elsewhere.npz")
        target.symlink_to(tmp_path / "elsewhere.npz")
        words = f"{target} is a symbolic link"
    elif kind == "directory":
        target.unlink()
        target.mkdir()
        words = f"{target} is not a regular file"
    elif kind == "missing":
        target.unlink()
        words = f"{target} does not exist"
    else:
        folder = path.parent / "byo-frozen-weights"
        shutil.move(folder, tmp_path / "real-weights")
        folder.symlink_to(tmp_path / "real-weights")
        words = f"{folder} is a symbolic link"
    status, err = cli(capsys, "--quiet", "run", str(path), "--out", str(tmp_path / "run"))
    assert status == 2 and "\n" not in err.strip()
    assert f"{path}: models.medium.weights: {words}" in err, err
    assert not (tmp_path / "run").exists()  # refused before anything is created


def test_a_mixed_cascade_is_refused_in_one_line(tmp_path: Path) -> None:
    path = example_copy(tmp_path / "p")
    text = path.read_text()
    start = text.index("full = {")
    text = text[:start] + 'full = { architecture = "wmaudit.examples.byo:predictor", width = 64, layers = 1 }' \
        + text[text.index("\n", start):]
    path.write_text(text)
    with pytest.raises(ProtocolError, match="models.full: medium is frozen and full is trained") as err:
        load_protocol(path)
    assert "\n" not in str(err.value)
    path.write_text(PROTOCOL.read_text().replace("[router]", '[encoder]\nname = "efficientnet-lite0"\npca_dim = 8\ninput_size = 64\n\n[router]'))
    with pytest.raises(ProtocolError, match=r"encoder.name: no capacity is trained"):
        load_protocol(path)


def test_frames_and_the_current_state_router_are_refused_together(tmp_path: Path) -> None:
    """With no latent, the current-state + actions router would project the simulator state; a
    cascade that observes frames must not be routed on it."""
    assert "current-state-actions-router" in load_protocol(PROTOCOL).score_routers  # observing the state: allowed
    path = example_copy(tmp_path / "p", f'{MEDIUM_LOADER}, observation = "state"',
                        'frozen = "frozen_test_loaders:frames_medium", observation = "frames"')
    with pytest.raises(ProtocolError, match="router: current-state-actions-router projects the current state") as err:
        load_protocol(path)
    assert "\n" not in str(err.value)


def test_the_shipped_weights_are_the_examples_own_fit(tmp_path: Path) -> None:
    from wmaudit.examples.byo_frozen import write_weights

    written = write_weights(tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in WEIGHTS.iterdir())
    for path in written:
        fitted, shipped = read_weights(path), read_weights(WEIGHTS / path.name)
        assert sorted(fitted) == sorted(shipped) == ["coef", "horizon", "intercept"]
        for name in fitted:
            assert fitted[name].dtype == shipped[name].dtype and np.array_equal(fitted[name], shipped[name]), (path, name)


def test_verify_never_imports_the_users_modules(example_run: tuple[Path, float]) -> None:
    out, _ = example_run
    script = textwrap.dedent(f"""
        import sys
        for name in ("wmaudit.examples.byo", "wmaudit.examples.byo_frozen"):
            sys.modules[name] = None  # any import of them fails
        import wmaudit
        report = wmaudit.verify({str(out / 'release' / 'manifest.json')!r})
        assert not [m for m, v in sys.modules.items() if v is not None and m.startswith("wmaudit.examples.")]
        print(report.ok)
    """)
    done = subprocess.run([sys.executable, "-c", script], check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
