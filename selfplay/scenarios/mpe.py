"""Two competitive multi-particle environments of ``mpe2`` (the PettingZoo MPE family), continuous actions.

Both run on the generic :class:`selfplay.scenarios.registry.ParallelGame`: local observations padded to the
team's widest, then ``env.state()`` (mpe2's state is every agent's observation concatenated); the team
reward is the sum over its agents; the policy's [-1, 1]^5 action per agent maps linearly onto mpe2's
``Box(0, 1, (5,))`` ([no_action, left, right, down, up]), so the zero action is 0.5 everywhere: no net
force.

``mpe2_simple_tag``
    ``mpe2.simple_tag_v4`` (predator-prey): 3 slower ``adversary`` agents against 1 faster ``good`` agent,
    2 obstacles, 25 steps. Each adversary earns +10 per (adversary, good) contact per step, the good
    agent −10 per contact and a penalty for leaving the area. Team reward = the sum over the team's agents
    (so the adversary team earns 30 per contact). Fact: ``touches`` = (adversary, good) pairs in contact,
    summed over the episode's steps; this equals one adversary's return / 10 (MADDPG's "touches per
    episode", Lowe et al. 2017).
``mpe2_simple_adversary``
    ``mpe2.simple_adversary_v3``: 1 ``adversary`` against 2 ``good`` agents and 2 landmarks, 25 steps. The
    good agents know which landmark is the goal and are paid for one of them being near it and for the
    adversary being far from it; the adversary, who does not know the goal, is paid for being near it.
    The teams differ in size (1 against 2) and in observation length (8 against 10). Facts:
    ``good_goal_steps`` / ``adversary_goal_steps``: steps on which a good agent / the adversary lies
    within twice the goal's size of it (the binary form of their rewards).

Both have a ``positions`` hook (:func:`mpe_positions`) for the replay: every agent's and landmark's
``state.p_pos`` in the env's world (landmarks named ``landmark_0``, ``landmark_1``, ...).

Env config: the mpe2 module's own keywords (e.g. ``num_adversaries``, ``num_obstacles``, ``max_cycles``);
``continuous_actions=True`` and ``max_cycles=25`` are the defaults here.
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping

import numpy as np

from selfplay.scenarios import mpe_teams
from selfplay.scenarios.registry import Scenario, register

MPE_PRESET_DEFAULTS = {"actor_hidden": (64, 64), "critic_hidden": (64, 64), "batch_size": 256,
                       "action_noise_sigma": 0.3}
"""The mpe2 games' networks and batch, MADDPG's own sizes (Lowe et al. 2017; the drones' presets are wider, and on
tag these learn faster: docs/experiments.md, "Yardsticks and a predator-prey check"), and wider exploration noise
(docs/experiments.md, "Generations on predator-prey and physical deception")."""
MPE_LEAGUE_DEFAULTS = {"episodes_per_round": 20, "eval_episodes": 5, "eval_noise": 0.1}
"""Training episodes a round (an episode is 25 steps), evaluation episodes a round (the outcome is a count of
episode wins) and the evaluation noise (the drones' own) for the mpe2 games."""


def _mpe2_module(name: str):
    try:
        return importlib.import_module(f"mpe2.{name}").parallel_env
    except ImportError as exc:  # mpe2 is a declared dependency; say what is missing if it was removed
        raise ValueError(f"this scenario needs mpe2.{name} (pip install mpe2): {exc}") from exc


def _make(module: str):
    def make_env(**env_config: Any):
        config = {"continuous_actions": True, "max_cycles": 25, **env_config}
        if config["continuous_actions"] is not True:
            raise ValueError("mpe2 scenarios need continuous_actions=True (the policies act in [-1, 1])")
        try:
            return _mpe2_module(module)(**config)
        except TypeError as exc:
            raise ValueError(f"{module}: bad env config {env_config!r}: {exc}") from exc
    return make_env


def _team_of(agent: str) -> str:
    return "adversary" if agent.startswith("adversary") else "good"


def _world(env):
    raw = env.unwrapped
    return raw.world, raw.scenario


def tag_touches(env, rewards: Mapping[str, float] | None = None) -> dict[str, int]:
    """(adversary, good) pairs in contact in the env's current state."""
    world, scenario = _world(env)
    good = [a for a in world.agents if not a.adversary]
    adversaries = [a for a in world.agents if a.adversary]
    return {"touches": sum(int(scenario.is_collision(g, a)) for g in good for a in adversaries)}


def _goal_steps(env, rewards: Mapping[str, float] | None = None) -> dict[str, int]:
    world, _ = _world(env)
    near = {True: 0, False: 0}
    for agent in world.agents:
        goal = agent.goal_a
        if goal is not None and np.linalg.norm(agent.state.p_pos - goal.state.p_pos) < 2 * goal.size:
            near[bool(agent.adversary)] = 1
    return {"good_goal_steps": near[False], "adversary_goal_steps": near[True]}


def _goal_distances(env) -> dict[str, float]:
    """At the episode's end: the nearest good agent's and the adversary's distance to the goal landmark."""
    world, _ = _world(env)
    good = [a for a in world.agents if not a.adversary]
    adversaries = [a for a in world.agents if a.adversary]
    goal = good[0].goal_a

    def distance(agent) -> float:
        return float(np.linalg.norm(agent.state.p_pos - goal.state.p_pos))

    return {"good_goal_distance": min(map(distance, good)), "adversary_goal_distance": min(map(distance, adversaries))}


def tag_outcome(rewards: Mapping[str, float], facts: Mapping[str, float]) -> str:
    """Predator-prey: the adversaries win an episode in which they touched a good agent, else the good team."""
    return "adversary" if facts.get("touches", 0) > 0 else "good"


def deception_outcome(rewards: Mapping[str, float], facts: Mapping[str, float]) -> str:
    """Physical deception: the side whose agent ends nearer the goal landmark wins (equal: a tie)."""
    good, adversary = facts["good_goal_distance"], facts["adversary_goal_distance"]
    if good == adversary:
        return "tie"
    return "good" if good < adversary else "adversary"


def mpe_positions(env) -> dict[str, np.ndarray]:
    """Every agent's (by agent name) and landmark's (``landmark_<k>``) 2-D position in an mpe2 env's world."""
    world, _ = _world(env)
    out = {agent.name: np.array(agent.state.p_pos, dtype=np.float64) for agent in world.agents}
    for k, landmark in enumerate(world.landmarks):
        out[f"landmark_{k}"] = np.array(landmark.state.p_pos, dtype=np.float64)
    return out


MPE2_SIMPLE_TAG = register(Scenario(
    name="mpe2_simple_tag", teams=("adversary", "good"), make_env=_make("simple_tag_v4"), team_of=_team_of,
    fact_columns=("touches",), step_facts=tag_touches, positions=mpe_positions,
    scripted_teams={"chaser": (mpe_teams.chaser, ("adversary",)), "fleer": (mpe_teams.fleer, ("good",))},
    anchors=("idle", "random", "chaser", "fleer"), outcome=tag_outcome,
    preset_defaults=MPE_PRESET_DEFAULTS, league_defaults=MPE_LEAGUE_DEFAULTS,
    description="mpe2 simple_tag_v4 predator-prey: 3 adversaries chase 1 faster good agent, 2 obstacles"))

MPE2_SIMPLE_ADVERSARY = register(Scenario(
    name="mpe2_simple_adversary", teams=("adversary", "good"), make_env=_make("simple_adversary_v3"),
    team_of=_team_of, fact_columns=("good_goal_steps", "adversary_goal_steps", "good_goal_distance",
                                    "adversary_goal_distance"),
    step_facts=_goal_steps, end_facts=_goal_distances, positions=mpe_positions,
    scripted_teams={"splitter": (mpe_teams.splitter, ("good",)), "guesser": (mpe_teams.guesser, ("adversary",))},
    anchors=("idle", "random", "splitter", "guesser"), outcome=deception_outcome,
    preset_defaults=MPE_PRESET_DEFAULTS, league_defaults=MPE_LEAGUE_DEFAULTS,
    description="mpe2 simple_adversary_v3: 1 adversary against 2 good agents guarding a hidden goal"))
