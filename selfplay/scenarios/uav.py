"""``uav_confrontation_v0``: the paper's drone confrontation (the default scenario).

Teams ``("red", "blue")``, ``n_per_team`` drones each. Its game, :class:`UAVGame`, keeps the team view the
UAVs had before the scenario layer, to the last bit (``tests/test_uav_regression.py``):

* observation: the team's drones' local observations (drone 0 first), then the team's own view of
  :meth:`envs.world.World.state` (own drones first, mirrored in x for blue), bounded by
  :func:`envs.observations.observation_bound`;
* action: 3 numbers per drone, passed to the env as they are (the env maps them, docs/environment.md#action-and-constraints);
* reward: docs/environment.md#rewards's team reward (own drone rewards, destroyed drones' r_e included, minus the enemy's
  attack rewards: the λ term), not a plain sum over the drones;
* shaping level: the team's summed r_e (minus the enemy's when zero-sum), for ``TeamEnv(shaping_gamma=...)``;
* ``info``: the team's per-drone facts (arrays in drone order); at the episode's end ``kills``,
  ``losses``, ``arrivals``, ``enemy_arrivals``;
* facts for ``rounds.csv``: ``red_kills``, ``blue_kills``, ``red_arrivals``, ``blue_arrivals`` (kills =
  enemy drones destroyed, arrivals = own drones at their targets).

Env config: every field of :class:`envs.config.UAVConfig`, or ``config=UAVConfig(...)``, plus
``render_mode``.

Training defaults (:data:`UAV_TRAINING_DEFAULTS`, the scenario's ``training_defaults``): the actor learns a
residual over the scripted ``intercept`` team at a quarter of the action's authority, on the zero-sum training
reward (the reported reward stays the paper's; ``docs/design.md#learner``).
``--training action_prior=null --training zero_sum=false`` trains the paper's bare actor over the flow field (the
scale falls back to 1 without a prior).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from envs import uav_confrontation_v0
from envs.observations import obs_dim, observation_bound, state_dim
from envs.rewards import distance_reward
from envs.world import TEAMS
from selfplay.scenarios.registry import Scenario, StepOutcome, TeamGame, TeamLayoutSpec, register

UAV_FACT_COLUMNS = ("red_kills", "blue_kills", "red_arrivals", "blue_arrivals")
UAV_TRAINING_DEFAULTS = {"action_prior": "intercept", "action_prior_scale": 0.25, "zero_sum": True}
"""The training settings the drones train with unless ``--training`` says otherwise (module docstring)."""
UAV_BARE_LEARNER = {"action_prior": None, "zero_sum": False}
"""The training overrides that undo :data:`UAV_TRAINING_DEFAULTS`: the paper's bare actor over the flow field."""


def team_observations(world, local: np.ndarray, own_index: np.ndarray, enemy_index: np.ndarray,
                      views: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """(own team's observation, enemy team's observation), each in its team's layout (module docstring).

    :param world: the :class:`envs.world.World` (one arena, or B: then both are ``(B, n * L + S)``).
    :param local: its ``(..., N, L)`` float32 local observations.
    :param views: (own team, enemy team).
    """
    own_state, enemy_state = world.states(views)
    lead = local.shape[:-2]
    own = np.concatenate((local[..., own_index, :].reshape(lead + (-1,)), own_state.astype(np.float32)), axis=-1)
    enemy = np.concatenate((local[..., enemy_index, :].reshape(lead + (-1,)), enemy_state.astype(np.float32)),
                           axis=-1)
    return own, enemy


def distance_level(r_distance: np.ndarray, own_index: np.ndarray, enemy_index: np.ndarray, zero_sum: bool):
    """The r_e part of the training reward: the own team's sum over its drones (minus the enemy's when
    zero-sum); ``r_distance`` is ``(..., N)``."""
    level = r_distance[..., own_index].sum(axis=-1)
    return level - r_distance[..., enemy_index].sum(axis=-1) if zero_sum else level


class UAVGame(TeamGame):
    """The UAV confrontation as both teams see it, over the env's fast path (:meth:`advance`)."""

    def __init__(self, scenario: Scenario, **env_config: Any):
        self.scenario = scenario
        self.parallel_env = penv = uav_confrontation_v0.parallel_env(**env_config)
        self.config = config = penv.config
        world = penv.world
        layout = TeamLayoutSpec(n_agents=config.n_per_team, local_obs_dim=obs_dim(config.obs_mode),
                                state_dim=state_dim(config.n_agents, config.n_obstacles), agent_action_dim=3)
        self.layouts = {team: layout for team in TEAMS}
        self.index = {team: np.flatnonzero(world.team_index == k) for k, team in enumerate(TEAMS)}
        self.agents = {team: [world.agent_names[i] for i in self.index[team]] for team in TEAMS}
        self._joint_action = np.zeros((config.n_agents, 3))
        self._stepped = False

    def observation_bounds(self, team: str):
        bound = observation_bound(self.config)
        return -bound, bound

    def reset(self, seed: int | None) -> None:
        if seed is None:
            self.parallel_env.reset()
        else:
            self.parallel_env.reset(seed=seed)
        self._stepped = False

    def observations(self) -> dict[str, np.ndarray]:
        penv = self.parallel_env
        red, blue = team_observations(penv.world, penv.last_observations, self.index["red"], self.index["blue"],
                                      TEAMS)
        return {"red": red, "blue": blue}

    def step(self, actions: Mapping[str, np.ndarray]) -> StepOutcome:
        joint = self._joint_action
        n = self.config.n_per_team
        for team in TEAMS:
            joint[self.index[team]] = np.asarray(actions[team], dtype=np.float64).reshape(n, 3)
        self.parallel_env.advance(joint)
        self._stepped = True
        facts = self.parallel_env.last_facts
        return StepOutcome({team: float(facts.team_reward[k]) for k, team in enumerate(TEAMS)},
                           bool(facts.terminated), bool(facts.truncated))

    def team_info(self, team: str) -> dict[str, Any]:
        world, facts = self.parallel_env.world, self.parallel_env.last_facts
        i = self.index[team]
        out = {  # fancy indexing copies: the info never aliases the world's arrays
            "position": world._positions[i], "velocity": world._velocities[i], "blood": world._blood[i],
            "alive": world._alive[i], "reached": world._reached[i], "hits_dealt": world._hits_dealt[i],
            "hits_taken": world._hits_taken[i],
        }
        if facts is not None:
            for key in ("r_collision", "r_detect", "r_attack", "r_distance"):
                out[key] = getattr(facts, key)[i]
            out["collided"] = facts.collided[i]
        return out

    def end_info(self, team: str) -> dict[str, Any]:
        world = self.parallel_env.world
        own, enemy = self.index[team], self.index[TEAMS[1 - TEAMS.index(team)]]
        return {"kills": int((~world.alive[enemy]).sum()), "losses": int((~world.alive[own]).sum()),
                "arrivals": int(world.reached[own].sum()), "enemy_arrivals": int(world.reached[enemy].sum())}

    def episode_facts(self) -> dict[str, int]:
        world = self.parallel_env.world
        red, blue = self.index["red"], self.index["blue"]
        return {"red_kills": int((~world.alive[blue]).sum()), "blue_kills": int((~world.alive[red]).sum()),
                "red_arrivals": int(world.reached[red].sum()), "blue_arrivals": int(world.reached[blue].sum())}

    def shaping_level(self, team: str, zero_sum: bool) -> float:
        """Σ_own r_e of the current state (minus the enemy's when ``zero_sum``)."""
        if self._stepped:
            r_distance = self.parallel_env.last_facts.r_distance
        else:
            world = self.parallel_env.world
            r_distance = self.config.k_distance * distance_reward(
                world._target_distance, world.start_target_distance, self.config.complete_distance)
        return float(distance_level(r_distance, self.index[team], self.index[TEAMS[1 - TEAMS.index(team)]], zero_sum))


UAV_ANCHORS = ("idle", "intercept", "pursuit")
"""The drones' rating anchors: the flow field, the scripted interceptor (the default learner's start) and a
chaser."""


def _make_env(**env_config: Any):
    return uav_confrontation_v0.parallel_env(**env_config)


def _team_of(agent: str) -> str:
    team = agent.rsplit("_", 1)[0]
    if team not in TEAMS:
        raise ValueError(f"{agent!r} is not a drone of uav_confrontation_v0")
    return team


UAV_CONFRONTATION = register(Scenario(
    name="uav_confrontation_v0", teams=TEAMS, make_env=_make_env, team_of=_team_of,
    fact_columns=UAV_FACT_COLUMNS, make_game=UAVGame, training_defaults=UAV_TRAINING_DEFAULTS,
    anchors=UAV_ANCHORS,
    description="S-MADDPG's drone confrontation: two equal drone teams in a 3D arena with moving cylinders"))
