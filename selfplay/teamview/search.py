"""Search as a best response: a drone team that plans with copies of the live arena (model-predictive control).

A :class:`SearchTeam` flies a *base team* (``intercept``, ``idle``, or ``frozen``: a copy of the very opponent it
answers) plus offsets it plans for its own drones. Every ``replan_every`` steps it copies the live arena
(:meth:`envs.world.World.copy_arena`) into a world of ``candidates`` arenas, one a candidate offset plan, and rolls
them all out together for ``horizon`` steps: each step the base team acts on each arena's own observations (it
reacts to the rollout, memory included), the candidate's offsets are added and the sum clipped to [-1, 1], and
the opponent is the real frozen opponent (a private copy for the rollouts: a scripted team's memory or a prior's
memory is copied, never touched). A candidate scores its team's summed team reward minus the enemy's over the
horizon, plus the tail (:data:`SEARCH_TAILS`). The offsets are refitted by the cross-entropy method (``iterations``
rounds: sample, score, refit the mean and spread of the offsets to the ``elites`` best; de Boer et al. 2005), and
the team flies the refitted mean's first ``replan_every`` steps (base team on the real observations plus the
offsets), then plans again from the new state (receding horizon). It is a search-based approximate best
response (Timbers et al. 2020, approximate exploitability) with a cross-entropy planner: it needs no training,
and the margin it reaches against a frozen opponent is, as a learned best response's is, a lower bound on how far
that opponent can be exploited.

**What it reads.** The live game's world state (through the :meth:`SearchTeam.observe_game` hook, which
:func:`selfplay.teamview.match.play_episode` calls before every step) and the opponent object. It never reads or
draws from the env's random generator: the rollouts' hit rolls come from its own generators, derived from
``SearchConfig.seed`` and the live step count (``numpy.random.SeedSequence([seed, step])``), so a plan is a
function of the state, the seed and the step alone, and two episodes in the same state plan the same whatever
their real hit rolls. Within one plan every candidate of every iteration faces the same hit rolls (common random
numbers: the candidates are compared on the same luck); ``samples`` > 1 scores each candidate on that many
streams (the mean).

**Opponent model.** A noisy wrapper (:class:`~selfplay.teamview.opponents.NoisyTeam`) is planned against as its
noise-free inner team; a ``random`` team as uniform actions from the planner's own generator; every other player
as a copy of itself flown on the batch of rollout observations (a :class:`FrozenPolicy` and the scripted teams
take batches). Against another search team it refuses.

Use::

    from selfplay.teamview.search import SearchConfig, search_team
    team = search_team(SearchConfig(candidates=16, horizon=15))
    result = play_match(team, "intercept", UAVConfig(max_steps=300), seed=3)

or ``play_match("search", "idle", ...)`` (the default settings), or ``selfplay exploit RUN --method search
--search candidates=16`` (:mod:`selfplay.analysis.exploit`). With ``candidates=0`` or ``iterations=0`` it flies
exactly its base team.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import numpy as np

from envs.config import UAVConfig
from envs.world import TEAMS
from selfplay.scenarios.uav import team_observations
from selfplay.teamview.opponents import (SEARCH_PLAYER, FrozenPolicy, IdleTeam, InterceptTeam, NoisyTeam, PriorTeam,
                                         RandomTeam, SteeringTeam)

__all__ = ["SEARCH_BASES", "SEARCH_NAME", "SEARCH_TAILS", "SearchConfig", "SearchTeam", "search_team"]

SEARCH_NAME = SEARCH_PLAYER
"""The player name that gives a search team with the default settings wherever
:func:`selfplay.teamview.match.play_match` (and so :func:`selfplay.measure.play_games`) takes a player
(:data:`selfplay.teamview.opponents.SEARCH_PLAYER`; it plans with copies of the live game, the drones only)."""

SEARCH_BASES = ("intercept", "frozen", "idle")
"""The base teams a search team adds its offsets to: the scripted ``intercept`` team, ``frozen`` (a copy of the
opponent it answers, flying its own seat), or ``idle`` (the flow field)."""
SEARCH_TAILS = ("flight", "none")
"""What a rollout adds for the episode after its horizon. ``flight``: the distance reward r_e every drone would
still collect if each active drone flew straight to its target at full speed C (paying -d / d_es a step until it is
within d_com) and every destroyed or stopped drone stayed where it is until the episode's estimated end (the last
active drone's arrival, capped by ``max_steps``), times ``k_distance``; own minus the enemy's. It is what makes a
kill, a loss and progress toward the targets count beyond the horizon: a destroyed drone keeps paying its distance
until the episode ends. Hits after the horizon are not estimated; a rollout whose episode ended has no tail.
``none``: the horizon's margin alone."""


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


@dataclass(frozen=True)
class SearchConfig:
    """The settings of a :class:`SearchTeam`; every field validated on construction (a ``ValueError`` names it)."""

    base: str = "intercept"
    """The base team the offsets are added to: ``intercept``, ``frozen`` (the opponent's own policy) or ``idle``."""
    horizon: int = 20
    """Steps of each rollout (>= 1)."""
    candidates: int = 32
    """Offset plans sampled and rolled out per CEM iteration, one arena each (0: fly the base team)."""
    iterations: int = 2
    """CEM iterations per plan (0: fly the base team)."""
    elites: int | None = None
    """Candidates the offsets are refitted to (<= candidates); None: a quarter of the candidates, at least 2."""
    replan_every: int = 5
    """Steps flown from one plan before the next (1 .. horizon)."""
    offset_scale: float = 0.5
    """Std of the sampled offsets at each plan's start, in action units (> 0)."""
    segments: int = 1
    """Pieces of the horizon with offsets of their own (1: one constant offset per drone; horizon: per step)."""
    tail: str = "flight"
    """The value of the episode after the horizon: ``flight`` or ``none`` (:data:`SEARCH_TAILS`)."""
    samples: int = 1
    """Hit-roll streams each candidate is rolled out on (its score: the mean); candidates x samples arenas."""
    seed: int = 0
    """The seed of the planner's own random numbers (offset samples and rollout hit rolls), with the step count."""

    def __post_init__(self) -> None:
        if self.base not in SEARCH_BASES:
            raise ValueError(f"base must be one of {', '.join(SEARCH_BASES)}, got {self.base!r}")
        if not _is_int(self.horizon) or self.horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {self.horizon!r}")
        if not _is_int(self.candidates) or self.candidates < 0:
            raise ValueError(f"candidates must be an integer >= 0, got {self.candidates!r}")
        if not _is_int(self.iterations) or self.iterations < 0:
            raise ValueError(f"iterations must be an integer >= 0, got {self.iterations!r}")
        if self.elites is not None and (not _is_int(self.elites) or self.elites < 1):
            raise ValueError(f"elites must be None or an integer >= 1, got {self.elites!r}")
        if self.elites is not None and self.candidates > 0 and self.elites > self.candidates:
            raise ValueError(f"elites ({self.elites}) must not exceed candidates ({self.candidates})")
        if not _is_int(self.replan_every) or not 1 <= self.replan_every <= self.horizon:
            raise ValueError(f"replan_every must be an integer in 1 .. horizon ({self.horizon}), "
                             f"got {self.replan_every!r}")
        if not (isinstance(self.offset_scale, (int, float)) and not isinstance(self.offset_scale, bool)
                and math.isfinite(self.offset_scale) and self.offset_scale > 0):
            raise ValueError(f"offset_scale must be a finite number > 0, got {self.offset_scale!r}")
        if not _is_int(self.segments) or not 1 <= self.segments <= self.horizon:
            raise ValueError(f"segments must be an integer in 1 .. horizon ({self.horizon}), got {self.segments!r}")
        if not _is_int(self.samples) or self.samples < 1:
            raise ValueError(f"samples must be an integer >= 1, got {self.samples!r}")
        if self.tail not in SEARCH_TAILS:
            raise ValueError(f"tail must be one of {', '.join(SEARCH_TAILS)}, got {self.tail!r}")
        if not _is_int(self.seed) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")

    @classmethod
    def from_dict(cls, settings: Mapping[str, Any]) -> "SearchConfig":
        """A config from ``KEY=VALUE`` settings (the defaults for the others).

        :raises ValueError: for an unknown field (naming it and the known ones) or a bad value.
        """
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(settings) - set(known))
        if unknown:
            raise ValueError(f"unknown search setting {unknown[0]!r}: use some of {', '.join(known)}")
        values = dict(settings)
        if isinstance(values.get("offset_scale"), int) and not isinstance(values.get("offset_scale"), bool):
            values["offset_scale"] = float(values["offset_scale"])
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """Every field, as JSON takes it."""
        return asdict(self)

    @property
    def searches(self) -> bool:
        """Whether it plans at all (else it flies its base team)."""
        return self.candidates > 0 and self.iterations > 0

    @property
    def elite_count(self) -> int:
        """The number of elites the offsets are refitted to."""
        if self.elites is not None:
            return int(self.elites)
        return max(1, min(self.candidates, max(2, self.candidates // 4)))


# ---------------------------------------------------------------------------------------------- player copies
def _noise_free(player: Any) -> Any:
    """``player`` without its noise wrappers (the team it plans against)."""
    while isinstance(player, NoisyTeam):
        player = player.inner
    return player


def _copy_memory(team: InterceptTeam, batch: int | None, fresh: bool = False) -> InterceptTeam:
    """A copy of a scripted intercept team (or prior) with a memory of its own: the team's last actions (repeated
    over ``batch`` arenas), or none when ``fresh``."""
    twin = copy.copy(team)
    last = team._last
    if fresh or last is None:
        twin._last = None
    elif batch is None:
        twin._last = np.array(last, dtype=np.float64)
    else:
        twin._last = np.repeat(np.asarray(last, dtype=np.float64)[None], batch, axis=0)
    return twin


class _BatchRandom:
    """The rollout model of a ``random`` team: uniform actions for every arena from the planner's own generator."""

    def __init__(self, action_dim: int, batch: int, rng: np.random.Generator):
        self.action_dim, self.batch, self.rng = action_dim, batch, rng

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.rng.uniform(-1.0, 1.0, (self.batch, self.action_dim)), state


def _player_copy(player: Any, batch: int | None, rng: np.random.Generator) -> Any:
    """A private copy of ``player`` (nothing it does reaches ``player``) with ``player``'s memory as it is now:
    repeated over ``batch`` rollout arenas, or as one snapshot for ``batch=None``."""
    return _copy(player, batch, rng, fresh=False)


def _fresh_player(player: Any, rng: np.random.Generator) -> Any:
    """A copy of ``player`` with no memory, to fly another seat from an episode's start (the ``frozen`` base)."""
    return _copy(player, None, rng, fresh=True)


def _copy(player: Any, batch: int | None, rng: np.random.Generator, fresh: bool) -> Any:
    if isinstance(player, SearchTeam):
        raise ValueError("a search team cannot plan against (or fly the base of) another search team")
    if isinstance(player, InterceptTeam):
        return _copy_memory(player, batch, fresh)
    if isinstance(player, (IdleTeam, SteeringTeam)):
        return player  # stateless
    if isinstance(player, (RandomTeam, _BatchRandom)):
        generator = np.random.default_rng(rng.integers(2 ** 63))
        if batch is not None:
            return _BatchRandom(player.action_dim, batch, generator)
        twin = RandomTeam(player.action_dim)
        twin.rng = generator
        return twin
    if isinstance(player, FrozenPolicy):
        twin = copy.copy(player)  # the frozen actor is shared: it is never trained
        if player.prior is not None:
            twin.prior = _copy_memory(player.prior, batch, fresh)
        return twin
    if isinstance(player, PriorTeam):
        return PriorTeam(_copy(player.policy, batch, rng, fresh), _copy_memory(player.prior, batch, fresh))
    return copy.deepcopy(player)


def _memory_of(player: Any) -> InterceptTeam | None:
    """The scripted memory a player's next action reads (its own last offsets), if it has one."""
    if isinstance(player, InterceptTeam):
        return player
    prior = getattr(player, "prior", None)
    return prior if isinstance(prior, InterceptTeam) else None


def _batched(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """A player's action as float64 of ``shape`` (a player that ignores the batch gives one action for all)."""
    action = np.asarray(action, dtype=np.float64)
    return np.broadcast_to(action, shape) if action.shape == shape[-1:] else action.reshape(shape)


def _fly(base: Any, observation: np.ndarray, offsets: np.ndarray, remember: bool = True) -> np.ndarray:
    """The base team's action on ``observation`` plus ``offsets``, clipped to [-1, 1] (float64); the base team's
    memory is told the action flown."""
    action, _ = base.predict(observation, deterministic=True)
    total = np.minimum(np.maximum(_batched(action, offsets.shape) + offsets, -1.0), 1.0)
    memory = _memory_of(base)
    if remember and memory is not None:
        memory.remember(total)
    return total


# ---------------------------------------------------------------------------------------------- the team
class SearchTeam:
    """A drone team that plans its actions by rollouts of the live arena (module docstring).

    :param config: the settings (:class:`SearchConfig`); keywords build one instead.

    It needs the live game: :meth:`observe_game` before every :meth:`predict` (``play_episode`` and so
    ``play_match`` and ``selfplay.measure.play_games`` call it). ``plans`` and ``planning_seconds`` count the plans
    made and the time spent in them since construction.
    """

    def __init__(self, config: SearchConfig | None = None, **settings: Any):
        if config is not None and settings:
            raise ValueError("give a SearchConfig or keyword settings, not both")
        self.config = config if config is not None else SearchConfig.from_dict(settings)
        if not isinstance(self.config, SearchConfig):
            raise ValueError(f"config must be a SearchConfig, got {type(self.config).__name__}")
        self.plans = 0
        self.planning_seconds = 0.0
        self.last_scores: np.ndarray | None = None
        """The last CEM iteration's candidate scores (candidate 0: the mean it started from)."""
        self._world = None
        self._pending = False
        self._base: Any = None
        self._plan: np.ndarray | None = None
        self._plan_index = 0
        self._mean: np.ndarray | None = None

    # ------------------------------------------------------------------ the hook
    def observe_game(self, env: Any, team: str | None = None, rival: Any = None) -> None:
        """Take the live game before the next :meth:`predict`.

        :param env: the :class:`~selfplay.teamview.team_env.TeamEnv` of the drones being played (its ``game``'s
            world is read, never its random generator).
        :param team: the team this player flies (default ``env.team``).
        :param rival: the player of the other team (default ``env.opponent``).
        :raises ValueError: for another scenario than the drones, or a search team as the rival.
        """
        config = getattr(env, "config", None)
        if not isinstance(config, UAVConfig):
            raise ValueError("a search team flies drones: it needs the uav_confrontation_v0 scenario")
        team = env.team if team is None else team
        if team not in TEAMS:
            raise ValueError(f"team must be one of {TEAMS}, got {team!r}")
        rival = _noise_free(env.opponent if rival is None else rival)
        if isinstance(rival, SearchTeam):
            raise ValueError("a search team cannot plan against another search team")
        world = env.game.parallel_env.world
        if world is not self._world or world.step_count == 0 or team != self._team:
            self._start_episode(world, config, team, rival)
        if self.config.searches and (self._plan is None or self._plan_index >= len(self._plan)):
            # a plan is due at this step: the rival's memory as it is now, before either team acts (the rival may
            # act first, when this team sits in the env's opponent seat)
            self._rival = _player_copy(rival, None, np.random.default_rng([self.config.seed, 1]))
        self._pending = True

    def _start_episode(self, world, config: UAVConfig, team: str, rival: Any) -> None:
        self._world, self._config, self._team = world, config, team
        self._enemy = TEAMS[1 - TEAMS.index(team)]
        self._own_index = np.flatnonzero(world.team_index == TEAMS.index(team))
        self._enemy_index = np.flatnonzero(world.team_index != TEAMS.index(team))
        n = config.n_per_team
        base = self.config.base
        if base == "intercept":
            self._base = InterceptTeam(config)
        elif base == "idle":
            self._base = IdleTeam(3 * n)
        else:  # the opponent's own policy, a fresh copy for this seat
            self._base = _fresh_player(rival, np.random.default_rng([self.config.seed, 0]))
        self._plan, self._plan_index = None, 0
        self._mean = np.zeros((self.config.segments, n, 3))

    # ------------------------------------------------------------------ acting
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The team's joint action for its team-view ``observation`` (float32), as the other players give it.

        :raises RuntimeError: without an :meth:`observe_game` since the last call.
        """
        if not self._pending:
            raise RuntimeError("a search team needs the live game before each predict: play it through "
                               "selfplay.teamview.match.play_episode / play_match, or call observe_game(env, team, "
                               "rival) first")
        self._pending = False
        if not self.config.searches:
            return self._base.predict(observation, deterministic=True)
        if self._plan is None or self._plan_index >= len(self._plan):
            start = time.perf_counter()
            self._plan = self._make_plan()
            self._plan_index = 0
            self.plans += 1
            self.planning_seconds += time.perf_counter() - start
        offsets = self._plan[self._plan_index].reshape(-1)
        self._plan_index += 1
        action = _fly(self._base, observation, offsets, remember=bool(np.count_nonzero(offsets)))
        return action.astype(np.float32), state

    # ------------------------------------------------------------------ planning
    def _segment_of(self) -> np.ndarray:
        """(horizon,) the segment each rollout step's offsets come from."""
        cfg = self.config
        return np.arange(cfg.horizon) * cfg.segments // cfg.horizon

    def _make_plan(self) -> np.ndarray:
        """CEM over the offsets from the live state: ``(replan_every, n, 3)`` offsets to fly."""
        cfg = self.config
        step = int(self._world.step_count)
        sequence = np.random.SeedSequence([cfg.seed, step])
        sampler_seed, hit_seed = sequence.spawn(2)
        hit_seeds = hit_seed.spawn(cfg.samples)
        sampler = np.random.default_rng(sampler_seed)
        n = self._config.n_per_team
        mean = self._mean  # warm start: the last plan's offsets, moved on by the steps flown since
        std = np.full_like(mean, cfg.offset_scale)
        for iteration in range(cfg.iterations):
            offsets = mean[None] + std[None] * sampler.standard_normal((cfg.candidates,) + mean.shape)
            offsets[0] = mean  # the current mean is always scored, and the base team itself at each plan's start
            if iteration == 0 and cfg.candidates > 1 and np.count_nonzero(mean):
                offsets[1] = 0.0
            offsets = np.minimum(np.maximum(offsets, -2.0), 2.0)
            scores = self._rollouts(offsets, hit_seeds, sampler)
            elites = offsets[np.argsort(-scores, kind="stable")[:cfg.elite_count]]
            mean, std = elites.mean(axis=0), elites.std(axis=0)
            self.last_scores = scores
        segment = self._segment_of()
        # the next plan starts replan_every steps later: each of its segments starts from this plan's offsets there
        starts = -(-np.arange(cfg.segments) * cfg.horizon // cfg.segments) + cfg.replan_every
        self._mean = mean[segment[np.minimum(starts, cfg.horizon - 1)]]
        return mean[segment[:cfg.replan_every]].reshape(cfg.replan_every, n, 3)

    def _rollouts(self, offsets: np.ndarray, hit_seeds: list[np.random.SeedSequence],
                  sampler: np.random.Generator) -> np.ndarray:
        """Each candidate's score: its team's summed team reward minus the enemy's over the horizon, plus the tail,
        from one batched rollout of copies of the live arena (each candidate once per hit stream of ``hit_seeds``,
        the mean over them)."""
        cfg = self.config
        candidates, samples = len(offsets), len(hit_seeds)
        batch = candidates * samples
        world = self._world.copy_arena(0, batch)
        base = _player_copy(self._base, batch, sampler)
        rival = _player_copy(self._rival, batch, sampler)
        # arena b = sample k of candidate c (b = k * candidates + c): the candidates draw the same hit rolls in each
        # sample (common random numbers), from the planner's own streams
        generators = [np.random.Generator(np.random.PCG64(seed)) for seed in hit_seeds for _ in range(candidates)]
        own_index, enemy_index = self._own_index, self._enemy_index
        own_k = TEAMS.index(self._team)
        n = self._config.n_per_team
        flat = np.tile(offsets.reshape(candidates, offsets.shape[1], n * 3), (samples, 1, 1))
        segment = self._segment_of()
        joint = np.zeros((batch, self._world.n_agents, 3))
        total = np.zeros(batch)
        live = np.ones(batch, dtype=bool)
        views = (self._team, self._enemy)
        local = np.ascontiguousarray(world.observations(), dtype=np.float32)
        own_obs, enemy_obs = team_observations(world, local, own_index, enemy_index, views)
        for h in range(cfg.horizon):
            own_action = _fly(base, own_obs, flat[:, segment[h]])
            enemy_action, _ = rival.predict(enemy_obs, deterministic=True)
            joint[:, own_index] = own_action.reshape(batch, n, 3)
            joint[:, enemy_index] = _batched(enemy_action, (batch, n * 3)).reshape(batch, n, 3)
            facts = world.step(joint, generators)
            margin = facts.team_reward[:, own_k] - facts.team_reward[:, 1 - own_k]
            total += np.where(live, margin, 0.0)
            live &= ~(facts.terminated | facts.truncated)
            if not live.any():
                break
            local = np.ascontiguousarray(world.observations(), dtype=np.float32)
            own_obs, enemy_obs = team_observations(world, local, own_index, enemy_index, views)
        if cfg.tail == "flight":
            total += np.where(live, self._flight_tail(world, own_index, enemy_index), 0.0)
        return total.reshape(samples, candidates).mean(axis=0)

    def _flight_tail(self, world, own_index: np.ndarray, enemy_index: np.ndarray) -> np.ndarray:
        """(B,) the ``flight`` tail (:data:`SEARCH_TAILS`): own minus the enemy's estimated r_e to come."""
        config = self._config
        stride = config.speed * config.dt
        distance = world._target_distance  # (B, N)
        scale = world.start_target_distance  # (N,)
        active = world._alive & ~world._done
        # an active drone is within d_com after `arrive` more steps, paying -(d - i C dt) / d_es at steps 1 .. arrive-1
        arrive = np.where(active, np.ceil(np.maximum(distance - config.complete_distance, 0.0) / stride), 0.0)
        left = np.maximum(config.max_steps - world.step_count, 0).astype(np.float64)  # (B,)
        end = np.minimum(arrive.max(axis=-1), left)  # the episode's estimated remaining steps
        paying = np.minimum(np.maximum(arrive - 1.0, 0.0), end[:, None])
        flying = -(paying * distance - stride * paying * (paying + 1.0) / 2.0) / scale
        standing = -end[:, None] * np.where(distance < config.complete_distance, 0.0, distance / scale)
        per_drone = config.k_distance * np.where(active, flying, standing)
        return per_drone[:, own_index].sum(axis=-1) - per_drone[:, enemy_index].sum(axis=-1)


def search_team(config: SearchConfig | None = None, **settings: Any) -> SearchTeam:
    """A search team (a player for :func:`~selfplay.teamview.match.play_match` and
    :func:`selfplay.measure.play_games`) with ``config`` or keyword settings (:class:`SearchConfig`).

    :raises ValueError: for a bad setting, naming the field.
    """
    return SearchTeam(config, **settings)
