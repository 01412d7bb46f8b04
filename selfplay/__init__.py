"""Self-play for two-team games, built for the drone confrontation of ``docs/environment.md``.

The front door::

    import selfplay
    model = selfplay.train_team("red", opponent="intercept", steps=50_000, seed=0)  # what the league trains
    result = selfplay.play_match(model, "idle", seed=3)          # a MatchResult: winner, rewards, steps, facts
    rows = selfplay.run_league(selfplay.LeagueConfig(rounds=10), "runs/demo")
    red = selfplay.load_snapshot("runs/demo", "red")             # the latest round; list_snapshots(run) lists them

The folders are the layers; each imports only the ones below it (``tests/test_layout.py`` checks it):

1. :mod:`envs` (beside this package): the UAV physics and its PettingZoo env;
2. :mod:`selfplay.scenarios`: the two-team games (the drones, PettingZoo's MPE, your own);
3. :mod:`selfplay.teamview`: one team as a Gymnasium env, opponents, snapshots, matches, training envs;
4. :mod:`selfplay.league`: semi-static and simultaneous self-play and their metrics;
5. :mod:`selfplay.analysis`: the paper's grid, reports, figures, replays, ratings, evaluation.

:mod:`selfplay.cli` (the ``selfplay`` command, ``python -m selfplay``) sits above them all. The names above are
imported on first use, so ``import selfplay`` and the command's ``--help`` stay fast.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "LeagueConfig": "selfplay.league.config", "LeagueError": "selfplay.league.config",
    "run_league": "selfplay.league.controller", "train_team": "selfplay.league.training",
    "MatchResult": "selfplay.teamview.match", "play_match": "selfplay.teamview.match",
    "load_snapshot": "selfplay.teamview.opponents", "list_snapshots": "selfplay.teamview.snapshots",
    "TrainingConfig": "selfplay.teamview.training",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'selfplay' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
