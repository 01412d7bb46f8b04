"""The scenario registry and the generic two-team game over any PettingZoo ``ParallelEnv``.

A :class:`Scenario` names everything the team view, the league and the analysis need to know about a
two-team env:

===================  ======================================================================================
``name``             the registry key (``--scenario NAME`` on the command lines)
``teams``            the two team names, e.g. ``("red", "blue")`` or ``("adversary", "good")``
``make_env``         ``make_env(**env_config) -> ParallelEnv``
``team_of``          ``team_of(agent_name) -> team name``; a team's agents keep ``possible_agents``' order
``map_action``       ``map_action(action, space)``: the policy's action in ``[-1, 1]^A`` onto the agent's
                     action space (default :func:`box_action`, linear onto a ``Box``'s bounds)
``fact_columns``     per-episode facts for ``rounds.csv``, in column order (e.g. ``("touches",)``)
``step_facts``       ``step_facts(env, rewards) -> {column: number}``, summed over the episode
``end_facts``        ``end_facts(env) -> {column: number}``, read at the episode's end
``make_game``        ``make_game(scenario, **env_config) -> TeamGame``: a scenario that needs its own game
                     (the UAVs: docs/environment.md#rewards's team reward, shaping, the fast path) replaces the generic
                     :class:`ParallelGame`
``description``      one line for ``--help`` and the report
``positions``        optional ``positions(env) -> {entity: position}``: where every agent (keyed by its
                     agent name) and every other thing worth drawing (landmarks, obstacles: any other key)
                     stands now, each a 1-D array of 2 or 3 coordinates (the first two are drawn). The replay
                     (:mod:`selfplay.analysis.replay`) records and draws a scenario's episodes through it; a
                     scenario without it plays, trains and is rated all the same, but cannot be replayed
``training_defaults`` the training settings a team of this scenario starts from (field names of
                     :class:`selfplay.teamview.training.TrainingConfig`; default none): the league and
                     :func:`selfplay.train_team` apply them under the user's ``--training`` overrides (the
                     drones: the residual over the intercept prior, zero-sum)
``preset_defaults``  algorithm preset fields (:class:`policies.presets.AlgoPreset` and friends: net sizes,
                     batch, ...) the scenario's models start from, under the user's ``--preset`` overrides; a
                     field the chosen preset does not have is skipped
``league_defaults``  league settings of this scenario (``episodes_per_round``, ``eval_episodes``,
                     ``eval_noise``) used where the user sets none
``scripted_teams``   ``{name: factory}`` or ``{name: (factory, teams)}``: the scenario's own scripted teams,
                     each ``factory(team, layout, seed) -> player`` (``layout`` the team's
                     :class:`TeamLayoutSpec`; ``seed`` for a team with a generator of its own; the player has
                     SB3's ``predict`` over the team's observation), flying the ``teams`` named (default both;
                     :meth:`Scenario.flies`). They play by name wherever a scripted team is taken, beside
                     ``idle`` and ``random``
``anchors``          the scripted teams that rate this scenario's teams (live ratings, strength curves);
                     default ``("idle", "random")``
``outcome``          ``outcome(rewards, facts) -> winner``: who won one episode (a team name or ``"tie"``),
                     from each team's summed reward and the episode's facts; default :func:`reward_winner`,
                     the higher summed reward. It decides the league's round, ratings, head to head and reports
===================  ======================================================================================

:class:`ParallelGame` is the generic game. A team's observation is its agents' local observations, each
padded with zeros to the team's widest one (``L`` = that width), then the global state: ``env.state()``
where the env has one, else every agent's observation concatenated in ``possible_agents`` order. A team's
action is ``n`` blocks of ``A`` numbers in [-1, 1], ``A`` = the team's widest per-agent action (an agent
with a narrower ``Box`` reads the first entries of its block). A team's reward is the sum of its agents'
rewards. An agent that has left the episode observes zeros and acts no more (its block is ignored); the
episode ends when the env has no agents left or one team has none; it is *truncated* when the last step
truncated every agent still playing and terminated none, *terminated* otherwise.

This module is layer 1: it may import :mod:`envs`, PettingZoo and the scenario packages, nothing of
:mod:`selfplay` above it.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from gymnasium import spaces

__all__ = ["BUILT_IN_SCRIPTED", "GENERIC_SCRIPTED", "LEAGUE_DEFAULT_FIELDS", "Scenario", "TeamGame", "ParallelGame",
           "TeamLayoutSpec", "StepOutcome", "box_action", "register", "get", "names", "reward_winner", "unregister"]

GENERIC_SCRIPTED = ("idle", "random")
"""The scripted teams that play any scenario: the zero action and uniform random actions."""
BUILT_IN_SCRIPTED = ("idle", "random", "pursuit", "evade", "intercept")
"""Every built-in scripted team name (``pursuit``, ``evade`` and ``intercept`` fly drones); a scenario's own
scripted teams take other names."""
LEAGUE_DEFAULT_FIELDS = ("episodes_per_round", "eval_episodes", "eval_noise")
"""The league settings a scenario may give defaults for."""


def reward_winner(rewards: Mapping[str, float], facts: Mapping[str, float] | None = None) -> str:
    """The default outcome of an episode: the team with the higher summed reward, or ``"tie"``."""
    first, second = rewards
    if rewards[first] == rewards[second]:
        return "tie"
    return first if rewards[first] > rewards[second] else second

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]*$")


def box_action(action: np.ndarray, space: spaces.Space) -> np.ndarray:
    """Map ``action`` in ``[-1, 1]^k`` linearly onto a ``Box`` ``[low, high]`` (``-1 -> low``, ``+1 -> high``);
    the zero action lands on the box's centre. Only the first ``space.shape[0]`` entries are used.

    :raises ValueError: for a space that is not a flat, bounded ``Box``.
    """
    if not isinstance(space, spaces.Box) or len(space.shape) != 1 or not (
            np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"box_action maps onto a flat bounded Box, got {space!r}")
    a = np.clip(np.asarray(action, dtype=np.float64)[: space.shape[0]], -1.0, 1.0)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)


@dataclass(frozen=True)
class TeamLayoutSpec:
    """The shape of one team's view: ``n`` agents, local slices of ``L``, a state of ``S``, actions of ``A``."""

    n_agents: int
    local_obs_dim: int
    state_dim: int
    agent_action_dim: int

    @property
    def obs_dim(self) -> int:
        return self.n_agents * self.local_obs_dim + self.state_dim

    @property
    def action_dim(self) -> int:
        return self.n_agents * self.agent_action_dim


@dataclass(frozen=True)
class StepOutcome:
    """What one joint step gave: each team's reward, the episode's end."""

    rewards: Mapping[str, float]
    terminated: bool
    truncated: bool


class TeamGame:
    """One running two-team game as both teams see it. The team view (:class:`selfplay.teamview.team_env.TeamEnv`)
    drives it; a scenario may subclass it (see :class:`ParallelGame` and :mod:`selfplay.scenarios.uav`)."""

    scenario: "Scenario"
    parallel_env: Any
    layouts: dict[str, TeamLayoutSpec]

    def observation_bounds(self, team: str) -> tuple[np.ndarray | float, np.ndarray | float]:
        """(low, high) of the team's flat observation."""
        raise NotImplementedError

    def reset(self, seed: int | None) -> None:
        raise NotImplementedError

    def observations(self) -> dict[str, np.ndarray]:
        """Each team's flat float32 observation (local slices, then the global state)."""
        raise NotImplementedError

    def step(self, actions: Mapping[str, np.ndarray]) -> StepOutcome:
        """Play one joint step; ``actions[team]`` is the team's flat action in [-1, 1]."""
        raise NotImplementedError

    def team_info(self, team: str) -> dict[str, Any]:
        """The team's ``info`` at reset and after every step."""
        return {}

    def end_info(self, team: str) -> dict[str, Any]:
        """Extra ``info`` entries at the episode's end."""
        return {}

    def episode_facts(self) -> dict[str, int | float]:
        """The scenario's ``fact_columns`` for the episode so far."""
        raise NotImplementedError

    def shaping_level(self, team: str, zero_sum: bool) -> float:
        """The level whose potential shapes the training reward (``TeamEnv(shaping_gamma=...)``).

        :raises ValueError: for a scenario without one (the default).
        """
        raise ValueError(f"scenario {self.scenario.name!r} defines no shaping potential; leave shaping_gamma unset")

    def render(self):
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()


def _flat_box_dim(space: spaces.Space, what: str) -> int:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"{what} must be a flat 1-D Box, got {space!r}")
    return int(space.shape[0])


class ParallelGame(TeamGame):
    """The generic game over a scenario's ``ParallelEnv`` (layout and rules in the module docstring)."""

    def __init__(self, scenario: "Scenario", **env_config: Any):
        self.scenario = scenario
        self.parallel_env = penv = scenario.make_env(**env_config)
        agents = list(penv.possible_agents)
        self.agents: dict[str, list[str]] = {team: [] for team in scenario.teams}
        for agent in agents:
            team = scenario.team_of(agent)
            if team not in self.agents:
                raise ValueError(f"scenario {scenario.name!r}: team_of({agent!r}) gave {team!r}, "
                                 f"not one of {scenario.teams}")
            self.agents[team].append(agent)
        for team, members in self.agents.items():
            if not members:
                raise ValueError(f"scenario {scenario.name!r}: team {team!r} has no agents")
        self._obs_dims = {a: _flat_box_dim(penv.observation_space(a), f"observation_space({a!r})") for a in agents}
        self._act_dims = {a: _flat_box_dim(penv.action_space(a), f"action_space({a!r})") for a in agents}
        self._all_agents = agents
        self._has_state = callable(getattr(penv, "state", None))
        state_dim = sum(self._obs_dims.values())
        if self._has_state:
            penv.reset(seed=0)  # many envs answer state() only after a reset; the team view reseeds its own
            try:
                state_dim = int(np.asarray(penv.state()).size)
            except NotImplementedError:
                self._has_state = False
        self.layouts = {
            team: TeamLayoutSpec(n_agents=len(members), local_obs_dim=max(self._obs_dims[a] for a in members),
                                 state_dim=state_dim, agent_action_dim=max(self._act_dims[a] for a in members))
            for team, members in self.agents.items()}
        self._last_obs: dict[str, np.ndarray] = {}
        self._live: set[str] = set()
        self._facts: dict[str, float] = {}

    def observation_bounds(self, team: str):
        return -np.inf, np.inf

    def reset(self, seed: int | None) -> None:
        obs, _ = self.parallel_env.reset(seed=seed)
        self._last_obs = {a: np.asarray(o, dtype=np.float32) for a, o in obs.items()}
        self._live = set(self.parallel_env.agents)
        self._facts = {c: 0 for c in self.scenario.fact_columns}

    def _state(self) -> np.ndarray:
        if self._has_state:
            return np.asarray(self.parallel_env.state(), dtype=np.float32).reshape(-1)
        return np.concatenate([self._last_obs.get(a, np.zeros(self._obs_dims[a], np.float32)).reshape(-1)
                               for a in self._all_agents]).astype(np.float32)

    def observations(self) -> dict[str, np.ndarray]:
        state = self._state()
        out = {}
        for team, members in self.agents.items():
            width = self.layouts[team].local_obs_dim
            local = np.zeros((len(members), width), dtype=np.float32)
            for k, agent in enumerate(members):
                if agent in self._live and agent in self._last_obs:
                    local[k, : self._obs_dims[agent]] = self._last_obs[agent]
            out[team] = np.concatenate((local.reshape(-1), state))
        return out

    def step(self, actions: Mapping[str, np.ndarray]) -> StepOutcome:
        penv = self.parallel_env
        joint = {}
        for team, members in self.agents.items():
            blocks = np.asarray(actions[team], dtype=np.float64).reshape(len(members), -1)
            for k, agent in enumerate(members):
                if agent in self._live:
                    joint[agent] = self.scenario.map_action(blocks[k], penv.action_space(agent))
        obs, rewards, terminations, truncations, _ = penv.step(joint)
        self._last_obs.update({a: np.asarray(o, dtype=np.float32) for a, o in obs.items()})
        team_rewards = {team: float(sum(float(rewards.get(a, 0.0)) for a in members))
                        for team, members in self.agents.items()}
        if self.scenario.step_facts is not None:
            for column, value in self.scenario.step_facts(penv, rewards).items():
                self._facts[column] += value
        stepped = set(joint)
        self._live = {a for a in penv.agents if not (terminations.get(a) or truncations.get(a))}
        over = not self._live or any(not (self._live & set(m)) for m in self.agents.values())
        terminated = truncated = False
        if over:
            truncated = all(truncations.get(a, False) for a in stepped) and not any(
                terminations.get(a, False) for a in stepped)
            terminated = not truncated
        return StepOutcome(team_rewards, terminated, truncated)

    def episode_facts(self) -> dict[str, int | float]:
        facts = dict(self._facts)
        if self.scenario.end_facts is not None:
            facts.update(self.scenario.end_facts(self.parallel_env))
        return {c: facts.get(c, 0) for c in self.scenario.fact_columns}


@dataclass(frozen=True)
class Scenario:
    """A registered two-team env (fields in the module docstring)."""

    name: str
    teams: tuple[str, str]
    make_env: Callable[..., Any]
    team_of: Callable[[str], str]
    map_action: Callable[[np.ndarray, spaces.Space], Any] = box_action
    fact_columns: tuple[str, ...] = ()
    step_facts: Callable[[Any, Mapping[str, float]], Mapping[str, float]] | None = None
    end_facts: Callable[[Any], Mapping[str, float]] | None = None
    make_game: Callable[..., TeamGame] | None = None
    description: str = ""
    positions: Callable[[Any], Mapping[str, np.ndarray]] | None = None
    training_defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    preset_defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    league_defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    scripted_teams: Mapping[str, Callable[..., Any]] = dataclasses.field(default_factory=dict)
    anchors: tuple[str, ...] = GENERIC_SCRIPTED
    outcome: Callable[[Mapping[str, float], Mapping[str, float]], str] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"scenario name must be a word of letters, digits, '_', '.', '-', got {self.name!r}")
        teams = tuple(self.teams) if isinstance(self.teams, (list, tuple)) else ()
        if len(teams) != 2 or not all(isinstance(t, str) and re.match(r"^[a-z][a-z0-9]*$", t) for t in teams) \
                or teams[0] == teams[1]:
            raise ValueError(f"scenario {self.name!r}: teams must be two different lower-case words, "
                             f"got {self.teams!r}")
        object.__setattr__(self, "teams", teams)
        for field in ("make_env", "team_of", "map_action"):
            if not callable(getattr(self, field)):
                raise ValueError(f"scenario {self.name!r}: {field} must be callable")
        for field in ("step_facts", "end_facts", "make_game", "positions"):
            value = getattr(self, field)
            if value is not None and not callable(value):
                raise ValueError(f"scenario {self.name!r}: {field} must be None or callable")
        columns = tuple(self.fact_columns)
        reserved = {"round", "winner", "trained", "train_seconds", "eval_seconds", "env_steps", "gradient_steps",
                    *(f"{t}_reward" for t in teams)}
        bad = [c for c in columns if not (isinstance(c, str) and re.match(r"^[a-z][a-z0-9_]*$", c)) or c in reserved]
        if bad or len(set(columns)) != len(columns):
            raise ValueError(f"scenario {self.name!r}: fact_columns must be distinct lower-case names that are "
                             f"not rounds.csv's own columns, got {self.fact_columns!r}")
        object.__setattr__(self, "fact_columns", columns)
        if not isinstance(self.training_defaults, Mapping) or not all(
                isinstance(key, str) and key.isidentifier() for key in self.training_defaults):
            raise ValueError(f"scenario {self.name!r}: training_defaults must map training field names to values, "
                             f"got {self.training_defaults!r}")
        object.__setattr__(self, "training_defaults", dict(self.training_defaults))
        for field in ("preset_defaults", "league_defaults"):
            value = getattr(self, field)
            if not isinstance(value, Mapping) or not all(isinstance(k, str) and k.isidentifier() for k in value):
                raise ValueError(f"scenario {self.name!r}: {field} must map field names to values, got {value!r}")
            object.__setattr__(self, field, dict(value))
        unknown = sorted(set(self.league_defaults) - set(LEAGUE_DEFAULT_FIELDS))
        if unknown:
            raise ValueError(f"scenario {self.name!r}: league_defaults takes {', '.join(LEAGUE_DEFAULT_FIELDS)}, "
                             f"not {', '.join(unknown)}")
        for key, value in self.league_defaults.items():
            if key == "eval_noise":
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0 <= value < float("inf"):
                    raise ValueError(f"scenario {self.name!r}: league_defaults['eval_noise'] must be a number >= 0, "
                                     f"got {value!r}")
            elif not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"scenario {self.name!r}: league_defaults[{key!r}] must be an integer >= 1, "
                                 f"got {value!r}")
        scripted = self.scripted_teams
        if not isinstance(scripted, Mapping):
            raise ValueError(f"scenario {self.name!r}: scripted_teams must be a mapping, got {scripted!r}")
        specs = {}
        for key, value in scripted.items():
            factory, flies = (value, teams) if callable(value) else (tuple(value) + (None, None))[:2]
            flies = tuple(flies) if isinstance(flies, (list, tuple)) else ()
            if not (isinstance(key, str) and re.match(r"^[a-z][a-z0-9_]*$", key)) or not callable(factory) or \
                    not flies or not set(flies) <= set(teams):
                raise ValueError(f"scenario {self.name!r}: scripted_teams must map lower-case names to a factory or "
                                 f"(factory, teams of {teams}), got {key!r}: {value!r}")
            specs[key] = (factory, flies)
        clash = sorted(set(scripted) & set(BUILT_IN_SCRIPTED))
        if clash:
            raise ValueError(f"scenario {self.name!r}: scripted team name(s) {', '.join(clash)} are built in; "
                             "choose other names")
        object.__setattr__(self, "scripted_teams", specs)
        anchors = tuple(self.anchors) if isinstance(self.anchors, (list, tuple)) else None
        if not anchors or len(set(anchors)) != len(anchors) or not all(
                a in BUILT_IN_SCRIPTED or a in self.scripted_teams for a in anchors):
            raise ValueError(f"scenario {self.name!r}: anchors must be distinct scripted team names (built in or "
                             f"its own {', '.join(self.scripted_teams) or 'none'}), got {self.anchors!r}")
        object.__setattr__(self, "anchors", anchors)
        if self.outcome is not None and not callable(self.outcome):
            raise ValueError(f"scenario {self.name!r}: outcome must be None or callable")

    def flies(self, name: str, team: str) -> bool:
        """Whether this scenario's own scripted team ``name`` flies ``team`` (False for a name it does not have)."""
        return name in self.scripted_teams and team in self.scripted_teams[name][1]

    def winner(self, rewards: Mapping[str, float], facts: Mapping[str, float] | None = None) -> str:
        """Who won one episode: :attr:`outcome` of the summed rewards and facts (default :func:`reward_winner`).

        :raises ValueError: when the outcome names neither team nor a tie.
        """
        if self.outcome is None:
            return reward_winner(rewards, facts)
        winner = self.outcome(dict(rewards), dict(facts or {}))
        if winner not in (*self.teams, "tie"):
            raise ValueError(f"scenario {self.name!r}: its outcome gave {winner!r}, not one of "
                             f"{', '.join(self.teams)} or 'tie'")
        return winner

    def game(self, **env_config: Any) -> TeamGame:
        """A new game of this scenario (``env_config`` goes to ``make_env``)."""
        if self.make_game is not None:
            return self.make_game(self, **env_config)
        return ParallelGame(self, **env_config)

    @property
    def defines_shaping(self) -> bool:
        """Whether its game defines a shaping level (:meth:`TeamGame.shaping_level`), so that the team view can
        train on a potential-shaped reward."""
        game_class = self.make_game if isinstance(self.make_game, type) else ParallelGame
        return game_class.shaping_level is not TeamGame.shaping_level

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


_REGISTRY: dict[str, Scenario] = {}


def register(scenario: Scenario, *, replace: bool = False) -> Scenario:
    """Add a scenario to the registry (``replace=True`` to overwrite one of the same name).

    :raises ValueError: for something that is not a :class:`Scenario`, or a name already taken.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"register() takes a Scenario, got {scenario!r}")
    if scenario.name in _REGISTRY and not replace:
        raise ValueError(f"scenario {scenario.name!r} is already registered; pass replace=True to overwrite it")
    _REGISTRY[scenario.name] = scenario
    return scenario


def unregister(name: str) -> None:
    """Remove a registered scenario (for tests and notebooks)."""
    get(name)
    del _REGISTRY[name]


def get(name: str | Scenario) -> Scenario:
    """The registered scenario of that name (a :class:`Scenario` passes through).

    :raises ValueError: for an unknown name, listing the known ones.
    """
    if isinstance(name, Scenario):
        return name
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown scenario {name!r}: registered are {', '.join(names())}") from None


def names() -> tuple[str, ...]:
    """The registered scenario names, in registration order."""
    return tuple(_REGISTRY)
