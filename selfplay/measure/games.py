"""Playing and scoring games: the one match loop and the one tie rule of every strength figure.

A *game* is one episode between two players on one seed. :func:`play_games` plays a set of them: ``player``
flies each of ``seats`` (the scenario's team names; default both) against ``opponent`` in the other seat, once
per seed, through :func:`selfplay.teamview.match.play_match` (the same episode loop the league evaluates with).
Each game is a :class:`Game` seen from the player's side.

The outcome of a game (:func:`outcome`) is the scenario's winner (``MatchResult.winner``: the scenario's
``outcome`` hook, by default the team with the higher summed reward) scored **1 for a win, ½ for a tie, 0 for a loss**, everywhere: head to head, exploitability,
tournaments, live ratings, strength curves and the evaluation helpers. Its margin is the player's summed reward
minus the opponent's. :func:`score` gives a set of games' win share (mean outcome) and mean margin.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["TIE", "Game", "Score", "game_of", "outcome", "play_games", "round_winner", "score"]

TIE = 0.5
"""What a tie is worth to either player (a win is 1, a loss 0)."""


def outcome(winner: str, team: str) -> float:
    """The outcome of a game for the player who flew ``team``: 1 if ``winner`` is that team, :data:`TIE` for
    ``"tie"``, else 0."""
    if winner == "tie":
        return TIE
    return 1.0 if winner == team else 0.0


@dataclass(frozen=True)
class Game:
    """One game seen from the player's side."""

    seat: str
    """The team the player flew."""
    opponent_seat: str
    """The team the opponent flew."""
    episode: int
    """The game's index in its seed list."""
    seed: int
    """The episode seed."""
    noise: float
    """The std of both teams' Gaussian action noise."""
    own_reward: float
    """The player's team's summed reward (the scenario's reported reward)."""
    other_reward: float
    """The opponent's summed reward."""
    winner: str
    """The scenario's winner: a team name or ``"tie"``."""
    steps: int
    """The episode's length."""
    facts: Mapping[str, Any] = field(default_factory=dict)
    """The scenario's per-episode facts (the drones: kills and arrivals per team)."""

    @property
    def outcome(self) -> float:
        """1, ½ or 0 for the player (:func:`outcome`)."""
        return outcome(self.winner, self.seat)

    @property
    def margin(self) -> float:
        """The player's summed reward minus the opponent's."""
        return self.own_reward - self.other_reward


def game_of(result: Any, seat: str, episode: int = 0) -> Game:
    """The :class:`Game` of a :class:`~selfplay.teamview.match.MatchResult` from the side of the player that
    flew ``seat``."""
    first, second = result.teams
    if seat not in (first, second):
        raise ValueError(f"seat {seat!r} is not one of the match's teams {result.teams}")
    other = second if seat == first else first
    return Game(seat=seat, opponent_seat=other, episode=int(episode), seed=int(result.seed), noise=float(result.noise),
                own_reward=float(result.rewards[seat]), other_reward=float(result.rewards[other]),
                winner=result.winner, steps=int(result.steps), facts=dict(result.facts))


def play_games(player: Any, opponent: Any, seeds: Sequence[int], *, seats: Sequence[str] | None = None,
               noise: float = 0.0, env_config: Any = None, scenario: Any = None,
               episodes: Sequence[int] | None = None) -> list[Game]:
    """Play ``player`` against ``opponent`` from each of ``seats``, one game per seed (module docstring).

    :param player, opponent: what :func:`~selfplay.teamview.match.play_match` takes (snapshot paths, loaded
        snapshots, SB3 models, scripted team names, anything with ``predict``); a path is loaded once.
    :param seeds: the episode seeds, the same in every seat (common random numbers).
    :param seats: the teams the player flies, in order; ``None``: both of the scenario's teams.
    :param noise: the std of both teams' evaluation action noise.
    :param env_config, scenario: as :func:`~selfplay.teamview.match.play_match` takes them (``None``: the
        snapshots').
    :param episodes: each seed's episode index (default ``0 .. len(seeds) - 1``), recorded in the games.
    :returns: the games, seat by seat, each seat's in seed order.
    :raises ValueError: for an unknown seat, ``episodes`` of another length than ``seeds``, or what
        ``play_match`` refuses.
    """
    from selfplay.teamview.match import load_player, match_env_config, play_match
    from selfplay.teamview.opponents import is_scripted_name

    def loaded(spec: Any) -> Any:
        return spec if is_scripted_name(spec) else load_player(spec)

    player, opponent = loaded(player), loaded(opponent)
    resolved, config = match_env_config({"player": player, "opponent": opponent}, env_config, scenario)
    teams = resolved.teams
    seats = tuple(teams if seats is None else seats)
    bad = [s for s in seats if s not in teams]
    if bad:
        raise ValueError(f"unknown seat {bad[0]!r}: the scenario {resolved.name!r} has teams {', '.join(teams)}")
    indices = list(range(len(seeds))) if episodes is None else [int(k) for k in episodes]
    if len(indices) != len(seeds):
        raise ValueError(f"episodes has {len(indices)} entries for {len(seeds)} seeds")
    games = []
    for seat in seats:
        first, second = (player, opponent) if seat == teams[0] else (opponent, player)
        for k, seed in zip(indices, seeds):
            result = play_match(first, second, config, seed=int(seed), noise=noise, scenario=resolved)
            games.append(game_of(result, seat, k))
    return games


@dataclass(frozen=True)
class Score:
    """A set of games from the player's side."""

    games: int
    win_share: float
    """The mean outcome (wins 1, ties ½)."""
    margin: float
    """The mean margin."""
    ties: int


def score(games: Sequence[Game]) -> Score:
    """The win share and mean margin of ``games``.

    :raises ValueError: for no games.
    """
    if not games:
        raise ValueError("no games to score")
    return Score(len(games), float(np.mean([g.outcome for g in games])), float(np.mean([g.margin for g in games])),
                 sum(g.winner == "tie" for g in games))


def round_winner(scenario: Any, results: Sequence[Any]) -> str:
    """The winner of a set of episodes between the same two teams (the league's evaluation of a round): for a
    scenario with the default outcome the team with the higher reward summed over the episodes; for one with an
    ``outcome`` hook the team with more points (its episodes' outcomes, a tie ½ each); equal: ``"tie"``.

    :raises ValueError: for no episodes.
    """
    if not results:
        raise ValueError("no episodes to decide a round")
    from selfplay.scenarios import reward_winner

    teams = scenario.teams
    if scenario.outcome is None:
        return reward_winner({team: sum(result.rewards[team] for result in results) for team in teams})
    return reward_winner({team: sum(outcome(result.winner, team) for result in results) for team in teams})
