"""The batched env: B arenas stepped in one pass agree bit for bit with B single envs seeded alike,
through episode ends and auto-resets (``envs.uav_confrontation_v0.vector_env``)."""

from __future__ import annotations

import numpy as np
import pytest

from envs import uav_confrontation_v0
from envs.config import UAVConfig
from envs.world import World

# a short arena, short episodes, deadly hits: terminations (a team wiped out) and truncations both occur
_SHORT = dict(arena_x=4.0, obstacle_x=(2.0, 1.5, 2.5), p_hit=0.9)
CONFIGS = {
    "extended": dict(_SHORT, max_steps=70),
    "paper_obs": dict(_SHORT, obs_mode="paper", max_steps=70),
    "no_obstacles": dict(obstacle_x=(), obstacle_y=(), p_hit=0.9, arena_x=4.0, max_steps=60),
}


def _run_both(config: dict, n_arenas: int, steps: int, seed: int = 11):
    """Step a vector env and n_arenas single envs with the same actions; yield what each returns."""
    vec = uav_confrontation_v0.vector_env(num_envs=n_arenas, **config)
    singles = [uav_confrontation_v0.parallel_env(**config) for _ in range(n_arenas)]
    obs, _ = vec.reset(seed=seed)
    single_obs = [env.reset(seed=seed + b)[0] for b, env in enumerate(singles)]
    actions = np.random.default_rng(5)
    for _ in range(steps):
        # actions in [-1.3, 1.3]: clipping is exercised too
        joint = actions.uniform(-1.3, 1.3, vec.action_space.shape)
        yield vec, singles, obs, single_obs, joint
        obs, rewards, terminations, truncations, infos = vec.step(joint)
        for b, env in enumerate(singles):
            action = {a: joint[b, vec.possible_agents.index(a)] for a in env.agents}
            s_obs, s_rew, s_term, s_trunc, s_info = env.step(action)
            rows = [vec.possible_agents.index(a) for a in s_rew]
            assert infos["agent_mask"][b].tolist() == [a in s_rew for a in vec.possible_agents]
            for agent, row in zip(s_rew, rows):
                assert s_rew[agent] == rewards[b, row]
                assert s_term[agent] == terminations[b, row] and s_trunc[agent] == truncations[b, row]
                assert np.array_equal(s_obs[agent], infos["final_observation"][b, row])
                assert s_info[agent]["team_reward"] == infos["team_reward"][b, vec.world.team_index[row]]
            if not env.agents:  # the episode ended: the vector env has already reset this arena
                assert infos["episode_done"][b]
                single_obs[b] = env.reset()[0]
            else:
                assert not infos["episode_done"][b]
                single_obs[b] = s_obs


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.slow
def test_vector_env_matches_single_envs_through_resets(name):
    n_arenas, episodes, truncated = 4, 0, 0
    for vec, singles, obs, single_obs, _ in _run_both(CONFIGS[name], n_arenas, steps=260):
        assert obs.dtype == np.float32 and obs.shape == vec.observation_space.shape
        for b, env in enumerate(singles):
            for agent, o in single_obs[b].items():
                assert np.array_equal(o, obs[b, vec.possible_agents.index(agent)])
            # the whole state, inactive drones included
            assert np.array_equal(vec.state()[b], env.state())
            assert np.array_equal(vec.world._pos[:, b], env.world._pos)
            assert vec.world.step_count[b] == env.world.step_count
        if vec.last_facts is not None:
            episodes += int(vec.last_facts.terminated.sum())
            truncated += int(vec.last_facts.truncated.sum())
    assert episodes >= 1 and truncated >= 1, "the run must cross terminations and truncations"


def test_arenas_draw_from_their_own_generators():
    """Same actions, different seeds: the hit rolls (hence the states) differ between arenas, while a
    sequence of seeds equal to s + b reproduces reset(seed=s)."""
    config = dict(p_hit=0.5, max_steps=400)
    a = uav_confrontation_v0.vector_env(num_envs=3, **config)
    b = uav_confrontation_v0.vector_env(num_envs=3, **config)
    a.reset(seed=7)
    b.reset(seed=[7, 8, 9])
    g = np.random.default_rng(0)
    for _ in range(300):
        joint = g.uniform(-1, 1, a.action_space.shape)
        out_a, out_b = a.step(joint), b.step(joint)
        assert np.array_equal(out_a[0], out_b[0]) and np.array_equal(out_a[1], out_b[1])
    blood = a.world._blood
    assert not (np.array_equal(blood[0], blood[1]) and np.array_equal(blood[1], blood[2]))


def test_vector_env_rejects_bad_input():
    with pytest.raises(ValueError, match="num_envs"):
        uav_confrontation_v0.vector_env(num_envs=0)
    with pytest.raises(ValueError, match="num_envs"):
        uav_confrontation_v0.vector_env(num_envs=True)
    with pytest.raises(ValueError, match="no_such_field"):
        uav_confrontation_v0.vector_env(num_envs=2, no_such_field=1)
    vec = uav_confrontation_v0.vector_env(num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros(vec.action_space.shape))
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2, 3])
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 3)))
    bad = np.zeros(vec.action_space.shape)
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="red_2 in arena 1"):
        vec.step(bad)
    with pytest.raises(ValueError, match="n_arenas"):
        World(UAVConfig(), n_arenas=0)
    with pytest.raises(ValueError, match="arenas"):
        World(UAVConfig()).reset(np.ones(1, dtype=bool))
