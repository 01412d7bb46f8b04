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
"""

from selfplay.league.config import LeagueConfig, LeagueError
from selfplay.league.controller import run_league
from selfplay.league.training import train_team
from selfplay.teamview.match import MatchResult, play_match
from selfplay.teamview.opponents import load_snapshot
from selfplay.teamview.snapshots import list_snapshots
from selfplay.teamview.training import TrainingConfig

__all__ = ["LeagueConfig", "LeagueError", "MatchResult", "TrainingConfig", "list_snapshots", "load_snapshot",
           "play_match", "run_league", "train_team"]
