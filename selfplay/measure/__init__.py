"""The measurement core: every strength figure of the tool is played, scored and bounded here.

* :mod:`~selfplay.measure.games`: :func:`play_games` plays a set of games between two players from the seats
  asked for on given seeds, one :class:`Game` each; :func:`outcome` is the one tie rule (a win 1, a tie ½, a
  loss 0, the winner being the scenario's), :func:`score` the win share and mean margin of a set of games.
* :mod:`~selfplay.measure.intervals`: the one interval family: :func:`t_interval` over independent units
  (episodes of one pairing, or runs) and :func:`run_bootstrap`, a cluster bootstrap whose unit is the run.
* :mod:`~selfplay.measure.skill`: the one OpenSkill (Plackett–Luce) update of a two-player game.
* :mod:`~selfplay.measure.threads`: the one torch thread rule of every tool that plays or trains.

docs/guide.md#how-games-are-scored states the rules for users. This package sits between the team view and the
league (``tests/test_layout.py``).
"""

from selfplay.measure.games import TIE, Game, outcome, play_games, score
from selfplay.measure.intervals import cluster_bootstrap, paired_t_interval, run_bootstrap, t_interval
from selfplay.measure.skill import rank_pair, rate_against_fixed, update_pair
from selfplay.measure.threads import TORCH_THREADS, pinned_threads

__all__ = ["TIE", "TORCH_THREADS", "Game", "cluster_bootstrap", "outcome", "paired_t_interval", "pinned_threads",
           "play_games", "rank_pair", "rate_against_fixed", "run_bootstrap", "score", "t_interval", "update_pair"]
