"""Tests of the PettingZoo API of ``uav_confrontation_v0``: API check, spaces, seeding, infos, read-only
world arrays and reward bookkeeping (docs/environment.md#observations and #rewards)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from envs import uav_confrontation_v0
from envs import observations
from envs.observations import EXTENDED_OBS_DIM, PAPER_OBS_DIM

OBS_MODES = ("extended", "paper")
INFO_KEYS = ("position", "velocity", "blood", "alive", "reached", "collided", "hits_dealt", "hits_taken",
             "r_collision", "r_detect", "r_attack", "r_distance")


def _random_actions(env, g):
    return {a: g.uniform(-1.0, 1.0, 3).astype(np.float32) for a in env.agents}


# ---------------------------------------------------------------------------------------------- API check
@pytest.mark.parametrize("obs_mode", OBS_MODES)
@pytest.mark.slow
def test_parallel_api_test(obs_mode):
    env = uav_confrontation_v0.parallel_env(obs_mode=obs_mode)
    with warnings.catch_warnings():
        # the API test reports inconsistent dict keys only as warnings: make them failures
        warnings.filterwarnings("error", message=".*(given|No agents present).*")
        parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_spaces_are_stable_and_observations_lie_in_them(obs_mode):
    env = uav_confrontation_v0.parallel_env(obs_mode=obs_mode, p_hit=0.5)
    dim = EXTENDED_OBS_DIM if obs_mode == "extended" else PAPER_OBS_DIM
    for agent in env.possible_agents:
        space = env.observation_space(agent)
        assert space is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert space.shape == (dim,)
        assert env.action_space(agent).shape == (3,)
        assert np.all(env.action_space(agent).low == -1.0) and np.all(env.action_space(agent).high == 1.0)
    n_state = 8 * 9 + 3 * 6
    assert env.state_space.shape == (n_state,)
    obs, infos = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents) and set(infos) == set(env.possible_agents)
    g = np.random.default_rng(0)
    spaces_seen = {a: env.observation_space(a) for a in env.possible_agents}
    steps = 0
    while env.agents and steps < 250:
        for agent, o in obs.items():
            assert env.observation_space(agent).contains(o), (agent, o)
            assert env.observation_space(agent) is spaces_seen[agent]
        state = env.state()
        assert state.shape == env.state_space.shape
        assert env.state_space.contains(state)
        obs, *_ = env.step(_random_actions(env, g))
        steps += 1
    assert steps > 100


def test_state_matches_world():
    env = uav_confrontation_v0.parallel_env(obstacle_max_speed=0.1)
    env.reset(seed=0)
    g = np.random.default_rng(1)
    for _ in range(30):
        env.step(_random_actions(env, g))
    w = env.unwrapped.world
    state = env.state().astype(np.float64)
    rows = state[: 8 * 9].reshape(8, 9)
    assert np.allclose(rows[:, 0:3], w.positions, atol=1e-6)
    assert np.allclose(rows[:, 3:6], w.velocities, atol=1e-6)
    assert np.allclose(rows[:, 6], w.blood / env.config.blood)
    assert np.array_equal(rows[:, 7], w.alive.astype(float))
    obstacles = state[8 * 9:].reshape(3, 6)
    assert np.allclose(obstacles[:, 0:3], w.obstacle_centers, atol=1e-6)
    assert np.allclose(obstacles[:, 3:6], w.obstacle_velocities, atol=1e-6)


# ---------------------------------------------------------------------------------------------- seeding
def _rollout(seed, steps=300, action_seed=1234, **cfg):
    env = uav_confrontation_v0.parallel_env(**cfg)
    obs, _ = env.reset(seed=seed)
    g = np.random.default_rng(action_seed)
    record = [("reset", obs)]
    for _ in range(steps):
        if not env.agents:
            break
        # one fixed draw pattern for all possible agents, so both envs consume the generator equally
        draws = g.uniform(-1.0, 1.0, (len(env.possible_agents), 3)).astype(np.float32)
        actions = {a: draws[i] for i, a in enumerate(env.possible_agents) if a in env.agents}
        out = env.step(actions)
        w = env.unwrapped.world
        record.append((out, w.positions.copy(), env.state().copy(), w.blood.copy(), w.alive.copy()))
    return record, env


def _assert_identical(x, y, path="root"):
    if isinstance(x, dict):
        assert isinstance(y, dict) and list(x) == list(y), path
        for key in x:
            _assert_identical(x[key], y[key], f"{path}/{key}")
    elif isinstance(x, (tuple, list)):
        assert len(x) == len(y), path
        for i, (a, b) in enumerate(zip(x, y)):
            _assert_identical(a, b, f"{path}[{i}]")
    elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        a, b = np.asarray(x), np.asarray(y)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), path
    else:
        assert type(x) is type(y) and (x == y or (x != x and y != y)), path



@pytest.mark.parametrize("p_hit", [0.3, 0.5])
@pytest.mark.slow
def test_same_seed_is_bit_identical_and_different_seeds_differ(p_hit):
    a, env_a = _rollout(7, p_hit=p_hit)
    b, env_b = _rollout(7, p_hit=p_hit)
    assert len(a) > 150
    _assert_identical(a, b)
    wa, wb = env_a.unwrapped.world, env_b.unwrapped.world
    assert wa.hits_dealt.sum() > 0, "the teams should meet and hit each other within 300 steps"
    assert wa.positions.tobytes() == wb.positions.tobytes()
    # a different seed changes the hit rolls, hence the outcome
    outcomes = set()
    for seed in (7, 8, 9, 10):
        _, env = _rollout(seed, p_hit=p_hit)
        w = env.unwrapped.world
        outcomes.add((w.blood.tobytes(), w.hits_dealt.tobytes(), w.positions.tobytes()))
    assert len(outcomes) >= 3, "different seeds should give different hit outcomes"


def test_reset_with_same_seed_replays_and_hits_are_the_only_randomness():
    env = uav_confrontation_v0.parallel_env(p_hit=0.5)

    def play(seed):
        env.reset(seed=seed)
        g = np.random.default_rng(0)
        trace = []
        for _ in range(250):
            if not env.agents:
                break
            env.step(_random_actions(env, g))
            trace.append(env.unwrapped.world.blood.copy())
        return np.array(trace), env.unwrapped.world.positions.copy()

    first = play(11)
    second = play(11)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])
    # with deterministic hits (p_hit 0 or 1) the seed must not matter at all
    for p in (0.0, 1.0):
        r1, e1 = _rollout(1, steps=250, p_hit=p)
        r2, e2 = _rollout(2, steps=250, p_hit=p)
        _assert_identical(r1, r2)


# ---------------------------------------------------------------------------------------------- infos / views
def test_infos_carry_documented_keys_and_match_world():
    env = uav_confrontation_v0.parallel_env(p_hit=0.5)
    env.reset(seed=0)
    g = np.random.default_rng(2)
    w = env.unwrapped.world
    partial = 0  # steps with some drones gone (the infos then come from a gather)
    for t in range(1000):
        if not env.agents:
            break
        names = list(env.agents)
        partial += len(names) < len(env.possible_agents)
        obs, rewards, terms, truncs, infos = env.step(_random_actions(env, g))
        assert set(infos) == set(names) == set(rewards) == set(terms) == set(truncs)
        facts = env.last_facts
        for agent, info in infos.items():
            i = env.unwrapped.agent_index[agent]
            for key in INFO_KEYS:
                assert key in info, (agent, key)
            assert np.allclose(info["position"], w.positions[i])
            assert np.allclose(info["velocity"], w.velocities[i])
            assert info["blood"] == w.blood[i] and bool(info["alive"]) == bool(w.alive[i])
            assert bool(info["reached"]) == bool(w.reached[i])
            assert info["hits_dealt"] == w.hits_dealt[i] and info["hits_taken"] == w.hits_taken[i]
            assert bool(info["collided"]) == bool(facts.collided[i])
            for key in ("r_collision", "r_detect", "r_attack", "r_distance"):
                assert np.isclose(info[key], getattr(facts, key)[i])
            parts = info["r_collision"] + info["r_detect"] + info["r_attack"] + info["r_distance"]
            assert np.isclose(rewards[agent], parts)
    assert t > 100 and partial > 10, (t, partial)


def test_infos_are_snapshots_not_live_views():
    env = uav_confrontation_v0.parallel_env(p_hit=0.5)
    env.reset(seed=0)
    g = np.random.default_rng(3)
    history = []
    for _ in range(200):
        if not env.agents:
            break
        *_, infos = env.step(_random_actions(env, g))
        copies = {a: {k: np.array(v, copy=True) for k, v in info.items()} for a, info in infos.items()}
        history.append((infos, copies))
    assert len(history) > 100
    for infos, copies in history:
        for agent, info in infos.items():
            for key, value in info.items():
                assert np.array_equal(np.asarray(value), copies[agent][key]), (agent, key)


@pytest.mark.parametrize("name", ["positions", "velocities", "blood", "alive", "obstacle_centers",
                                  "obstacle_velocities"])
def test_world_arrays_are_read_only(name):
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=0)
    env.step({a: np.zeros(3) for a in env.agents})
    array = getattr(env.unwrapped.world, name)
    before = array.copy()
    with pytest.raises(ValueError):
        array[0] = array[0]  # any write, even of the same value
    with pytest.raises(ValueError):
        array[...] = 0
    assert np.array_equal(getattr(env.unwrapped.world, name), before)


# ---------------------------------------------------------------------------------------------- rewards
def test_distance_reward_and_team_reward_bookkeeping():
    env = uav_confrontation_v0.parallel_env(p_hit=0.5)
    env.reset(seed=4)
    w = env.unwrapped.world
    cfg = env.config
    g = np.random.default_rng(9)
    d_es = np.linalg.norm(w.targets - w.starts, axis=-1)
    assert np.allclose(d_es, 6.0)
    team = np.repeat([0, 1], cfg.n_per_team)
    saw_dead_paying, saw_attack = False, False
    for _ in range(300):
        if not env.agents:
            break
        _, rewards, _, _, infos = env.step(_random_actions(env, g))
        f = env.last_facts
        d = np.linalg.norm(w.targets - w.positions, axis=-1)
        expected = np.where(d < cfg.complete_distance, 0.0, -d / d_es)
        assert np.allclose(f.r_distance, expected, atol=1e-12)
        assert np.allclose(f.drone_reward, f.r_collision + f.r_detect + f.r_attack + f.r_distance)
        assert np.all(f.r_collision <= 0.0)
        assert np.allclose(f.r_attack, cfg.r_hit * f.hits.sum(axis=1))
        assert np.allclose(f.r_detect, cfg.r_detect * f.detections.sum(axis=1))
        for t in (0, 1):
            own = f.drone_reward[team == t].sum()
            enemy_attack = f.r_attack[team != t].sum()
            assert np.isclose(f.team_reward[t], own - cfg.enemy_attack_weight * enemy_attack)
        for agent, info in infos.items():
            t = env.unwrapped.world.team_index[env.unwrapped.agent_index[agent]]
            assert np.isclose(info["team_reward"], f.team_reward[t])
        dead = ~w.alive
        if dead.any():
            # destroyed drones keep paying r_e from where they fell (docs/environment.md#rewards)
            assert np.all(f.r_distance[dead] < 0.0)
            saw_dead_paying = True
        saw_attack |= bool(f.r_attack.any())
    assert saw_attack and saw_dead_paying


# ---------------------------------------------------------------------------------------------- inactive drones
def _flags(obs_mode):
    """(alive column, done column, columns that stay non-zero for an inactive drone) of a layout."""
    if obs_mode == "paper":
        return observations.PAPER_ALIVE, observations.PAPER_DONE, ()
    return observations.EXTENDED_ALIVE, observations.EXTENDED_DONE, (observations.EXTENDED_BLOOD,)


@pytest.mark.parametrize("obs_mode", OBS_MODES)
def test_done_and_destroyed_drones_observe_zeros_plus_their_flags(obs_mode):
    """docs/environment.md#observations: a dead or done drone's local observation is zeros plus its flags, in either layout (blue's flags
    are flags too, not mirrored x components)."""
    alive_col, done_col, kept = _flags(obs_mode)
    # done: a short L_max stops every drone after a few steps (zero actions, no hits)
    env = uav_confrontation_v0.parallel_env(obs_mode=obs_mode, max_path_length=0.3, p_hit=0.0)
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(3) for a in env.agents})
    w = env.unwrapped.world
    assert np.all(w.done) and np.all(w.alive)
    obs = env.unwrapped.last_observations
    assert obs.shape == (w.n_agents, observations.obs_dim(obs_mode))
    assert np.all(obs[:, alive_col] == 1.0) and np.all(obs[:, done_col] == 1.0)
    rest = np.delete(obs, [alive_col, done_col, *kept], axis=1)
    assert np.all(rest == 0.0)
    # destroyed: two pairs start face to face 1 m apart and every detection hits
    env = uav_confrontation_v0.parallel_env(obs_mode=obs_mode, n_per_team=2, start_y=(2.25, 3.75), red_start_x=3.5,
                                            p_hit=1.0)
    env.reset(seed=0)
    live_rows = None
    while env.agents:
        env.step({a: np.zeros(3) for a in env.agents})
        if live_rows is None:
            live_rows = env.unwrapped.last_observations.copy()
    w = env.unwrapped.world
    assert not np.any(w.alive) and not np.any(w.done)
    obs = env.unwrapped.last_observations
    assert np.all(obs[:, alive_col] == 0.0) and np.all(obs[:, done_col] == 0.0)
    assert np.all(obs == 0.0)
    # while flying, the flags read alive and not done, and the rest is not zero
    assert np.all(live_rows[:, alive_col] == 1.0) and np.all(live_rows[:, done_col] == 0.0)
    assert np.all(np.abs(np.delete(live_rows, [alive_col, done_col], axis=1)).sum(axis=1) > 0)
