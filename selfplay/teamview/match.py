"""One match between two teams: the episode loop every part of the tool plays.

:func:`play_episode` is the loop itself: one team acts in its :class:`~selfplay.teamview.team_env.TeamEnv`, the
other is the frozen opponent inside it, and the result is a :class:`MatchResult` keyed by the scenario's own team
names. The league's evaluation, the evaluation helpers, the rating tournaments and the replays all play through it.

:func:`play_match` is the front door: give it two players (snapshot paths, loaded snapshots, SB3 models, scripted
team names, or anything with ``predict``), a seed and a noise level, and it builds the env, reading the env config
and the scenario from the snapshots when none is given::

    result = play_match("runs/demo/snapshots/red/round_010.safetensors", "idle", seed=3)
    result.winner, result.rewards["red"], result.facts["red_kills"]
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs.config import UAVConfig
from selfplay import scenarios
from selfplay.teamview.opponents import (UAV_SCRIPTED_TEAMS, FrozenPolicy, NoisyTeam, is_scripted_name,
                                         make_opponent, scripted_names)
from selfplay.teamview.search import SEARCH_NAME, search_team
from selfplay.teamview.seeding import derive_seed
from selfplay.teamview.team_env import TeamEnv

__all__ = ["MatchResult", "check_fits", "load_player", "match_env_config", "play_episode", "play_match",
           "resolve_player", "team_env"]

# what each stream of a match derives from its seed (derive_seed(seed, purpose))
_NOISE_FIRST, _NOISE_SECOND, _SCRIPTED_FIRST, _SCRIPTED_SECOND = 0, 1, 2, 3


@dataclass(frozen=True)
class MatchResult:
    """What one episode between two teams gave, keyed by the scenario's team names."""

    teams: tuple[str, str]
    """The scenario's two teams, the first being the one that acted in its own team view."""
    winner: str
    """The scenario's winner (:meth:`~selfplay.scenarios.Scenario.winner`; by default the team with the higher
    cumulative team reward), or ``"tie"``."""
    rewards: dict[str, float]
    """Each team's cumulative team reward (the scenario's reported reward, never a training transform)."""
    steps: int
    """The episode's length in env steps."""
    facts: dict[str, int | float] = field(default_factory=dict)
    """The scenario's per-episode facts (its ``fact_columns``; the drones: kills and arrivals per team)."""
    seed: int | None = None
    """The episode seed it was played on."""
    noise: float = 0.0
    """The std of the Gaussian action noise both teams played with."""

    @property
    def margin(self) -> float:
        """The first team's reward minus the second's."""
        first, second = self.teams
        return self.rewards[first] - self.rewards[second]


def play_episode(env: TeamEnv, player: Any, opponent: Any, seed: int | None, *, noise: float = 0.0,
                 on_step: Callable[[TeamEnv, np.ndarray | None, bool], Any] | None = None) -> MatchResult:
    """Play one episode of ``env`` (reset with ``seed``): ``player`` acts for the env's team, ``opponent`` is the
    frozen team inside it.

    :param env: a team view paying the scenario's reported reward (no shaping, no zero-sum).
    :param player, opponent: anything with SB3's ``predict``.
    :param noise: recorded in the result only (wrap the players in :class:`NoisyTeam` to add noise).
    :param on_step: ``on_step(env, action, done)``, called with ``action=None`` after the reset, then after every
        step with the action the player took and whether the episode ended (to record or draw the episode).

    A player (or the inner player of a noisy wrapper) with an ``observe_game(env, team=..., rival=...)`` method is
    handed the live team view before every step, with the team it flies and the other side's player (a planner
    such as :class:`~selfplay.teamview.search.SearchTeam` reads the game's state from it).
    """
    first, second = env.team, env.enemy
    env.set_opponent(opponent)
    watchers = [(watcher, team, rival) for watcher, team, rival in ((_game_watcher(player), first, env.opponent),
                                                                    (_game_watcher(env.opponent), second, player))
                if watcher is not None]
    obs, _ = env.reset(seed=seed)
    if on_step is not None:
        on_step(env, None, False)
    totals = {first: 0.0, second: 0.0}
    steps = 0
    done = False
    while not done:
        for watcher, team, rival in watchers:
            watcher.observe_game(env, team=team, rival=rival)
        action, _ = player.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        totals[first] += reward
        totals[second] += env.last_team_rewards[second]
        steps += 1
        done = terminated or truncated
        if on_step is not None:
            on_step(env, action, done)
    teams = env.scenario.teams
    rewards = {team: totals[team] for team in teams}
    facts = dict(env.episode_facts())
    return MatchResult(teams=teams, winner=env.scenario.winner(rewards, facts), rewards=rewards, steps=steps,
                       facts=facts, seed=None if seed is None else int(seed), noise=float(noise))


def _game_watcher(player: Any) -> Any:
    """The object of ``player`` (itself, or the inner player of its wrappers) that has an ``observe_game`` hook."""
    while player is not None:
        if callable(getattr(player, "observe_game", None)):
            return player
        player = getattr(player, "inner", None)
    return None


def resolve_player(spec: Any, action_dim: int, *, scenario: scenarios.Scenario, config: UAVConfig | None = None,
                   seed: int | None = None, team: str | None = None, layout: Any = None) -> Any:
    """A player from a spec: a scripted team name (:data:`~selfplay.teamview.opponents.SCRIPTED_TEAMS`; ``seed``
    seeds ``random``), ``search`` (a fresh :class:`~selfplay.teamview.search.SearchTeam` with the default
    settings, the drones only), a snapshot path, an SB3 model (frozen), or anything with ``predict``.

    :raises ValueError: for an unknown name, a missing or refused snapshot, or a drone-flying scripted team in
        another scenario.
    """
    drones_only = isinstance(spec, str) and (spec in UAV_SCRIPTED_TEAMS or spec == SEARCH_NAME)
    if drones_only and scenario.name != scenarios.DEFAULT_SCENARIO:
        raise ValueError(f"the {'search' if spec == SEARCH_NAME else 'scripted'} team {spec!r} flies drones: it "
                         f"needs the {scenarios.DEFAULT_SCENARIO} scenario, not {scenario.name!r} (use idle or random)")
    if isinstance(spec, str) and spec == SEARCH_NAME:
        return search_team()
    return make_opponent(spec, action_dim, seed=seed, config=config if isinstance(config, UAVConfig) else None,
                         scenario=scenario, team=team, layout=layout)


def _snapshot_of(player: Any) -> Any:
    while player is not None:
        if getattr(player, "snapshot", None) is not None:
            return player.snapshot
        player = getattr(player, "inner", None) or getattr(player, "policy", None)
    return None


def match_env_config(players: Mapping[str, Any], env_config: Any = None,
                     scenario: str | scenarios.Scenario | None = None) -> tuple[scenarios.Scenario, Any]:
    """(scenario, env config) of a match: as given, else as the players' snapshots record them.

    :raises ValueError: when two snapshots record different scenarios or env configs and none is given.
    """
    recorded: dict[str, Any] = {}
    for side, player in players.items():
        info = _snapshot_of(player)
        if info is not None:
            recorded[side] = info
    if scenario is None:
        names = {info.scenario for info in recorded.values()}
        if len(names) > 1:
            raise ValueError(f"the snapshots were trained in different scenarios ({', '.join(sorted(names))}): "
                             "pass scenario=...")
        scenario = names.pop() if names else scenarios.DEFAULT_SCENARIO
    scenario = scenarios.get(scenario)
    if env_config is None:
        configs = {side: info.env_config for side, info in recorded.items() if info.env_config is not None}
        distinct = {repr(sorted(c.items())) for c in configs.values()}
        if len(distinct) > 1:
            raise ValueError(f"the {' and '.join(configs)} snapshots were trained in different env configs: pass "
                             "env_config=... to say which to play")
        env_config = next(iter(configs.values())) if configs else None
    if scenario.name == scenarios.DEFAULT_SCENARIO:
        if env_config is None:
            return scenario, UAVConfig()
        if isinstance(env_config, UAVConfig):
            return scenario, env_config
        return scenario, UAVConfig.from_dict(dict(env_config))
    if isinstance(env_config, UAVConfig):
        raise ValueError(f"scenario {scenario.name!r} takes its own env config, not a UAVConfig")
    return scenario, dict(env_config or {})


def team_env(team: str, scenario: scenarios.Scenario, env_config: Any, **options: Any) -> TeamEnv:
    """The team view of ``team`` in ``scenario`` under ``env_config`` (a UAVConfig for the drones, else the
    scenario env's keywords), with an idle opponent until one is set."""
    if isinstance(env_config, UAVConfig):
        return TeamEnv(team, "idle", config=env_config, scenario=scenario, **options)
    return TeamEnv(team, "idle", scenario=scenario, **options, **dict(env_config or {}))


def _check_name(spec: Any, scenario: str | scenarios.Scenario | None) -> None:
    """Refuse a string that is neither a scripted team nor a snapshot file, naming the scenario's scripted teams."""
    if isinstance(spec, str) and not is_scripted_name(spec) and not spec.endswith((".safetensors", ".zip")) \
            and not Path(spec).is_file():
        name = scenarios.get(scenario or scenarios.DEFAULT_SCENARIO).name
        raise ValueError(f"unknown player {spec!r}: neither a scripted team of {name} "
                         f"({', '.join(scripted_names(name))}) nor a snapshot file")


def load_player(spec: Any) -> Any:
    """A snapshot path loaded as a :class:`~selfplay.teamview.opponents.FrozenPolicy`; anything else as it is.

    :raises ValueError: for a missing or refused snapshot file.
    """
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"snapshot {str(path)!r} does not exist")
        return FrozenPolicy.load(path)
    return spec


def _spaces(player: Any) -> tuple[tuple | None, tuple | None]:
    """(observation shape, action shape) a player expects, where it tells (SB3 policies and models, frozen
    copies and noisy wrappers of them)."""
    for holder in (player, getattr(player, "policy", None), getattr(player, "actor", None)):
        space = getattr(holder, "observation_space", None)
        if space is not None and getattr(space, "shape", None) is not None:
            action = getattr(holder, "action_space", None)
            return tuple(space.shape), (tuple(action.shape) if action is not None else None)
    inner = getattr(player, "inner", None)
    return _spaces(inner) if inner is not None else (None, None)


def check_fits(player: Any, team: str, side: Any) -> None:
    """Refuse a player that cannot fly ``team`` on ``side`` (a team view, or :meth:`TeamEnv.enemy_view`).

    :raises ValueError: naming what differs (env revision, layout, observation or action size).
    """
    snapshot = _snapshot_of(player)
    if snapshot is not None:
        snapshot.check_fits(side)
    obs_shape, action_shape = _spaces(player)
    if obs_shape is not None and obs_shape != tuple(side.observation_space.shape):
        raise ValueError(f"the {team} player expects observations of shape {obs_shape}, the scenario gives "
                         f"{tuple(side.observation_space.shape)}")
    if action_shape is not None and action_shape != tuple(side.action_space.shape):
        raise ValueError(f"the {team} player acts with shape {action_shape}, the scenario needs "
                         f"{tuple(side.action_space.shape)}")


def play_match(first: Any, second: Any, env_config: Any = None, *, seed: int = 0, noise: float = 0.0,
               scenario: str | scenarios.Scenario | None = None,
               noise_seeds: tuple[int, int] | None = None) -> MatchResult:
    """Play one episode: ``first`` flies the scenario's first team (red for the drones), ``second`` its second.

    :param first, second: snapshot paths, loaded snapshots (:func:`~selfplay.teamview.opponents.load_snapshot`),
        SB3 models, scripted team names (``"idle"``, ``"intercept"``, ...), or anything with ``predict``.
    :param env_config: a :class:`~envs.config.UAVConfig` or a mapping of its fields (another scenario: its env
        keywords); ``None``: the config the snapshots were trained in (the defaults if no snapshot tells).
    :param seed: the episode seed (initial state and hits; the scripted ``random`` teams and, unless
        ``noise_seeds`` is given, the noise streams derive from it).
    :param noise: the std of the Gaussian action noise of both teams (0: deterministic).
    :param scenario: the scenario; ``None``: the snapshots' (the drones if none tells).
    :param noise_seeds: the seeds of the first and the second team's noise streams.
    :raises ValueError: for bad input, snapshots of two different configs, or a player that does not fit.
    """
    if not (isinstance(noise, (int, float)) and not isinstance(noise, bool) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    seed = int(seed)
    for spec in (first, second):
        _check_name(spec, scenario)
    loaded = {side: spec if is_scripted_name(spec) else load_player(spec)
              for side, spec in (("first", first), ("second", second))}
    scenario, config = match_env_config(loaded, env_config, scenario)
    first_team, second_team = scenario.teams
    env = team_env(first_team, scenario, config)
    try:
        players = []
        for side, purpose, action_dim in (("first", _SCRIPTED_FIRST, int(env.action_space.shape[0])),
                                          ("second", _SCRIPTED_SECOND, int(env.enemy_action_dim))):
            team = first_team if side == "first" else second_team
            players.append(resolve_player(loaded[side], action_dim, scenario=scenario, config=env.config,
                                          seed=derive_seed(seed, purpose), team=team,
                                          layout=env.game.layouts[team]))
        check_fits(players[0], first_team, env)
        check_fits(players[1], second_team, env.enemy_view())
        if noise > 0:
            seeds = noise_seeds if noise_seeds is not None else (derive_seed(seed, _NOISE_FIRST),
                                                                 derive_seed(seed, _NOISE_SECOND))
            players = [NoisyTeam(player, float(noise), seed=s) for player, s in zip(players, seeds)]
        return play_episode(env, players[0], players[1], seed, noise=noise)
    finally:
        env.close()
