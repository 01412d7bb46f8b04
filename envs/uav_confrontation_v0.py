"""UAV confrontation, version 0: two teams of drones in a 3D arena with moving cylinders (PettingZoo).

=================  ==========================================================================
Import             ``from envs import uav_confrontation_v0``; ``uav_confrontation_v0.parallel_env(**config)``
API                PettingZoo ``ParallelEnv``
Agents             ``red_0..red_{n-1}``, ``blue_0..blue_{n-1}`` (n = ``n_per_team``, default 4)
Action space       ``Box(-1, 1, (3,), float32)`` per drone: (psi, theta, phi) -> tangent angle, yaw and
                   pitch offsets of the disturbed flow field (docs/environment.md#action-and-constraints). Blue reads its action mirrored
                   in x, so an action means the same manoeuvre for either team.
Observation space  ``Box(-B, B, (31,), float32)`` (``obs_mode="extended"``) or ``(11,)`` (``"paper"``:
                   the paper's 9 numbers, then the alive and done flags); layout in
                   :mod:`envs.observations`; egocentric (blue mirrored in x). A destroyed or done
                   drone observes zeros plus its flags (docs/environment.md#observations). B bounds every entry: arena
                   diagonal + speeds + 1
State              ``state()``: every drone's position, velocity, blood, alive, done and every
                   obstacle's centre and velocity, world frame, red first (``Box`` of 90 numbers at 4v4)
Reward             per drone per step r = r_c + r_d + r_a + r_e (docs/environment.md#rewards); the team reward is in
                   ``infos[agent]["team_reward"]``
Termination        a drone terminates when destroyed or done (target reached or L_max flown) and leaves
                   ``agents``, and the game too: it no longer collides, is no one's nearest neighbour,
                   enemy or teammate, and neither detects nor is detected; the episode ends when a team
                   has no drone alive or every drone is done or destroyed; truncation after
                   ``max_steps`` (5000)
Render             ``render_mode="rgb_array"`` (3D matplotlib picture) or ``"human"`` (shown in a window)
Arguments          every field of :class:`envs.config.UAVConfig` as a keyword, plus ``render_mode``;
                   or ``config=UAVConfig(...)``
Version history    v0: first release. v0, revision 2: contact with a cylinder is measured
                   to the solid cylinder (lid and rim included, docs/environment.md#rewards), in r_c and in the
                   observations; ``paper`` observations grow from 9 to 11 numbers (the two flags).
                   Snapshots trained on ``paper`` observations before it do not fit
=================  ==========================================================================

``infos[agent]`` holds ``position``, ``velocity``, ``blood``, ``alive``, ``reached``, ``collided`` (this
step), ``hits_dealt``, ``hits_taken`` (cumulative), the reward terms ``r_collision``, ``r_detect``,
``r_attack``, ``r_distance`` and ``team_reward``. ``env.unwrapped.world`` exposes the state as read-only
arrays (``positions``, ``velocities``, ``blood``, ``alive``, ``obstacle_centers``, ...);
``last_observations`` holds every drone's latest local observation (inactive ones included) and
``last_facts`` the last step's :class:`envs.world.StepFacts` (team rewards, detections, hits).

Randomness: the only random draws are the hit rolls, taken from the env's own generator seeded by
``reset(seed=...)``.

Many arenas: ``vector_env(num_envs=B, **config)`` (:class:`UAVConfrontationVectorEnv`) steps B arenas in one
numpy pass over a :class:`envs.world.World` of B arenas, with arrays instead of dicts (arena axis first),
one generator per arena and its own auto-reset. Arena b computes bit for bit what a single env seeded with
the same seed computes, through episode ends and resets (``tests/test_vector_env.py``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .config import UAVConfig
from .observations import obs_dim, observation_bound, state_dim
from .world import TEAMS, World

ENV_NAME = "uav_confrontation_v0"
ENV_REVISION = 2
"""The revision of v0 (see the version history above). Policy snapshots record it and refuse another: raise it
whenever a change makes an old snapshot's observations or actions mean something else."""


def resolve_config(config: UAVConfig | None, overrides: dict[str, Any]) -> UAVConfig:
    """The validated scenario of a ``config`` (or None) and keyword overrides.

    :raises ValueError: for a non-UAVConfig ``config``, an unknown field or an impossible value.
    """
    if config is None:
        config = UAVConfig.from_dict(overrides)
    elif overrides:
        config = config.replace(**overrides)
    if not isinstance(config, UAVConfig):
        raise ValueError(f"config must be a UAVConfig, got {type(config).__name__}")
    return config


class UAVConfrontationEnv(ParallelEnv):
    """The parallel env: a thin layer over :class:`envs.world.World`."""

    metadata = {"render_modes": ["human", "rgb_array"], "name": ENV_NAME, "revision": ENV_REVISION,
                "render_fps": 10, "is_parallelizable": True}

    def __init__(self, config: UAVConfig | None = None, render_mode: str | None = None, **overrides: Any):
        config = resolve_config(config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: must be one of {self.metadata['render_modes']} or None")
        self.config = config
        self.render_mode = render_mode
        self.world = World(config)
        self.possible_agents = list(self.world.agent_names)
        self.agent_index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agent_team = {name: TEAMS[self.world.team_index[i]] for i, name in enumerate(self.possible_agents)}
        local = obs_dim(config.obs_mode)
        bound = observation_bound(config)
        self._observation_spaces = {
            a: spaces.Box(-bound, bound, (local,), np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, (3,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-bound, bound, (state_dim(config.n_agents, config.n_obstacles),), np.float32)
        self.agents: list[str] = []
        self.np_random, _ = seeding.np_random(None)
        self._zero_actions = np.zeros((config.n_agents, 3))
        self._renderer = None
        self.last_facts = None
        self.last_observations: np.ndarray | None = None
        self.trails: list[np.ndarray] = []

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or not hasattr(self, "_seeded"):
            self.np_random, _ = seeding.np_random(seed)
            self._seeded = True
        self.world.reset()
        self.agents = list(self.possible_agents)
        self.trails = [self.world.positions.copy()]
        obs = self._observation_dict()
        infos = {a: {} for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        names = self.agents
        facts = self._advance(self._action_array(actions))
        # while every drone still flies the rows are already in agent order: no gather
        index = slice(None) if len(names) == self.world.n_agents else [self.agent_index[a] for a in names]
        obs = dict(zip(names, self.last_observations[index]))
        rewards = dict(zip(names, facts.drone_reward[index].tolist()))
        if facts.terminated:
            terminations = dict.fromkeys(names, True)
        else:
            terminations = dict(zip(names, facts.finished[index].tolist()))
        truncations = dict.fromkeys(names, facts.truncated)
        infos = self._info_dict(names, index, facts)
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def advance(self, actions: np.ndarray):
        """Step with one ``(N, 3)`` array holding every drone's action (rows of inactive drones are ignored),
        without building PettingZoo's dicts: the fast path of :meth:`step`, used by the team view.

        Updates ``agents``, ``last_observations``, ``last_facts`` and the trails as :meth:`step` does.

        :raises ValueError: for a wrong shape or a NaN / inf in an active drone's row.
        """
        if not self.agents:
            raise RuntimeError("advance() called on a finished episode; call reset() first")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self._zero_actions.shape:
            raise ValueError(f"actions must have shape {self._zero_actions.shape}, got {actions.shape}")
        world = self.world
        active = world._alive & ~world._done
        finite = np.isfinite(actions).all(axis=1)
        if not (finite | ~active).all():
            bad = [self.possible_agents[i] for i in np.flatnonzero(active & ~finite)]
            raise ValueError(f"action for {', '.join(bad)} holds NaN or inf")
        return self._advance(actions if finite.all() else np.where(finite[:, None], actions, 0.0))

    def _advance(self, actions: np.ndarray):
        """:meth:`advance` on a validated ``(N, 3)`` float array with every row finite."""
        world = self.world
        facts = world.step(actions, self.np_random)
        self.last_facts = facts
        self.trails.append(world._positions.copy())
        self.last_observations = np.ascontiguousarray(world.observations(), dtype=np.float32)
        if facts.terminated or facts.truncated:
            self.agents = []
        elif len(self.agents) + np.count_nonzero(facts.finished) != world.n_agents:  # drones only ever leave
            self.agents = [a for a in self.agents if not facts.finished[self.agent_index[a]]]
        return facts

    def state(self) -> np.ndarray:
        return self.world.state("red").astype(np.float32)

    def render(self):
        if self.render_mode is None:
            raise ValueError("render() needs render_mode='rgb_array' or 'human' at construction")
        if self._renderer is None:
            from .render import Renderer
            self._renderer = Renderer(self.config, human=self.render_mode == "human")
        return self._renderer.draw(self.world, self.trails)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers
    def _action_array(self, actions: dict[str, Any]) -> np.ndarray:
        """The ``(N, 3)`` float64 action array of an action dict: finite, zero rows for drones not in it."""
        try:
            values = np.asarray(list(actions.values()), dtype=np.float64)
            in_order = list(actions) == self.possible_agents
            index = None if in_order else [self.agent_index[agent] for agent in actions]
        except (KeyError, ValueError, TypeError):
            values = None
        if (values is None or values.shape != (len(actions), 3)
                or np.count_nonzero(np.isfinite(values)) != values.size):
            self._raise_bad_action(actions)
        if index is None:  # every drone, in agent order
            return values
        out = self._zero_actions.copy()
        if index:
            out[index] = values
        return out

    def _raise_bad_action(self, actions: dict[str, Any]) -> None:
        for agent, action in actions.items():
            if agent not in self.agent_index:
                raise ValueError(f"unknown agent {agent!r} in actions")
            try:
                a = np.asarray(action, dtype=np.float64)
            except (ValueError, TypeError) as exc:
                raise ValueError(f"action for {agent} is not numeric: {action!r}") from exc
            if a.shape != (3,):
                raise ValueError(f"action for {agent} must have shape (3,), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"action for {agent} holds NaN or inf: {a.tolist()}")

    def _observation_dict(self) -> dict[str, np.ndarray]:
        obs = np.ascontiguousarray(self.world.observations(), dtype=np.float32)
        self.last_observations = obs
        return dict(zip(self.agents, obs[[self.agent_index[a] for a in self.agents]]))

    def _info_dict(self, names, index, facts) -> dict[str, dict]:
        """Each live agent's info (module docstring); ``index`` gives their rows, a slice while all fly."""
        w = self.world
        # rows of fresh (N, 3) arrays: the infos never alias the world's state
        position, velocity = w._pos.T.copy(), w._vel.T.copy()
        blood, alive, reached = w._blood.tolist(), w._alive.tolist(), w._reached.tolist()
        collided, dealt, taken = facts.collided.tolist(), w._hits_dealt.tolist(), w._hits_taken.tolist()
        r_collision, r_detect = facts.r_collision.tolist(), facts.r_detect.tolist()
        r_attack, r_distance = facts.r_attack.tolist(), facts.r_distance.tolist()
        team_reward = facts.team_reward[w.team_index].tolist()
        rows = range(len(names)) if isinstance(index, slice) else index
        return {agent: {"position": position[i], "velocity": velocity[i], "blood": blood[i], "alive": alive[i],
                        "reached": reached[i], "collided": collided[i], "hits_dealt": dealt[i],
                        "hits_taken": taken[i], "r_collision": r_collision[i], "r_detect": r_detect[i],
                        "r_attack": r_attack[i], "r_distance": r_distance[i], "team_reward": team_reward[i]}
                for agent, i in zip(names, rows)}


class UAVConfrontationVectorEnv:
    """B arenas of the confrontation stepped together (``vector_env(num_envs=B, **config)``).

    Arrays, arena axis first (N drones, L = local observation length, in ``possible_agents`` order):

    - :meth:`reset` -> ``(observations (B, N, L) float32, infos)``.
    - :meth:`step` with ``(B, N, 3)`` actions -> ``(observations, rewards (B, N), terminations (B, N),
      truncations (B, N), infos)``; rows of drones that had already left the episode are ignored on input
      and hold the world's values on output (``infos["agent_mask"]`` marks the drones the single env would
      report: those still in ``agents`` when the step began).
    - **Auto-reset** (SB3's and Gymnasium < 1.0's same-step convention): an arena whose episode ended in
      this step is reset before :meth:`step` returns, so its row of ``observations`` is the next episode's
      first observation; ``infos["final_observation"]`` holds every arena's observation before any reset
      and ``infos["episode_done"]`` the ``(B,)`` mask of the arenas that ended (terminated or truncated).
    - ``infos["team_reward"]`` is ``(B, 2)`` (red, blue); :attr:`last_facts` the step's batched
      :class:`envs.world.StepFacts` (before the resets).

    Seeds: ``reset(seed=s)`` seeds arena b with ``s + b`` (Gymnasium's vector convention), or with
    ``seed[b]`` for a sequence of B seeds; each arena draws its hit rolls only from its own generator, which
    carries on over auto-resets, exactly as a single env reset without a new seed does. So arena b matches
    ``parallel_env(**config)`` reset with the same seed, then reset without one after every episode.

    The lower-level :meth:`advance` steps without resetting and :meth:`reset_arenas` resets chosen arenas
    (the team view uses them to read the final state first).
    """

    metadata = {"name": ENV_NAME + "_vector", "autoreset": "same-step"}

    def __init__(self, num_envs: int, config: UAVConfig | None = None, **overrides: Any):
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        config = resolve_config(config, overrides)
        self.num_envs = int(num_envs)
        self.config = config
        self.world = World(config, n_arenas=self.num_envs)
        self.possible_agents = list(self.world.agent_names)
        n, local = config.n_agents, obs_dim(config.obs_mode)
        bound = observation_bound(config)
        self.single_observation_space = spaces.Box(-bound, bound, (local,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-bound, bound, (self.num_envs, n, local), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, n, 3), np.float32)
        self.state_space = spaces.Box(-bound, bound, (state_dim(config.n_agents, config.n_obstacles),), np.float32)
        self.np_randoms: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._seeded = False
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._initial_observation = np.ascontiguousarray(World(config).observations(), dtype=np.float32)
        self.last_facts = None
        self.last_observations = np.zeros(self.observation_space.shape, dtype=np.float32)

    def _arena_seeds(self, seed: int | Sequence[int]) -> list[int]:
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + b for b in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool)
                                                  for s in seeds):
            raise ValueError(f"seed must be an int or a sequence of {self.num_envs} ints, got {seed!r}")
        return [int(s) for s in seeds]

    def reset(self, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """Reset every arena; a seed reseeds every arena's generator (see the class docstring)."""
        if seed is not None:
            self.np_randoms = [seeding.np_random(s)[0] for s in self._arena_seeds(seed)]
        self.world.reset()
        self._needs_reset[:] = False
        self.last_facts = None
        self.last_observations = np.broadcast_to(
            self._initial_observation, self.observation_space.shape).copy()
        return self.last_observations.copy(), {}

    def advance(self, actions: np.ndarray):
        """Step every arena with ``(B, N, 3)`` actions, without resetting finished arenas; returns the batched
        :class:`envs.world.StepFacts` and updates :attr:`last_observations`.

        :raises ValueError: for a wrong shape or a NaN / inf in an active drone's row.
        :raises RuntimeError: if an arena ended and was not reset (:meth:`reset_arenas`).
        """
        if self._needs_reset.any():
            raise RuntimeError(f"arenas {np.flatnonzero(self._needs_reset).tolist()} need a reset before "
                               "advance(); call reset() or reset_arenas()")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}, got {actions.shape}")
        world = self.world
        finite = np.isfinite(actions).all(axis=-1)
        if not finite.all():
            active = world._alive & ~world._done
            if not (finite | ~active).all():
                arena, drone = np.argwhere(active & ~finite)[0]
                raise ValueError(f"action for {self.possible_agents[drone]} in arena {arena} holds NaN or inf")
            actions = np.where(finite[..., None], actions, 0.0)
        facts = world.step(actions, self.np_randoms)
        self.last_facts = facts
        self.last_observations = np.ascontiguousarray(world.observations(), dtype=np.float32)
        self._needs_reset = facts.terminated | facts.truncated
        return facts

    def reset_arenas(self, arenas: np.ndarray) -> None:
        """Start a new episode in the arenas of the ``(B,)`` bool mask (their generators carry on)."""
        arenas = np.asarray(arenas, dtype=bool)
        self.world.reset(arenas)
        self._needs_reset = self._needs_reset & ~arenas
        self.last_observations = np.where(arenas[:, None, None], self._initial_observation, self.last_observations)

    def step(self, actions: np.ndarray):
        """One step of every arena, then auto-reset of the arenas that ended (class docstring)."""
        world = self.world
        agent_mask = world._alive & ~world._done
        facts = self.advance(actions)
        observations = self.last_observations
        ended = facts.terminated | facts.truncated
        terminations = facts.finished | facts.terminated[:, None]
        truncations = np.broadcast_to(facts.truncated[:, None], terminations.shape).copy()
        infos = {"team_reward": facts.team_reward, "agent_mask": agent_mask, "episode_done": ended,
                 "final_observation": observations}
        if ended.any():
            self.reset_arenas(ended)
        return self.last_observations.copy(), facts.drone_reward, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """``(B, S)`` global states from red's side."""
        return self.world.state("red").astype(np.float32)

    def close(self) -> None:
        pass


def vector_env(num_envs: int, **kwargs: Any) -> UAVConfrontationVectorEnv:
    """B = ``num_envs`` arenas stepped together; keywords are :class:`envs.config.UAVConfig` fields (or
    ``config=``). See :class:`UAVConfrontationVectorEnv`."""
    return UAVConfrontationVectorEnv(num_envs, **kwargs)


def parallel_env(**kwargs: Any) -> UAVConfrontationEnv:
    """Create the parallel env; keywords are :class:`envs.config.UAVConfig` fields plus ``render_mode``."""
    return UAVConfrontationEnv(**kwargs)


env = parallel_env
