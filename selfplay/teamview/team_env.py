"""The team view: one team of a two-team scenario as a single Gymnasium "super-agent" env.

``TeamEnv(team, opponent, scenario="uav_confrontation_v0", **env_config)`` plays a registered scenario
(:mod:`selfplay.scenarios`); the other team is driven inside it by a frozen ``opponent`` (see
:mod:`selfplay.teamview.opponents`). ``team`` is one of the scenario's ``teams``.

Observation layout (float32, stable; n = the team's agents, L = its local slice length)::

    [ local obs of agent 0 (L) | local obs of agent 1 (L) | ... | agent n-1 (L) | global state (S) ]

The observation space is a :class:`policies.central_critic.TeamObservationSpace`: a ``Box`` that carries
(n, L), so ``TD3(CentralCriticTD3Policy, env)`` needs no policy kwargs. :func:`team_layout` and the
``n_agents``, ``local_obs_dim``, ``state_dim``, ``agent_action_dim`` attributes give the same numbers.
Action: the agents' actions concatenated in the same order, ``Box(-1, 1, (A n,))``; the scenario maps each
block onto its agent's action space. Reward: the scenario game's team reward (the sum over the team's
agents, except where a scenario defines its own: the UAVs pay docs/environment.md#rewards's team reward, see
:mod:`selfplay.scenarios.uav`). ``info`` holds the game's team facts, ``paper_reward`` (the untransformed
team reward) and, at the episode's end, the game's end facts and ``episode_reward`` (the sum of
``paper_reward``). :meth:`TeamEnv.episode_facts` gives the scenario's ``rounds.csv`` facts, and
``last_team_rewards`` both teams' rewards of the last step.

For the UAV scenario (``uav_confrontation_v0``, the default; bit-for-bit the team view the UAVs had
before the scenario layer): local observations are each drone's egocentric observation
(:mod:`envs.observations`; a destroyed or done drone's slice is zeros plus its flags); the global state is
the team's own view of :meth:`envs.world.World.state` (own drones first, mirrored in x for blue;
S = 9 * 2n + 6 * K, 90 at 4v4); ``info`` holds the per-drone facts and, at the end, ``kills``, ``losses``,
``arrivals``, ``enemy_arrivals``.

Training-reward options: ``zero_sum=True`` pays own minus the enemy's team reward. ``shaping_gamma=γ`` (scenarios with a shaping level; the UAVs: Σ_own r_e) shapes by the potential
``Phi(s) = level(s) / (1 - γ)`` (``r + γ Phi(s') - Phi(s)``, ``Phi = 0`` at termination): the constant
level of the distance term becomes the progress made toward the targets, and the optimal policy of the
γ-discounted task stays the same. ``info["paper_reward"]`` always holds the untransformed reward.
``terminated`` / ``truncated`` come from the episode end.

Randomness: ``reset(seed=...)`` seeds the env (through ``numpy.random.SeedSequence``) and, from the same
seed, a scripted random opponent's own generator.
"""

from __future__ import annotations

from typing import Any

from types import SimpleNamespace

import gymnasium as gym
import numpy as np

from envs.world import TEAMS
from policies.central_critic import TeamObservationSpace
from selfplay.scenarios import DEFAULT_SCENARIO, Scenario, get
from selfplay.teamview.opponents import UAV_SCRIPTED_TEAMS, make_opponent

__all__ = ["TEAMS", "TeamEnv", "team_layout"]


def team_layout(config: Any = None, *, scenario: str | Scenario = DEFAULT_SCENARIO,
                team: str | None = None, **env_config: Any) -> tuple[int, int, int]:
    """(n_agents, local_obs_dim, state_dim) of a team's observation.

    :param config: a :class:`envs.config.UAVConfig` (the UAV scenario, as before), or ``None``.
    :param scenario: the scenario (name or object), when ``config`` is not a UAV config.
    :param team: the team (default: the scenario's first).
    :param env_config: the scenario's env config.
    """
    if config is not None:
        env_config = {"config": config, **env_config}
    game = get(scenario).game(**env_config)
    try:
        layout = game.layouts[team or get(scenario).teams[0]]
    except KeyError:
        raise ValueError(f"team must be one of {get(scenario).teams}, got {team!r}") from None
    finally:
        game.close()
    return layout.n_agents, layout.local_obs_dim, layout.state_dim


class TeamEnv(gym.Env):
    """One team as a Gymnasium env; the other team is a frozen opponent inside it."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, team: str, opponent: Any = "idle", config: Any = None, render_mode: str | None = None,
                 shaping_gamma: float | None = None, zero_sum: bool = False,
                 scenario: str | Scenario = DEFAULT_SCENARIO, **env_config: Any):
        if shaping_gamma is not None and not (isinstance(shaping_gamma, (int, float))
                                              and not isinstance(shaping_gamma, bool) and 0.0 <= shaping_gamma < 1.0):
            raise ValueError(f"shaping_gamma must be None or a number in [0, 1), got {shaping_gamma!r}")
        self.shaping_gamma = None if shaping_gamma is None else float(shaping_gamma)
        if not isinstance(zero_sum, bool):
            raise ValueError(f"zero_sum must be a bool, got {zero_sum!r}")
        self.zero_sum = zero_sum
        self._potential = 0.0
        self.scenario = get(scenario)
        teams = self.scenario.teams
        if team not in teams:
            raise ValueError(f"team must be one of {teams}, got {team!r}")
        self.team_id = teams.index(team)
        self.team = team
        self.enemy = teams[1 - self.team_id]
        if config is not None:
            env_config = {"config": config, **env_config}
        if render_mode is not None:
            env_config = {**env_config, "render_mode": render_mode}
        self.game = self.scenario.game(**env_config)
        self.parallel_env = self.game.parallel_env
        self.config = getattr(self.parallel_env, "config", None)  # the UAVConfig for the UAVs
        self.render_mode = render_mode
        layout, enemy_layout = self.game.layouts[team], self.game.layouts[self.enemy]
        self.n_agents, self.local_obs_dim = layout.n_agents, layout.local_obs_dim
        self.state_dim, self.agent_action_dim = layout.state_dim, layout.agent_action_dim
        self.own_names = list(self.game.agents[team])
        self.enemy_names = list(self.game.agents[self.enemy])
        agents = list(self.parallel_env.possible_agents)
        self.own_index = np.array([agents.index(a) for a in self.own_names])  # rows in possible_agents' order
        self.enemy_index = np.array([agents.index(a) for a in self.enemy_names])
        low, high = self.game.observation_bounds(team)
        self.observation_space = TeamObservationSpace(low, high, (layout.obs_dim,), n_agents=layout.n_agents,
                                                      local_obs_dim=layout.local_obs_dim, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (layout.action_dim,), np.float32)
        self.enemy_action_dim = enemy_layout.action_dim
        self._episode_reward = 0.0
        self.last_team_rewards: dict[str, float] = {t: 0.0 for t in teams}
        self._seed_sequence = np.random.SeedSequence()
        self._opponent_obs: np.ndarray | None = None
        self.set_opponent(opponent)

    # ------------------------------------------------------------------ opponent
    def set_opponent(self, opponent: Any) -> None:
        """Replace the frozen opponent (a scripted name, a .safetensors snapshot path, an SB3 model, or a predictor).

        :raises ValueError: for a snapshot that does not fit the enemy's side of this env (layout, observation
            size, env revision, scenario).
        """
        if self.config is None and isinstance(opponent, str) and opponent in UAV_SCRIPTED_TEAMS:
            raise ValueError(f"the scripted team {opponent!r} flies drones: it needs the uav_confrontation_v0 "
                             f"scenario, not {self.scenario.name!r}")
        resolved = make_opponent(opponent, self.enemy_action_dim, config=self.config, scenario=self.scenario,
                                 team=self.enemy, layout=self.game.layouts[self.enemy])
        snapshot = getattr(resolved, "snapshot", None)
        if snapshot is not None:
            snapshot.check_fits(self.enemy_view())
        self.opponent = resolved

    def enemy_view(self) -> SimpleNamespace:
        """The enemy team's side of this env, as a snapshot of the opponent must fit it."""
        layout = self.game.layouts[self.enemy]
        return SimpleNamespace(
            observation_space=gym.spaces.Box(-np.inf, np.inf, (layout.obs_dim,), np.float32),
            action_space=gym.spaces.Box(-1.0, 1.0, (layout.action_dim,), np.float32),
            n_agents=layout.n_agents, local_obs_dim=layout.local_obs_dim, parallel_env=self.parallel_env,
            scenario=self.scenario.name)

    # ------------------------------------------------------------------ gym API
    def _observe(self) -> np.ndarray:
        observations = self.game.observations()
        self._opponent_obs = observations[self.enemy]
        return observations[self.team]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed_sequence = np.random.SeedSequence(seed)
            env_seed, opponent_seed = (int(s.generate_state(1)[0]) for s in self._seed_sequence.spawn(2))
            self.game.reset(env_seed)
            if hasattr(self.opponent, "seed"):
                self.opponent.seed(opponent_seed)
        else:
            self.game.reset(None)
        self._episode_reward = 0.0
        if self.shaping_gamma is not None:
            self._potential = self._potential_of(self.game.shaping_level(self.team, self.zero_sum))
        obs = self._observe()
        return obs, self.game.team_info(self.team)

    def _potential_of(self, level: float) -> float:
        """Phi(s) = (the team's shaping level in state s) / (1 - gamma)."""
        return level / (1.0 - self.shaping_gamma)

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"{self.team} team action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"{self.team} team action holds NaN or inf")
        enemy_action, _ = self.opponent.predict(self._opponent_obs, deterministic=True)
        outcome = self.game.step({self.team: action, self.enemy: np.asarray(enemy_action, dtype=np.float64)})
        self.last_team_rewards = dict(outcome.rewards)
        reward = float(outcome.rewards[self.team])
        self._episode_reward += reward
        terminated, truncated = outcome.terminated, outcome.truncated
        obs = self._observe()
        info = self.game.team_info(self.team)
        info["paper_reward"] = reward
        if self.zero_sum:  # train on the margin the evaluation judges: own team reward minus the enemy's
            reward = reward - float(outcome.rewards[self.enemy])
        if self.shaping_gamma is not None:
            # potential-based shaping r + gamma Phi(s') - Phi(s) (Ng et al. 1999), Phi = 0 at termination, so the
            # optimal policy of the discounted task is unchanged; docs/experiments.md
            next_potential = 0.0 if terminated else self._potential_of(
                self.game.shaping_level(self.team, self.zero_sum))
            reward = reward + self.shaping_gamma * next_potential - self._potential
            self._potential = next_potential
        if terminated or truncated:
            info.update(self.game.end_info(self.team))
            info["episode_reward"] = self._episode_reward
        return obs, reward, terminated, truncated, info

    def episode_facts(self) -> dict[str, int | float]:
        """The scenario's per-episode facts (its ``fact_columns``) of the episode so far."""
        return self.game.episode_facts()

    def render(self):
        return self.game.render()

    def close(self):
        self.game.close()

