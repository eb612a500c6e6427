"""The controlled PyBullet pushing world (extra ``pybullet``), six regimes (one bank each),
scored by the 81-task family. This module is the registry entry; it does not import PyBullet."""

from wmaudit.stats.bootstrap import STRATIFIED
from wmaudit.world.pybullet.regimes import REGIMES
from wmaudit.world.registry import Preset, Regime, World

WORLD = World(
    name="pybullet",
    adapter="wmaudit.world.pybullet.adapter:ADAPTER",
    backends=("pybullet",),
    extras={"pybullet": "pybullet"},
    task_family="pybullet-81",
    tasks="wmaudit.world.pybullet.tasks:FAMILY",
    task_count=81,
    schemes=(STRATIFIED,),
    regimes=tuple(Regime(r.name, tuple(float(v) for v in r.descriptor), r.horizon) for r in REGIMES.values()),
    presets={"medium": Preset("residual-transformer", 192, 2, 4), "full": Preset("residual-transformer", 384, 3, 6)},
    horizon=20,
)
