"""The batched team view: one team in B arenas at once, as an SB3 ``VecEnv``.

``TeamVecEnv(team, opponent, num_envs=B, **env_config)`` is B copies of
:class:`selfplay.teamview.team_env.TeamEnv` stepped in one numpy pass
(:func:`envs.uav_confrontation_v0.vector_env`): the same observation layout, action, reward (shaping and
zero-sum included, from the same functions), and SB3's ``VecEnv`` conventions, as ``DummyVecEnv`` applies
them:

- ``step`` returns ``(obs (B, n L + S) float32, rewards (B,) float32, dones (B,) bool, infos)``; an arena
  whose episode ended (terminated or truncated) is reset at once, its row of ``obs`` is the next episode's
  first observation, and its info holds ``terminal_observation`` (the last observation of the episode) and
  ``TimeLimit.truncated`` (truncated and not terminated), with ``kills``, ``losses``, ``arrivals``,
  ``enemy_arrivals`` and ``episode_reward`` as :class:`TeamEnv` gives them. Every info holds
  ``paper_reward``; the per-drone facts of :class:`TeamEnv` (positions, blood, reward terms, ...) are
  added only with ``drone_facts=True`` (building B dicts of arrays a step costs more than the physics).
- Seeds: ``seed(s)`` then ``reset()`` seeds arena b as ``TeamEnv.reset(seed=s + b)`` does (SB3's
  ``VecEnv.seed`` convention): its hit rolls from ``SeedSequence(s + b)``'s first child, a scripted random
  opponent's draws from the second. Without a new seed the arenas' generators carry on, as a
  ``TeamEnv`` reset without a seed does.
- The opponent acts for every arena in one batched call (``predict`` on ``(B, n L + S)`` observations):
  a frozen SB3 policy runs one forward pass for the B arenas. An opponent with its own generator (a
  ``seed`` method: ``"random"``, :class:`~selfplay.teamview.opponents.NoisyTeam`) is copied per arena and
  acts arena by arena, each copy from its own generator, so the random streams stay per arena.

Agreement with B :class:`TeamEnv` in SB3's ``DummyVecEnv`` (``tests/test_team_vec_env.py``): bit for bit
with a scripted or per-arena opponent, through episode ends and auto-resets. A neural opponent's batched
forward pass rounds differently from B one-row passes (torch's float32 matrix products, a few 1e-7 on the
actions), so with one the trajectories agree to that rounding, not bit for bit; with B = 1 they are
identical.
"""

from __future__ import annotations

import copy
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from envs import uav_confrontation_v0
from envs.config import UAVConfig
from envs.observations import observation_bound
from envs.rewards import distance_reward
from envs.world import TEAMS
from selfplay.scenarios.uav import distance_level, team_observations
from selfplay.teamview.opponents import make_opponent
from selfplay.teamview.team_env import team_layout


def training_reward(team_reward: np.ndarray, r_distance: np.ndarray, terminated, potential, team_id: int,
                    own_index: np.ndarray, enemy_index: np.ndarray, shaping_gamma: float | None, zero_sum: bool):
    """(paper reward, training reward, next potential) of one step, for one arena or B (leading axes).

    The paper reward is docs/environment.md#rewards's team reward; the training reward subtracts the enemy's when zero-sum and adds
    the shaping ``γ Phi(s') - Phi(s)`` (``Phi = 0`` at termination) when ``shaping_gamma`` is set.
    """
    paper = team_reward[..., team_id]
    reward = paper - team_reward[..., 1 - team_id] if zero_sum else paper
    next_potential = potential
    if shaping_gamma is not None:
        # potential-based shaping r + gamma Phi(s') - Phi(s) (Ng et al. 1999), Phi = 0 at termination, so the
        # optimal policy of the discounted task is unchanged; docs/experiments.md
        level = distance_level(r_distance, own_index, enemy_index, zero_sum) / (1.0 - shaping_gamma)
        next_potential = np.where(terminated, 0.0, level)
        reward = reward + shaping_gamma * next_potential - potential
    return paper, reward, next_potential


def _arena_indices(indices: VecEnvIndices, num_envs: int) -> list[int]:
    """The arenas ``indices`` names, as SB3's ``VecEnv`` methods read it: None is every arena, an int one arena."""
    if indices is None:
        return list(range(num_envs))
    if isinstance(indices, int):
        return [indices]
    return list(indices)


def _check_team(team: str) -> int:
    if team not in TEAMS:
        raise ValueError(f"team must be one of {TEAMS}, got {team!r}")
    return TEAMS.index(team)


class TeamVecEnv(VecEnv):
    """One team in ``num_envs`` arenas as an SB3 ``VecEnv``; the other team is a frozen opponent (module
    docstring)."""

    def __init__(self, team: str, opponent: Any = "idle", num_envs: int = 1, config: UAVConfig | None = None,
                 shaping_gamma: float | None = None, zero_sum: bool = False, drone_facts: bool = False,
                 **env_config: Any):
        if shaping_gamma is not None and not (isinstance(shaping_gamma, (int, float))
                                              and not isinstance(shaping_gamma, bool) and 0.0 <= shaping_gamma < 1.0):
            raise ValueError(f"shaping_gamma must be None or a number in [0, 1), got {shaping_gamma!r}")
        if not isinstance(zero_sum, bool):
            raise ValueError(f"zero_sum must be a bool, got {zero_sum!r}")
        self.team_id = _check_team(team)
        self.team = team
        self.enemy = TEAMS[1 - self.team_id]
        self.shaping_gamma = None if shaping_gamma is None else float(shaping_gamma)
        self.zero_sum = zero_sum
        self.drone_facts = bool(drone_facts)
        self.vector_env = uav_confrontation_v0.vector_env(num_envs, config=config, **env_config)
        self.config = self.vector_env.config
        self.render_mode = None
        world = self.vector_env.world
        n, local, state = team_layout(self.config)
        self.n_agents, self.local_obs_dim, self.state_dim = n, local, state
        self.own_index = np.flatnonzero(world.team_index == self.team_id)
        self.enemy_index = np.flatnonzero(world.team_index != self.team_id)
        bound = observation_bound(self.config)
        observation_space = gym.spaces.Box(-bound, bound, (n * local + state,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (3 * n,), np.float32)
        super().__init__(self.vector_env.num_envs, observation_space, action_space)
        b = self.num_envs
        self._next_seeds: list[int | None] = [None] * b  # what seed() set for the next reset (VecEnv.seed)
        self._episode_reward = np.zeros(b)
        self._potential = np.zeros(b)
        self._opponent_obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        self._joint = np.zeros((b, 2 * n, 3))
        self._arena_opponent_seeds: list[int] | None = None
        self.set_opponent(opponent)

    # ------------------------------------------------------------------ opponent
    def set_opponent(self, opponent: Any) -> None:
        """Replace the frozen opponent (a scripted name, a .zip path, an SB3 model, or a predictor)."""
        self.opponent = make_opponent(opponent, 3 * self.n_agents, config=self.config)
        # an opponent with its own generator acts arena by arena, one copy (one generator) an arena
        self._arena_opponents = ([copy.deepcopy(self.opponent) for _ in range(self.num_envs)]
                                 if hasattr(self.opponent, "seed") else None)
        if self._arena_opponents is not None and self._arena_opponent_seeds is not None:
            for arena_opponent, seed in zip(self._arena_opponents, self._arena_opponent_seeds):
                arena_opponent.seed(seed)

    def _opponent_actions(self) -> np.ndarray:
        obs = self._opponent_obs
        if self._arena_opponents is not None:
            actions = np.stack([np.asarray(op.predict(o, deterministic=True)[0], dtype=np.float64)
                                for op, o in zip(self._arena_opponents, obs)])
        else:
            actions = np.asarray(self.opponent.predict(obs, deterministic=True)[0], dtype=np.float64)
        return np.broadcast_to(actions.reshape(-1, self.n_agents, 3), (self.num_envs, self.n_agents, 3))

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """SB3's ``VecEnv.seed``: arena b is seeded with ``seed + b`` (a random ``seed`` for None) at the next
        reset."""
        self._next_seeds = list(super().seed(seed))
        return list(self._next_seeds)

    def reset(self):
        seeds = self._next_seeds
        venv = self.vector_env
        if any(s is not None for s in seeds):
            if any(s is None for s in seeds):
                raise ValueError("seed every arena or none (VecEnv.seed seeds them all)")
            children = [np.random.SeedSequence(s).spawn(2) for s in seeds]
            env_seeds = [int(c[0].generate_state(1)[0]) for c in children]
            self._arena_opponent_seeds = [int(c[1].generate_state(1)[0]) for c in children]
            venv.reset(seed=env_seeds)
            if self._arena_opponents is not None:
                for arena_opponent, seed in zip(self._arena_opponents, self._arena_opponent_seeds):
                    arena_opponent.seed(seed)
        else:
            venv.reset()
        self._next_seeds = [None] * self.num_envs  # a seed applies to one reset, as in SB3's VecEnvs
        self._episode_reward = np.zeros(self.num_envs)
        self._start_potential(np.ones(self.num_envs, dtype=bool))
        obs, self._opponent_obs = self._observations()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def _observations(self) -> tuple[np.ndarray, np.ndarray]:
        venv = self.vector_env
        return team_observations(venv.world, venv.last_observations, self.own_index, self.enemy_index,
                                 (self.team, self.enemy))

    def _start_potential(self, arenas: np.ndarray) -> None:
        if self.shaping_gamma is None:
            return
        world = self.vector_env.world
        level = self.config.k_distance * distance_reward(
            world._target_distance, world.start_target_distance, self.config.complete_distance)
        start = distance_level(level, self.own_index, self.enemy_index, self.zero_sum) / (1.0 - self.shaping_gamma)
        self._potential = np.where(arenas, start, self._potential)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        action = np.asarray(self._actions, dtype=np.float64)
        shape = (self.num_envs,) + self.action_space.shape
        if action.shape != shape:
            raise ValueError(f"{self.team} team actions must have shape {shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            bad = np.flatnonzero(~np.isfinite(action).all(axis=1)).tolist()
            raise ValueError(f"{self.team} team action holds NaN or inf (arenas {bad})")
        joint = self._joint
        joint[:, self.own_index] = action.reshape(self.num_envs, self.n_agents, 3)
        joint[:, self.enemy_index] = self._opponent_actions()
        venv = self.vector_env
        facts = venv.advance(joint)
        terminated, truncated = facts.terminated, facts.truncated
        paper, reward, self._potential = training_reward(
            facts.team_reward, facts.r_distance, terminated, self._potential, self.team_id, self.own_index,
            self.enemy_index, self.shaping_gamma, self.zero_sum)
        self._episode_reward = self._episode_reward + paper
        obs, self._opponent_obs = self._observations()
        infos = [{"paper_reward": r, "TimeLimit.truncated": False} for r in paper.tolist()]  # ended: set below
        if self.drone_facts:
            self._add_drone_facts(infos, facts)
        ended = terminated | truncated
        if ended.any():
            world = venv.world
            for b in np.flatnonzero(ended):
                info = infos[b]
                info["kills"] = int((~world._alive[b, self.enemy_index]).sum())
                info["losses"] = int((~world._alive[b, self.own_index]).sum())
                info["arrivals"] = int(world._reached[b, self.own_index].sum())
                info["enemy_arrivals"] = int(world._reached[b, self.enemy_index].sum())
                info["episode_reward"] = float(self._episode_reward[b])
                info["TimeLimit.truncated"] = bool(truncated[b] and not terminated[b])
                info["terminal_observation"] = obs[b].copy()
            venv.reset_arenas(ended)
            self._episode_reward = np.where(ended, 0.0, self._episode_reward)
            self._start_potential(ended)
            obs, self._opponent_obs = self._observations()
        return obs, reward.astype(np.float32), ended.copy(), infos

    def _add_drone_facts(self, infos: list[dict], facts) -> None:
        """The per-drone facts of :meth:`TeamEnv._team_facts`, arena by arena (fresh arrays)."""
        world, i = self.vector_env.world, self.own_index
        arrays = {"position": world._positions[:, i], "velocity": world._velocities[:, i],
                  "blood": world._blood[:, i], "alive": world._alive[:, i], "reached": world._reached[:, i],
                  "hits_dealt": world._hits_dealt[:, i], "hits_taken": world._hits_taken[:, i],
                  **{key: getattr(facts, key)[:, i] for key in ("r_collision", "r_detect", "r_attack", "r_distance")},
                  "collided": facts.collided[:, i]}
        for b, info in enumerate(infos):
            info.update({key: value[b] for key, value in arrays.items()})

    def close(self) -> None:
        self.vector_env.close()

    # ------------------------------------------------------------------ attributes (one object serves all arenas)
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in _arena_indices(indices, self.num_envs)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if _arena_indices(indices, self.num_envs) != list(range(self.num_envs)):
            raise ValueError(f"set_attr({attr_name!r}) applies to every arena of a TeamVecEnv, not to some")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        if method_name == "set_opponent":
            if _arena_indices(indices, self.num_envs) != list(range(self.num_envs)):
                raise ValueError("set_opponent applies to every arena of a TeamVecEnv, not to some")
            self.set_opponent(*method_args, **method_kwargs)
            return [None] * self.num_envs
        raise ValueError(f"TeamVecEnv has no per-arena method {method_name!r}; call it on the TeamVecEnv itself")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in _arena_indices(indices, self.num_envs)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
