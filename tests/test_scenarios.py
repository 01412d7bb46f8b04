"""Scenarios: the registry, the generic team view over mpe2, and the policy without kwargs."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from policies import CentralCriticTD3Policy, TeamObservationSpace
from selfplay import scenarios
from selfplay.scenarios import Scenario, box_action
from selfplay.teamview.team_env import TeamEnv, team_layout

TINY_KWARGS = dict(net_arch=dict(pi=[16], qf=[32]))


def test_registry_names_the_built_in_scenarios_and_their_teams():
    assert scenarios.names()[0] == "uav_confrontation_v0"
    assert {"mpe2_simple_tag", "mpe2_simple_adversary"} <= set(scenarios.names())
    assert scenarios.get("uav_confrontation_v0").teams == ("red", "blue")
    assert scenarios.get("mpe2_simple_tag").teams == ("adversary", "good")
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        scenarios.get("nope")
    with pytest.raises(ValueError, match="already registered"):
        scenarios.register(scenarios.get("mpe2_simple_tag"))


@pytest.mark.parametrize("bad, match", [
    (dict(name="two words"), "scenario name"),
    (dict(teams=("red",)), "teams must be two"),
    (dict(teams=("red", "red")), "teams must be two"),
    (dict(make_env=3), "make_env must be callable"),
    (dict(fact_columns=("round",)), "fact_columns"),
    (dict(fact_columns=("a", "a")), "fact_columns"),
    (dict(step_facts="x"), "step_facts must be None or callable"),
])
def test_a_bad_scenario_is_refused_naming_the_field(bad, match):
    fields = {**dict(name="ok", teams=("a", "b"), make_env=lambda: None, team_of=lambda agent: "a"), **bad}
    with pytest.raises(ValueError, match=match):
        Scenario(**fields)


def test_box_action_maps_minus_one_zero_one_onto_low_centre_high():
    box = spaces.Box(0.0, 1.0, (5,), np.float32)
    np.testing.assert_allclose(box_action(np.array([-1, 0, 1, 0.5, -0.5]), box), [0, 0.5, 1, 0.75, 0.25])
    assert box_action(np.zeros(7), box).shape == (5,)  # a wider block: the first entries
    with pytest.raises(ValueError, match="flat bounded Box"):
        box_action(np.zeros(2), spaces.Box(-np.inf, np.inf, (2,)))


@pytest.mark.parametrize("team", ["adversary", "good"])
def test_team_env_over_simple_tag_passes_gymnasium_and_sb3_checks(team):
    env = TeamEnv(team, "random", scenario="mpe2_simple_tag")
    n, local = (3, 16) if team == "adversary" else (1, 14)
    assert (env.n_agents, env.local_obs_dim, env.state_dim, env.agent_action_dim) == (n, local, 62, 5)
    assert env.observation_space.shape == (n * local + 62,) and env.action_space.shape == (5 * n,)
    assert team_layout(scenario="mpe2_simple_tag", team=team) == (n, local, 62)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


def test_simple_tag_team_view_is_the_env_seen_by_one_team():
    env = TeamEnv("adversary", "idle", scenario="mpe2_simple_tag")
    obs, _ = env.reset(seed=5)
    penv = env.parallel_env
    for k, agent in enumerate(env.own_names):
        np.testing.assert_array_equal(obs[16 * k: 16 * (k + 1)], penv.unwrapped.observe(agent))
    np.testing.assert_array_equal(obs[48:], penv.state())
    touches = adversary_return = 0.0
    rng = np.random.default_rng(0)
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 15))
        done = terminated or truncated
        adversary_return += env.last_team_rewards["adversary"] / 3  # one adversary's reward: all share it
        np.testing.assert_allclose(reward, env.last_team_rewards["adversary"])
    assert truncated and not terminated
    assert info["episode_reward"] == pytest.approx(3 * adversary_return)
    touches = env.episode_facts()["touches"]
    assert touches == pytest.approx(adversary_return / 10)


def test_simple_adversary_teams_differ_in_size_and_observation_length():
    adversary = TeamEnv("adversary", "random", scenario="mpe2_simple_adversary")
    good = TeamEnv("good", "random", scenario="mpe2_simple_adversary")
    assert (adversary.n_agents, adversary.local_obs_dim) == (1, 8)
    assert (good.n_agents, good.local_obs_dim) == (2, 10)
    assert adversary.enemy_action_dim == 10 and good.enemy_action_dim == 5
    sb3_check_env(good, warn=False)
    good.reset(seed=1)
    for _ in range(25):
        _, _, terminated, truncated, _ = good.step(good.action_space.sample())
    assert truncated and set(good.episode_facts()) == {"good_goal_steps", "adversary_goal_steps",
                                                       "good_goal_distance", "adversary_goal_distance"}


def test_decentralized_execution_on_simple_tag():
    env = TeamEnv("adversary", "idle", scenario="mpe2_simple_tag")
    model = TD3(CentralCriticTD3Policy, env, policy_kwargs=TINY_KWARGS, seed=0, device="cpu")
    obs, _ = env.reset(seed=2)
    actor = model.policy.actor
    base = actor(th.as_tensor(obs[None]))[0].detach().numpy()
    rng = np.random.default_rng(1)
    others = obs.copy()
    others[16:] = rng.normal(size=obs.size - 16)  # every other adversary's slice and the global state
    moved = actor(th.as_tensor(others[None]))[0].detach().numpy()
    np.testing.assert_array_equal(moved[:5], base[:5])
    assert not np.allclose(moved[5:], base[5:])
    own = obs.copy()
    own[:16] = rng.normal(size=16)
    assert not np.allclose(actor(th.as_tensor(own[None]))[0].detach().numpy()[:5], base[:5])


@pytest.mark.parametrize("scenario, team", [("uav_confrontation_v0", "red"), ("mpe2_simple_tag", "adversary"),
                                            ("mpe2_simple_tag", "good")])
@pytest.mark.parametrize("algo", [TD3, DDPG])
@pytest.mark.slow
def test_policy_builds_and_learns_with_no_policy_kwargs(scenario, team, algo):
    env_config = {"max_steps": 30} if scenario == "uav_confrontation_v0" else {}
    env = TeamEnv(team, "random", scenario=scenario, **env_config)
    model = algo(CentralCriticTD3Policy, env, learning_starts=20, batch_size=16, seed=0, device="cpu",
                 policy_kwargs=TINY_KWARGS)
    assert (model.policy.n_agents, model.policy.local_obs_dim) == (env.n_agents, env.local_obs_dim)
    before = {k: v.clone() for k, v in model.policy.actor.state_dict().items()}
    model.learn(80)
    assert model._n_updates > 0
    after = model.policy.actor.state_dict()
    assert any(not th.equal(before[k], after[k]) for k in before)
    assert all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


def test_the_layout_travels_through_copies_pickles_and_sb3_save_load(tmp_path):
    env = TeamEnv("good", "idle", scenario="mpe2_simple_tag")
    space = env.observation_space
    for clone in (copy.copy(space), copy.deepcopy(space), pickle.loads(pickle.dumps(space))):
        assert isinstance(clone, TeamObservationSpace) and clone == space
        assert (clone.n_agents, clone.local_obs_dim) == (1, 14)
    model = TD3(CentralCriticTD3Policy, env, policy_kwargs=TINY_KWARGS, seed=0, device="cpu")
    model.save(tmp_path / "m.zip")
    loaded = TD3.load(tmp_path / "m.zip", device="cpu")  # no env: the policy is rebuilt from the stored spaces
    assert (loaded.policy.n_agents, loaded.policy.local_obs_dim) == (1, 14)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_explicit_policy_kwargs_still_work_and_a_plain_box_asks_for_them():
    env = TeamEnv("red", "idle", max_steps=20)
    n, local, _ = team_layout(env.config)
    model = TD3(CentralCriticTD3Policy, env, policy_kwargs=dict(n_agents=n, local_obs_dim=local, **TINY_KWARGS))
    assert model.policy.n_agents == 4
    plain = spaces.Box(-1.0, 1.0, (env.observation_space.shape[0],), np.float32)
    with pytest.raises(ValueError, match="n_agents is required: the observation space carries no team layout"):
        CentralCriticTD3Policy(plain, env.action_space, lambda _: 1e-3, **TINY_KWARGS)
    with pytest.raises(ValueError, match="team must be one of"):
        TeamEnv("prey", "idle", scenario="mpe2_simple_tag")
    with pytest.raises(ValueError, match="defines no shaping potential"):
        TeamEnv("good", "idle", scenario="mpe2_simple_tag", shaping_gamma=0.9).reset(seed=0)
