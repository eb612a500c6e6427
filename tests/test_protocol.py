"""Declared protocols: the shipped files validate; bad ones name the file and the key."""

import subprocess
import sys
from pathlib import Path

import pytest

from wmaudit.protocol import ProtocolError, load_protocol

AUDIT = Path(__file__).resolve().parents[1] / "audit"
SHIPPED = ["pusht-demo.toml", "pusht-v106.toml", "pusht-v107.toml", "pybullet-v104e.toml", "pybullet-v104e-cpu.toml"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_protocols_validate(name):
    protocol = load_protocol(AUDIT / name)
    assert protocol.id == name.removesuffix(".toml")


def test_family_sizes_give_the_protocols_upper_quantiles():
    assert load_protocol(AUDIT / "pusht-v106.toml").upper_level == 1 - 0.05 / 5
    v107 = load_protocol(AUDIT / "pusht-v107.toml")
    assert v107.upper_level == 0.95 and v107.bootstrap_seed == 107031 and v107.development_from == "pusht-v106"
    v104e = load_protocol(AUDIT / "pybullet-v104e.toml")
    assert v104e.upper_level == 1 - 0.05 / 4 and len(v104e.regimes) == 6 and v104e.scheme == "bank-stratified"


BAD = [
    ("unknown top-level key", lambda t: t + "\n[extra]\nx = 1\n", "extra: unknown key"),
    ("unknown nested key", lambda t: t.replace("horizon = 30", "horizon = 30\nbakend = 1"), "environment.bakend: unknown key"),
    ("missing key", lambda t: t.replace("horizon = 30\n", ""), "environment.horizon: missing"),
    ("wrong format", lambda t: t.replace("wmaudit-protocol/1", "wmaudit-protocol/2"), "protocol.format"),
    ("bad backend", lambda t: t.replace('backend = "rapier"', 'backend = "pybullet"'), "environment.backend: 'pybullet' is not one of"),
    ("bool for int", lambda t: t.replace("candidates = 5", "candidates = true"), "environment.candidates: must be an integer"),
    ("price not in grid", lambda t: t.replace("primary = 0.002", "primary = 0.003"), "prices.primary: 0.003 is not in prices.grid"),
    ("grid unsorted", lambda t: t.replace("grid = [0.0, 0.002", "grid = [0.002, 0.0"), "prices.grid: must be increasing"),
    ("audit overlaps development", lambda t: t.replace("audit = [5, 6]", "audit = [4, 5]"), "shards.audit: shard 4 is also a development shard"),
    ("too many development states", lambda t: t.replace("training_states = 380", "training_states = 900"), "shards.training_states"),
    ("regimes for pusht", lambda t: t.replace("horizon = 30", 'horizon = 30\nregimes = ["in-distribution"]'), "environment.regimes: pusht has no regimes"),
    ("wrong scheme", lambda t: t.replace('scheme = "state-clustered"', 'scheme = "bank-stratified"'), "inference.scheme"),
    ("interval reversed", lambda t: t.replace("interval = [0.025, 0.975]", "interval = [0.975, 0.025]"), "inference.interval"),
    ("unknown policy", lambda t: t.replace('reference = "fixed-medium"', 'reference = "oracle"'), "comparisons[0].reference: 'oracle' is not one of"),
    ("self comparison", lambda t: t.replace('reference = "fixed-medium"', 'reference = "prediction-router"'), "comparisons[0].reference: compares"),
    ("gate on unknown comparison", lambda t: t.replace('comparisons = ["prediction-vs-fixed-medium",', 'comparisons = ["nope",'), "gates[0].comparisons: 'nope'"),
    ("unknown gate kind", lambda t: t.replace('kind = "upper_below"', 'kind = "vibes"'), "gates[0].kind"),
    ("early stopping by name", lambda t: t.replace("early_stopping = true", 'early_stopping = "rows"'), "router.early_stopping: must be true (held-out rows"),
    ("early stopping as a number", lambda t: t.replace("early_stopping = true", "early_stopping = 1"), "router.early_stopping: must be true"),
    ("transformer without heads", lambda t: t.replace('medium = { architecture = "residual-mlp"', 'medium = { architecture = "token-transformer"'), "models.medium.heads: missing"),
    ("not toml", lambda t: t + "\n[[[broken", "not valid TOML"),
]


@pytest.mark.parametrize("case,change,words", BAD, ids=[b[0] for b in BAD])
def test_bad_protocols_name_file_and_key(tmp_path, case, change, words):
    path = tmp_path / "bad.toml"
    path.write_text(change((AUDIT / "pusht-demo.toml").read_text()))
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    message = str(info.value)
    assert message.startswith(str(path)) and words in message, message


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_protocols_keep_scikit_learns_row_early_stopping(name):
    assert load_protocol(AUDIT / name).router_early_stopping is True


@pytest.mark.parametrize(("declared", "parsed"), [("true", True), ("false", False), ('"states"', "states")])
def test_router_early_stopping_declares_rows_off_or_states(tmp_path, declared, parsed):
    path = tmp_path / "p.toml"
    path.write_text((AUDIT / "pusht-demo.toml").read_text().replace("early_stopping = true", f"early_stopping = {declared}"))
    assert load_protocol(path).router_early_stopping == parsed
    if parsed is not True:
        assert isinstance(load_protocol(path).router_early_stopping, type(parsed))


def test_protocol_check_cli(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "wmaudit.cli", "protocol", "check", *(AUDIT / n for n in SHIPPED)], capture_output=True, text=True)
    assert ok.returncode == 0 and sum(line.startswith("ok  ") for line in ok.stdout.splitlines()) == len(SHIPPED)
    bad = tmp_path / "bad.toml"
    bad.write_text("[protocol]\n")
    run = subprocess.run([sys.executable, "-m", "wmaudit.cli", "protocol", "check", str(bad)], capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and str(bad) in run.stderr


def test_the_cpu_variant_of_v104e_changes_only_its_declared_training_budget():
    import tomllib

    full, cpu = (tomllib.loads((AUDIT / f"{name}.toml").read_text()) for name in ("pybullet-v104e", "pybullet-v104e-cpu"))
    for table, key in (("protocol", "id"), ("protocol", "description"), ("models", "epochs"), ("router", "max_iter")):
        assert full[table].pop(key) != cpu[table].pop(key)
    assert full == cpu


def test_deeply_nested_toml_is_one_line_and_exit_2(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ProtocolError, match="not valid TOML") as info:
        load_protocol(deep)
    assert str(info.value).startswith(f"{deep}: ")
    run = subprocess.run([sys.executable, "-m", "wmaudit.cli", "protocol", "check", str(deep)], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith(f"wmaudit: error: {deep}: not valid TOML (nested too deeply")


def test_a_protocol_file_above_the_size_limit_is_refused_unread(tmp_path):
    from wmaudit.protocol import MAX_PROTOCOL_BYTES

    big = tmp_path / "big.toml"
    big.write_text((AUDIT / "pusht-demo.toml").read_text() + "#" * MAX_PROTOCOL_BYTES + "\n")
    with pytest.raises(ProtocolError, match=f"larger than the {MAX_PROTOCOL_BYTES}-byte limit") as info:
        load_protocol(big)
    assert str(info.value).startswith(f"{big}: ")


@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_a_protocol_path_that_is_no_regular_file_is_refused_without_blocking(tmp_path, kind):
    import os

    path = tmp_path / "protocol.toml"
    if kind == "fifo":
        os.mkfifo(path)  # a plain open would wait for a writer forever
    else:
        path.mkdir()
    run = subprocess.run([sys.executable, "-m", "wmaudit.cli", "protocol", "check", str(path)], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and run.stderr == f"wmaudit: error: {path}: cannot read (a {kind.replace('fifo', 'FIFO')}, not a regular file)\n"


def test_a_built_in_environment_is_named_by_its_short_name_or_its_registry_entry(tmp_path):
    text = (AUDIT / "pusht-demo.toml").read_text()
    path = tmp_path / "long.toml"
    path.write_text(text.replace('name = "pusht"', 'name = "wmaudit.world.pusht:WORLD"', 1))
    short, long = load_protocol(AUDIT / "pusht-demo.toml"), load_protocol(path)
    assert long.environment == "wmaudit.world.pusht:WORLD" and short.environment == "pusht"
    assert (long.task_count, long.scheme, long.regimes) == (short.task_count, short.scheme, short.regimes) == (39, "state-clustered", ())
    assert load_protocol(AUDIT / "pybullet-v104e.toml").task_count == 81


def test_a_users_environment_may_declare_regimes_and_the_stratified_scheme(tmp_path):
    byo = Path(__file__).parent / "protocols" / "byo-regimes.toml"
    protocol = load_protocol(byo)
    assert protocol.regimes == ("low-drag", "high-drag") and protocol.scheme == "bank-stratified" and protocol.task_count == 16
    bad = tmp_path / "bad.toml"
    bad.write_text(byo.read_text().replace('"high-drag"]', '"High Drag"]'))
    with pytest.raises(ProtocolError, match="environment.regimes: 'High Drag' must be lower-case"):
        load_protocol(bad)


def test_a_pybullet_protocol_names_its_regimes(tmp_path):
    path = tmp_path / "bad.toml"
    text = (AUDIT / "pybullet-v104e.toml").read_text()
    start = text.index("regimes = [")
    path.write_text(text[:start] + text[text.index("]", start) + 2:])
    with pytest.raises(ProtocolError, match="environment.regimes: a pybullet protocol names its regimes"):
        load_protocol(path)


def test_crlf_protocols_parse_as_before(tmp_path):
    crlf = tmp_path / "crlf.toml"
    crlf.write_bytes((AUDIT / "pusht-demo.toml").read_bytes().replace(b"\n", b"\r\n"))
    assert load_protocol(crlf).summary() == load_protocol(AUDIT / "pusht-demo.toml").summary()
