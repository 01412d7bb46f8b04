"""Fairness of the layout and of the egocentric (x-mirrored) frames: mirrored play gives mirrored games."""

from __future__ import annotations

import numpy as np
import pytest

from envs import uav_confrontation_v0
from envs.kinematics import mirror_actions

N = 4


def _mirror(points, arena_x):
    out = np.array(points, dtype=np.float64, copy=True)
    out[..., 0] = arena_x - out[..., 0]
    return out


# ---------------------------------------------------------------------------------------------- layout
@pytest.mark.parametrize("v_max", [0.0, 0.05, 0.1])
def test_starts_targets_and_obstacles_mirror_each_other(v_max):
    env = uav_confrontation_v0.parallel_env(obstacle_max_speed=v_max)
    cfg = env.config
    env.reset(seed=0)
    w = env.unwrapped.world
    red, blue = slice(0, N), slice(N, 2 * N)
    assert np.allclose(w.starts[red], np.column_stack((np.full(N, 1.0), [1.5, 2.5, 3.5, 4.5], np.full(N, 0.5))))
    assert np.allclose(w.starts[blue], _mirror(w.starts[red], cfg.arena_x))
    # red k's target is blue k's start and vice versa
    assert np.array_equal(w.targets[red], w.starts[blue])
    assert np.array_equal(w.targets[blue], w.starts[red])
    assert np.allclose(w.positions, w.starts)
    # the initial headings point at the targets, mirrored
    assert np.allclose(np.cos(w.headings[red]), 1.0) and np.allclose(np.cos(w.headings[blue]), -1.0)
    for t in range(60):
        centres = w.obstacle_centers
        mirrored = _mirror(centres, cfg.arena_x)
        # the set of cylinders is its own mirror image, with velocities mirrored too (x component zero)
        order = np.lexsort(centres.T)
        order_m = np.lexsort(mirrored.T)
        assert np.allclose(centres[order], mirrored[order_m], atol=1e-12)
        assert np.allclose(w.obstacle_velocities[:, 0], 0.0)
        env.step({a: np.zeros(3) for a in env.agents})


def test_global_state_views_mirror_each_other():
    env = uav_confrontation_v0.parallel_env(p_hit=0.0)
    env.reset(seed=0)
    g = np.random.default_rng(0)
    for _ in range(40):
        env.step({a: g.uniform(-1, 1, 3) for a in env.agents})
    w = env.unwrapped.world
    red_view = w.state("red").reshape(-1)
    blue_view = w.state("blue").reshape(-1)
    assert red_view.shape == blue_view.shape == env.state_space.shape
    drones_r = red_view[: 8 * 9].reshape(8, 9)
    drones_b = blue_view[: 8 * 9].reshape(8, 9)
    # blue's view: blue drones first, x mirrored, x-velocity negated
    assert np.allclose(drones_b[:N, 0], env.config.arena_x - drones_r[N:, 0])
    assert np.allclose(drones_b[:N, 1:3], drones_r[N:, 1:3])
    assert np.allclose(drones_b[:N, 3], -drones_r[N:, 3])
    assert np.allclose(drones_b[N:, 6:], drones_r[:N, 6:])


# ---------------------------------------------------------------------------------------------- mirror_actions
def test_mirror_actions_is_an_involution():
    g = np.random.default_rng(1)
    a = g.uniform(-1.0, 1.0, (2000, 3))
    assert np.array_equal(mirror_actions(mirror_actions(a)), a)
    m = mirror_actions(a)
    assert np.all(np.abs(m) <= 1.0)
    # yaw offset changes sign, pitch offset does not
    assert np.array_equal(m[:, 1], -a[:, 1]) and np.array_equal(m[:, 2], a[:, 2])
    # the tangent angle alpha = pi a0 maps to pi - alpha (mod 2 pi): the mirrored direction
    alpha, alpha_m = np.pi * a[:, 0], np.pi * m[:, 0]
    assert np.allclose(np.cos(alpha_m), -np.cos(alpha)) and np.allclose(np.sin(alpha_m), np.sin(alpha))
    # batch shapes and the endpoints (where -pi and pi are the same angle)
    edges = np.array([[-1.0, 1.0, -1.0], [0.0, 0.0, 0.0], [1.0, -1.0, 1.0], [0.5, 0.25, 0.0]])
    twice = mirror_actions(mirror_actions(edges))
    assert np.allclose(np.cos(np.pi * twice[:, 0]), np.cos(np.pi * edges[:, 0]))
    assert np.allclose(np.sin(np.pi * twice[:, 0]), np.sin(np.pi * edges[:, 0]), atol=1e-12)
    assert np.array_equal(twice[:, 1:], edges[:, 1:])
    assert mirror_actions(a.reshape(100, 20, 3)).shape == (100, 20, 3)


# ---------------------------------------------------------------------------------------------- mirrored play
def _mirrored_play(p_hit, v_max, action_kind, steps=350, obs_mode="extended", seed=0):
    env = uav_confrontation_v0.parallel_env(p_hit=p_hit, obstacle_max_speed=v_max, obs_mode=obs_mode)
    cfg = env.config
    obs, _ = env.reset(seed=seed)
    w = env.unwrapped.world
    g = np.random.default_rng(seed + 10)
    summary = dict(steps=0, hits=0, destroyed=0, reached=0)
    for t in range(steps):
        _check_mirrored_obs(obs)
        if not env.agents:
            break
        if action_kind == "zero":
            per_index = np.zeros((N, 3))
        elif action_kind == "constant":
            per_index = np.tile([0.3, -0.4, 0.2], (N, 1))
        else:
            per_index = g.uniform(-1.0, 1.0, (N, 3))
        actions = {a: per_index[int(a.split("_")[1])].astype(np.float32) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        red_pos, blue_pos = w.positions[:N], w.positions[N:]
        assert np.allclose(blue_pos, _mirror(red_pos, cfg.arena_x), atol=1e-9, rtol=0), f"step {t}"
        vel = w.velocities
        assert np.allclose(vel[N:, 0], -vel[:N, 0], atol=1e-9) and np.allclose(vel[N:, 1:], vel[:N, 1:], atol=1e-9)
        for k in range(N):
            r, b = f"red_{k}", f"blue_{k}"
            assert (r in rewards) == (b in rewards)
            if r in rewards:
                assert np.isclose(rewards[r], rewards[b], atol=1e-9), (t, k, rewards[r], rewards[b])
                assert terms[r] == terms[b] and truncs[r] == truncs[b]
                for key in ("blood", "alive", "reached", "collided", "hits_dealt", "hits_taken"):
                    assert infos[r][key] == infos[b][key], (t, k, key)
                for key in ("r_collision", "r_detect", "r_attack", "r_distance"):
                    assert np.isclose(infos[r][key], infos[b][key], atol=1e-9), (t, k, key)
        assert np.array_equal(w.blood[:N], w.blood[N:])
        assert np.array_equal(w.alive[:N], w.alive[N:])
        assert np.array_equal(w.reached[:N], w.reached[N:])
        assert np.array_equal(w.done[:N], w.done[N:])
        facts = env.last_facts
        assert np.array_equal(facts.hits[:N, N:], facts.hits[N:, :N])
        assert np.array_equal(facts.detections[:N, N:], facts.detections[N:, :N])
        assert np.isclose(facts.team_reward[0], facts.team_reward[1], atol=1e-9)
        assert env.agents == [a for a in env.possible_agents if a in env.agents]
        assert sorted(a.split("_")[1] for a in env.agents if a.startswith("red")) == \
            sorted(a.split("_")[1] for a in env.agents if a.startswith("blue"))
        summary["steps"] += 1
        summary["hits"] += int(facts.hits.sum())
    summary["destroyed"] = int((~w.alive).sum())
    summary["reached"] = int(w.reached.sum())
    return summary


def _check_mirrored_obs(obs):
    for k in range(N):
        r, b = f"red_{k}", f"blue_{k}"
        assert (r in obs) == (b in obs)
        if r in obs:
            assert np.allclose(obs[r], obs[b], atol=1e-6, rtol=1e-6), (k, obs[r] - obs[b])


@pytest.mark.parametrize("v_max", [0.0, 0.1])
@pytest.mark.parametrize("action_kind", ["zero", "constant", "random"])
@pytest.mark.slow
def test_mirrored_play_with_certain_hits(action_kind, v_max):
    summary = _mirrored_play(1.0, v_max, action_kind)
    assert summary["steps"] >= 150
    assert summary["hits"] > 0, "with p_hit = 1 the teams must hit each other when they meet"
    assert summary["hits"] % 2 == 0


@pytest.mark.parametrize("v_max", [0.05, 0.1])
@pytest.mark.parametrize("action_kind", ["zero", "random"])
@pytest.mark.slow
def test_mirrored_play_without_hits(action_kind, v_max):
    summary = _mirrored_play(0.0, v_max, action_kind, steps=400)
    assert summary["hits"] == 0 and summary["destroyed"] == 0
    assert summary["steps"] >= 250


def test_mirrored_play_paper_observations():
    summary = _mirrored_play(1.0, 0.05, "random", steps=250, obs_mode="paper", seed=3)
    assert summary["steps"] >= 150


def test_mismatched_actions_break_the_mirror():
    """Sanity check of the check: red and blue flying the same world-frame action are not mirror images."""
    env = uav_confrontation_v0.parallel_env(p_hit=0.0)
    env.reset(seed=0)
    w = env.unwrapped.world
    for _ in range(50):
        env.step({a: np.array([0.3, 0.8, 0.2]) if a.startswith("red") else
                  mirror_actions(np.array([0.3, 0.8, 0.2])) for a in env.agents})
    assert not np.allclose(w.positions[N:], _mirror(w.positions[:N], env.config.arena_x), atol=1e-6)
