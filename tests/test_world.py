"""The environment registry: built-in entries are plain data that agree with the parts they name,
import no simulator or torch, and resolve by short name or ``module:object``; a user's entry (or
bare adapter) resolves through the same door."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from wmaudit.plugins import PluginError
from wmaudit.world import Regime, World, WorldError, builtin_names, builtin_world, load_world

HEAVY = ("torch", "sklearn", "pybullet", "pymunk", "gym_pusht", "gymnasium", "timm")


def test_the_built_in_environments_are_the_folders_under_world():
    assert {"pusht", "pybullet"} <= set(builtin_names())
    for name, reference in builtin_names().items():
        assert reference == f"wmaudit.world.{name}:WORLD"
        assert builtin_world(name) is builtin_world(reference) is load_world(name)
        assert load_world(name).name == name  # its bank (without regimes) and its presets go by the folder's name
    assert builtin_world("wmaudit.examples.byo:WORLD") is None  # a user's: never imported by the registry's lookup


@pytest.mark.parametrize("name", ["pusht", "pybullet"])
def test_an_entry_agrees_with_the_adapter_and_family_it_names(name):
    world = load_world(name)
    adapter, family = world.load_adapter(), world.load_tasks()
    assert adapter.environment == world.name and adapter.family is family
    assert (family.name, len(family.tasks)) == (world.task_family, world.task_count)
    for regime in world.regimes:
        assert np.array_equal(adapter.context(regime.name), np.array(regime.descriptor))
    from wmaudit.models.predictors import preset_spec

    for capacity in ("medium", "full"):
        spec = preset_spec(name, capacity, action_dim=adapter.action_feature_dim, context_dim=adapter.context_dim)
        assert (spec.architecture, spec.width, spec.layers, spec.heads) == tuple(vars(world.presets[capacity]).values())


def test_pybullet_regimes_keep_their_bank_names_and_horizons():
    world = load_world("pybullet")
    assert world.banks(["in-distribution", "horizon+velocity"]) == [("in-distribution", "in-distribution"),
                                                                     ("horizon-velocity", "horizon+velocity")]
    assert [world.bank_horizon(r, 40) for r in ("in-distribution", "all-three")] == [20, 32]
    assert load_world("pusht").banks([]) == [("pusht", None)] and load_world("pusht").bank_horizon(None, 40) == 40


@pytest.mark.parametrize("module", ["wmaudit.world.pusht", "wmaudit.world.pybullet", "wmaudit.protocol"])
def test_entries_import_no_simulator_and_no_torch(module):
    script = (f"import sys, {module}\n"
              "from wmaudit.world import load_world\n"
              "[load_world(n).regimes for n in ('pusht', 'pybullet')]\n"
              f"print([m for m in {HEAVY!r} if m in sys.modules])\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=120)
    assert done.stdout.strip() == "[]"


def test_a_users_entry_and_a_bare_adapter_resolve_through_the_same_door():
    pytest.importorskip("gymnasium")
    from wmaudit.examples import byo

    world = load_world("wmaudit.examples.byo:WORLD")
    assert world is byo.WORLD and [b for b, _ in world.banks(["low-drag", "high-drag"])] == ["low-drag", "high-drag"]
    assert world.bank_horizon("high-drag", 20) == 24 and world.load_adapter().context_dim == 1
    bare = load_world("wmaudit.examples.byo:ADAPTER")
    assert isinstance(bare, World) and bare.name == "byo-puck" and bare.regimes == () and bare.load_adapter() is byo.ADAPTER
    with pytest.raises(WorldError, match="environment.regimes: byo-puck has no regimes"):
        bare.banks(["low-drag"])
    with pytest.raises(WorldError, match="environment.regimes: 'calm' is not a regime of byo-puck"):
        world.banks(["calm"])


def test_an_entry_is_checked_when_it_is_made():
    with pytest.raises(WorldError, match="regimes: toy names a regime .or bank. twice"):
        World(name="toy", adapter="m:A", regimes=(Regime("a+b"), Regime("a-b")))
    with pytest.raises(WorldError, match="task_family: toy declares 'toy-3' without its tasks and task_count"):
        World(name="toy", adapter="m:A", task_family="toy-3")


def test_names_that_resolve_to_nothing_usable_are_one_line_errors():
    with pytest.raises(WorldError, match="environment.name: 'mujoco' is not a registered environment"):
        load_world("mujoco")
    with pytest.raises(PluginError, match="environment.name: 'wmaudit.examples.byo:TASKS' is a TaskFamily"):
        pytest.importorskip("gymnasium")
        load_world("wmaudit.examples.byo:TASKS")
