"""Bad input is refused with a ValueError or TypeError that names the argument."""

import numpy as np
import pytest

import wmaudit

GOOD = np.arange(6.0)


@pytest.mark.parametrize(
    "call,error,words",
    [
        (lambda: wmaudit.bootstrap_clustered(np.array([1.0, np.nan]), seed=0), ValueError, "effects: contains a non-finite"),
        (lambda: wmaudit.bootstrap_clustered(np.array([1.0, np.inf]), seed=0), ValueError, "effects: contains a non-finite"),
        (lambda: wmaudit.bootstrap_clustered(np.zeros(0), seed=0), ValueError, "effects: is empty"),
        (lambda: wmaudit.bootstrap_clustered(np.zeros((2, 0, 3)), seed=0), ValueError, "effects: is empty"),
        (lambda: wmaudit.bootstrap_clustered(np.zeros((2, 3)), seed=0), ValueError, "effects: must be 1-D"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, reps=0, seed=0), ValueError, "reps: must be at least 1"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, reps=2.5, seed=0), TypeError, "reps: must be an integer"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=-1), ValueError, "seed: must lie in"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=1.0), TypeError, "seed: must be an integer"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=True), TypeError, "seed: must be an integer"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=2**128), ValueError, "seed: must lie in"),
        (lambda: wmaudit.bootstrap_clustered(GOOD.astype(bool), seed=0), TypeError, "effects: expected a real numeric"),
        (lambda: wmaudit.bootstrap_clustered(GOOD + 1j, seed=0), TypeError, "effects: expected a real numeric"),
        (lambda: wmaudit.bootstrap_clustered(["a", "b"], seed=0), TypeError, "effects: expected a real numeric"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=0, interval=(0.9, 0.1)), ValueError, "interval: low level"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=0, interval=(0.1, 1.5)), ValueError, "interval: quantile level"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=0, interval=0.95), ValueError, "interval: must be a pair"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=0, alpha=0.0), ValueError, "alpha: must lie in"),
        (lambda: wmaudit.bootstrap_clustered(GOOD, seed=0, family_size=0), ValueError, "family_size: must be at least 1"),
        (lambda: wmaudit.bootstrap_stratified([], seed=0), ValueError, "banks: is empty"),
        (lambda: wmaudit.bootstrap_stratified(GOOD, seed=0), TypeError, "banks: must be a sequence"),
        (lambda: wmaudit.bootstrap_stratified([GOOD, np.array([np.nan])], seed=0), ValueError, "banks[1]: contains"),
        (lambda: wmaudit.bootstrap_crossed([np.zeros((2, 3)), np.zeros((3, 3))], seed=0), ValueError, "banks: every bank needs the same number of seeds"),
        (lambda: wmaudit.bootstrap_crossed([GOOD], seed=0), ValueError, "banks[0]: must be 2-D"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD], [7], 0.0, seed=0), ValueError, "counts[0]: 7 exceeds the 6 rows"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD[:5]], [1], 0.0, seed=0), ValueError, "cost_full[0]: has 5 rows"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD], [1, 2], 0.0, seed=0), ValueError, "counts: cost_medium, cost_full and counts"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD], [-1], 0.0, seed=0), ValueError, "counts[0]: must be at least 0"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD], [1], float("nan"), seed=0), ValueError, "candidate_cost: must be finite"),
        (lambda: wmaudit.matched_count_benchmark([GOOD], [GOOD], [1], 0.0, draws=0, seed=0), ValueError, "draws: must be at least 1"),
        (lambda: wmaudit.matched_count_benchmark([np.array([np.inf])], [GOOD[:1]], [1], 0.0, seed=0), ValueError, "cost_medium[0]: contains"),
        (lambda: wmaudit.replay_thresholds(np.zeros(3, dtype=np.float64), "0.5"), TypeError, "scores: must be float32"),
        (lambda: wmaudit.replay_thresholds(np.zeros((3, 1), dtype=np.float32), "0.5"), ValueError, "scores: must be 1-D"),
        (lambda: wmaudit.replay_thresholds(np.array([np.nan], dtype=np.float32), "0.5"), ValueError, "scores: contains a non-finite"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), "abc"), ValueError, "thresholds: 'abc' is not a threshold"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), "nan"), ValueError, "thresholds: 'nan' is not a threshold"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), ["0.1", "x"]), ValueError, "thresholds[1]: 'x' is not a threshold"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), ["0.1"]), ValueError, "thresholds: has 1 entries"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), 0.5), TypeError, "thresholds: thresholds are serialized strings"),
        (lambda: wmaudit.replay_thresholds(np.zeros(2, dtype=np.float32), [0.5, "1"]), TypeError, "thresholds[0]: thresholds are serialized"),
        (lambda: wmaudit.replay_divergence(np.zeros(2, dtype=np.float32), "  "), ValueError, "thresholds: '  ' is not a threshold"),
        (lambda: wmaudit.mask_digest(np.array([0, 1])), TypeError, "mask: must be a boolean array"),
        (lambda: wmaudit.serialize_threshold(float("nan")), ValueError, "threshold cannot be NaN"),
    ],
)
def test_bad_input_names_the_argument(call, error, words):
    with pytest.raises(error) as info:
        call()
    assert words in str(info.value)


def test_non_contiguous_and_narrow_inputs_are_converted_explicitly():
    effects = np.arange(40.0).reshape(8, 5)[:, 1]  # strided view
    a = wmaudit.bootstrap_clustered(effects, reps=50, seed=3)
    b = wmaudit.bootstrap_clustered(np.ascontiguousarray(effects), reps=50, seed=3)
    np.testing.assert_array_equal(a.bootstrap_distribution, b.bootstrap_distribution)
    c = wmaudit.bootstrap_clustered(effects.astype(np.float32), reps=50, seed=3)
    np.testing.assert_array_equal(a.bootstrap_distribution, c.bootstrap_distribution)
    d = wmaudit.bootstrap_clustered(list(map(int, effects)), reps=50, seed=3)
    np.testing.assert_array_equal(a.bootstrap_distribution, d.bootstrap_distribution)
    scores = np.arange(10, dtype=np.float32)[::2]
    np.testing.assert_array_equal(wmaudit.replay_thresholds(scores, "3"), [False, False, True, True, True])


def test_every_error_raised_on_purpose_is_a_wmaudit_error() -> None:
    """No module raises a bare built-in exception: what wmaudit refuses is a WmauditError (and
    still the built-in kind, so ``except ValueError`` works); only AssertionError marks a bug."""
    import ast
    import builtins
    from pathlib import Path

    root = Path(wmaudit.__file__).parent
    builtin_errors = {name for name in dir(builtins) if isinstance(getattr(builtins, name), type)
                      and issubclass(getattr(builtins, name), BaseException)} - {"AssertionError", "NotImplementedError"}
    protocol_methods = {"__getitem__", "__getattr__", "__next__"}  # KeyError etc. are their contract
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text())
        exempt = {id(n) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef) and f.name in protocol_methods
                  for n in ast.walk(f)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and isinstance(node.exc.func, ast.Name) \
                    and node.exc.func.id in builtin_errors and id(node) not in exempt:
                found.append(f"{path.relative_to(root)}:{node.lineno} raises {node.exc.func.id}")
    assert not found, "\n".join(found)
