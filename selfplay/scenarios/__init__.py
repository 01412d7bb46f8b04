"""Scenarios: the two-team PettingZoo envs the framework plays (layer 1, below the team view).

``get(name)`` returns a registered :class:`Scenario`, ``names()`` lists them, ``register(Scenario(...))``
adds a user's own. Built in: ``uav_confrontation_v0`` (the default, :mod:`selfplay.scenarios.uav`),
``mpe2_simple_tag`` and ``mpe2_simple_adversary`` (:mod:`selfplay.scenarios.mpe`). The registry and the
generic game over any ``ParallelEnv`` are in :mod:`selfplay.scenarios.registry`.
"""

from selfplay.scenarios.registry import (
    BUILT_IN_SCRIPTED,
    GENERIC_SCRIPTED,
    LEAGUE_DEFAULT_FIELDS,
    ParallelGame,
    Scenario,
    StepOutcome,
    TeamGame,
    TeamLayoutSpec,
    box_action,
    get,
    names,
    register,
    reward_winner,
    unregister,
)
from selfplay.scenarios import uav  # noqa: F401,I001  (registers the default first)
from selfplay.scenarios import mpe  # noqa: F401

DEFAULT_SCENARIO = "uav_confrontation_v0"

__all__ = ["BUILT_IN_SCRIPTED", "DEFAULT_SCENARIO", "GENERIC_SCRIPTED", "LEAGUE_DEFAULT_FIELDS", "ParallelGame", "Scenario", "StepOutcome", "TeamGame", "TeamLayoutSpec",
           "box_action", "get", "names", "register", "reward_winner", "unregister"]
