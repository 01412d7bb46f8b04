"""Layer 3, the league: semi-static and simultaneous self-play over the team view, and its metrics.

``selfplay league --rounds 100`` (or ``python -m selfplay.league``) runs the paper's experiment
(:mod:`selfplay.league.cli`); :mod:`selfplay.league.config` holds the run's configuration,
:mod:`selfplay.league.training` a team's training env and model, :mod:`selfplay.league.controller` the rounds,
:mod:`selfplay.league.checkpoint` the run's files, :mod:`selfplay.league.metrics` the metrics of a run's
``rounds.csv`` (``docs/environment.md#metrics``). This layer imports the team view and never the analysis above it.
"""

from selfplay.league.checkpoint import prepare_run_dir
from selfplay.league.cli import main
from selfplay.league.config import MODES, LeagueConfig, LeagueError
from selfplay.league.controller import DivergenceError, League, run_league
from selfplay.league.training import make_team_env, make_team_model, train_team
from selfplay.teamview.seeding import derive_seed

__all__ = ["MODES", "DivergenceError", "League", "LeagueConfig", "LeagueError", "derive_seed", "main",
           "make_team_env", "make_team_model", "prepare_run_dir", "run_league", "train_team"]
