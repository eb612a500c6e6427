"""PushT: gym-pusht's world on its public pymunk simulator (extra ``pusht``) or on wmaudit's
rapier2d replica, scored by the 39-task family. This module is the registry entry; it imports
neither simulator."""

from wmaudit.stats.bootstrap import CLUSTERED
from wmaudit.world.registry import Preset, World

WORLD = World(
    name="pusht",
    adapter="wmaudit.world.pusht.adapter:ADAPTER",
    backends=("rapier", "pymunk"),
    extras={"pymunk": "pusht"},
    task_family="pusht-39",
    tasks="wmaudit.world.pusht.tasks:FAMILY",
    task_count=39,
    schemes=(CLUSTERED,),
    presets={"medium": Preset("residual-mlp", 256, 2), "full": Preset("residual-mlp", 512, 3)},
    horizon=30,
)
