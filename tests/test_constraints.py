"""Kinematic constraints of docs/environment.md#action-and-constraints over long random-action rollouts, and the L_max stop."""

from __future__ import annotations

import numpy as np
import pytest

from envs import uav_confrontation_v0
from envs.kinematics import wrap_angle

TOL = 1e-9


def _on_boundary(positions, cfg):
    x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
    return ((x == 0.0) | (x == cfg.arena_x) | (y == 0.0) | (y == cfg.arena_y)
            | (z == cfg.z_min) | (z == cfg.z_max))


def _action_source(kind, env, g):
    """Uniform random actions, or 'sticky' extreme ones held for 25 steps (pushes drones into walls/limits)."""
    held = {}

    def next_actions(t):
        if kind == "uniform":
            return {a: g.uniform(-1.0, 1.0, 3) for a in env.agents}
        if t % 25 == 0:
            held.update({a: g.choice([-1.0, -0.5, 0.5, 1.0], size=3) * 1.3 for a in env.possible_agents})
        return {a: held[a] for a in env.agents}

    return next_actions


EPISODES = [
    # (obstacle speed, action kind, extra config, seed)
    (0.05, "uniform", {}, 0),
    (0.1, "uniform", {}, 1),
    (0.05, "sticky", {"start_y": (0.02, 0.6, 5.4, 5.98), "z_max": 1.2}, 2),
    (0.1, "sticky", {"start_z": 0.25, "p_hit": 0.6}, 3),
    (0.0, "sticky", {"start_y": (0.3, 2.0, 4.0, 5.7), "p_hit": 0.1}, 4),
]


@pytest.mark.parametrize("v_max, kind, extra, seed", EPISODES)
@pytest.mark.slow
def test_kinematic_constraints_hold_over_random_rollouts(v_max, kind, extra, seed):
    env = uav_confrontation_v0.parallel_env(obstacle_max_speed=v_max, max_steps=1200, **extra)
    g = np.random.default_rng(100 + seed)
    actions = _action_source(kind, env, g)
    total = dict(steps=0, clipped=0, full=0, heading_checks=0, wall=0)
    for episode in range(2):  # two episodes on one env: reset must restore a clean state
        env.reset(seed=seed if episode == 0 else None)
        stats = _check_episode(env, actions)
        for key in total:
            total[key] += stats[key]
    print(total)
    assert total["steps"] >= 500
    assert total["full"] > 1000 and total["heading_checks"] > 1000
    if kind == "sticky":
        assert total["clipped"] > 0, "sticky extreme actions should hit a wall or height limit"
    if "start_y" in extra and extra["start_y"][0] < 0.1:
        assert total["wall"] > 0, "drones starting at the side walls should touch them"


def _check_episode(env, actions):
    cfg = env.config
    w = env.unwrapped.world
    step_len = cfg.speed * cfg.dt
    max_yaw = np.deg2rad(cfg.max_yaw_step_deg)
    max_pitch = np.deg2rad(cfg.max_pitch_deg)
    assert np.array_equal(w.positions, w.starts) and np.all(w.path_length == 0.0)
    assert np.all(w.alive) and not np.any(w.done) and np.all(w.blood == cfg.blood)

    pos = w.positions.copy()
    heading = w.headings.copy()
    blood = w.blood.copy()
    alive = w.alive.copy()
    done = w.done.copy()
    flown = np.zeros(w.n_agents)
    prev_clipped = np.ones(w.n_agents, dtype=bool)
    prev_vel_heading = np.zeros(w.n_agents)
    stats = dict(steps=0, clipped=0, full=0, heading_checks=0, wall=0)
    t = 0
    while env.agents:
        env.step(actions(t))
        t += 1
        active = alive & ~done  # drones that could move this step
        new_pos = w.positions.copy()
        seg = np.linalg.norm(new_pos - pos, axis=-1)
        flown += seg

        # height band and arena
        assert np.all(new_pos[:, 2] >= cfg.z_min) and np.all(new_pos[:, 2] <= cfg.z_max)
        assert np.all(new_pos[:, :2] >= 0.0)
        assert np.all(new_pos[:, 0] <= cfg.arena_x) and np.all(new_pos[:, 1] <= cfg.arena_y)
        # segment length: C dt, shorter only at a flow-field stall / wall / height limit / L_max
        stall = env.unwrapped.last_facts.speed_factor
        assert np.all((stall > 0.0) & (stall <= 1.0))
        expected = step_len * stall
        assert np.all(seg <= expected + TOL)
        clipped = _on_boundary(new_pos, cfg) | (w.path_length >= cfg.max_path_length - TOL)
        short = active & (seg < expected - TOL)
        assert not np.any(short & ~clipped), f"step {t}: short steps without a limit: {seg[short & ~clipped]}"
        stats["clipped"] += int((active & clipped).sum())
        stats["full"] += int((active & ~clipped).sum())
        xy_wall = (new_pos[:, 1] == 0.0) | (new_pos[:, 1] == cfg.arena_y) | (new_pos[:, 0] == 0.0) \
            | (new_pos[:, 0] == cfg.arena_x)
        stats["wall"] += int((active & xy_wall).sum())
        # path length bookkeeping and L_max
        assert np.allclose(w.path_length, flown, atol=1e-9)
        assert np.all(w.path_length <= cfg.max_path_length + TOL)
        # inactive drones (done or destroyed before this step) do not move
        assert np.array_equal(new_pos[~active], pos[~active])
        assert np.all(seg[~active] == 0.0)
        # yaw-rate limit on the heading and on the velocity direction
        new_heading = w.headings.copy()
        assert np.all(np.abs(wrap_angle(new_heading - heading)[active]) <= max_yaw + TOL)
        assert np.array_equal(new_heading[~active], heading[~active])
        vel = w.velocities
        horizontal = np.hypot(vel[:, 0], vel[:, 1])
        free = active & ~clipped & (seg > 0.5 * step_len)
        vel_heading = np.arctan2(vel[:, 1], vel[:, 0])
        assert np.allclose(wrap_angle(vel_heading - new_heading)[free], 0.0, atol=1e-9)
        both_free = free & ~prev_clipped
        assert np.all(np.abs(wrap_angle(vel_heading - prev_vel_heading)[both_free]) <= max_yaw + 1e-9)
        stats["heading_checks"] += int(both_free.sum())
        # pitch limit: commanded direction always, flown velocity wherever no limit cut the step
        facing = w.facing
        facing_pitch = np.arctan2(facing[:, 2], np.hypot(facing[:, 0], facing[:, 1]))
        assert np.all(np.abs(facing_pitch) <= max_pitch + TOL)
        vel_pitch = np.arctan2(vel[:, 2], horizontal)
        assert np.all(np.abs(vel_pitch[free]) <= max_pitch + TOL)
        assert np.allclose(np.linalg.norm(vel[free], axis=-1), cfg.speed * stall[free])
        # blood, alive and done are monotone
        assert np.all(w.blood >= 0)
        assert np.all(w.blood <= blood)
        assert not np.any(w.alive & ~alive), "a destroyed drone came back"
        assert not np.any(done & ~w.done), "a done drone was un-done"
        assert np.array_equal(w.alive, w.blood > 0)

        prev_clipped = clipped | ~active
        prev_vel_heading = vel_heading
        pos, heading, blood, alive, done = new_pos, new_heading, w.blood.copy(), w.alive.copy(), w.done.copy()
        stats["steps"] += 1
    return stats


@pytest.mark.parametrize("v_max", [0.0, 0.1])
def test_obstacles_follow_in_phase_sine(v_max):
    env = uav_confrontation_v0.parallel_env(obstacle_max_speed=v_max)
    cfg = env.config
    env.reset(seed=0)
    w = env.unwrapped.world
    omega = v_max / cfg.obstacle_amplitude
    y0 = np.array(cfg.obstacle_y)
    peak = 0.0
    for t in range(1, 400):
        if not env.agents:
            break
        env.step({a: np.zeros(3) for a in env.agents})
        time = t * cfg.dt
        assert np.allclose(w.obstacle_centers[:, 1], y0 + cfg.obstacle_amplitude * np.sin(omega * time))
        assert np.allclose(w.obstacle_centers[:, 0], cfg.obstacle_x)
        assert np.allclose(w.obstacle_centers[:, 2], cfg.obstacle_height / 2)
        vy = w.obstacle_velocities[:, 1]
        assert np.allclose(vy, cfg.obstacle_amplitude * omega * np.cos(omega * time))
        assert np.allclose(w.obstacle_velocities[:, [0, 2]], 0.0)
        assert np.ptp(w.obstacle_centers[:, 1] - y0) < 1e-12  # in phase
        peak = max(peak, np.abs(vy).max())
    assert peak <= v_max + 1e-12
    if v_max:
        assert peak > 0.95 * v_max


@pytest.mark.parametrize("l_max", [1.0, 1.005])
def test_drones_stop_at_max_path_length(l_max):
    env = uav_confrontation_v0.parallel_env(max_path_length=l_max, p_hit=0.0)
    cfg = env.config
    env.reset(seed=0)
    w = env.unwrapped.world
    g = np.random.default_rng(0)
    n_steps_needed = int(np.ceil(l_max / (cfg.speed * cfg.dt) - 1e-9))
    last = None
    for t in range(1, 200):
        if not env.agents:
            break
        _, _, terms, truncs, _ = env.step({a: g.uniform(-1, 1, 3) for a in env.agents})
        last = (t, terms, truncs)
        if t < n_steps_needed:
            assert not w.done.any()
            assert np.all(w.path_length < l_max)
    t, terms, truncs = last
    assert t == n_steps_needed, f"episode should end when L_max is flown, at step {n_steps_needed}, not {t}"
    assert all(terms.values()) and not any(truncs.values())
    assert np.all(w.done) and np.all(w.alive) and not np.any(w.reached)
    assert np.allclose(w.path_length, l_max, atol=1e-9, rtol=0)
    # the final, cut step is the remainder of L_max
    assert np.allclose(np.linalg.norm(env.unwrapped.trails[-1] - env.unwrapped.trails[-2], axis=-1),
                       l_max - (n_steps_needed - 1) * cfg.speed * cfg.dt, atol=1e-9)


def test_done_drone_stays_at_its_target():
    env = uav_confrontation_v0.parallel_env(p_hit=0.0, obstacle_max_speed=0.0, n_per_team=1, start_y=(2.2,))
    env.reset(seed=0)
    w = env.unwrapped.world
    positions_when_done = {}
    for _ in range(600):
        if not env.agents:
            break
        env.step({a: np.zeros(3) for a in env.agents})
        for i in np.flatnonzero(w.done):
            positions_when_done.setdefault(i, w.positions[i].copy())
            assert np.array_equal(w.positions[i], positions_when_done[i])
    assert np.all(w.reached) and np.all(w.done)
    assert np.all(np.linalg.norm(w.positions - w.targets, axis=-1) < env.config.complete_distance)
    assert np.allclose(env.last_facts.r_distance, 0.0)


@pytest.mark.parametrize("p_hit", [0.4, 1.0])
@pytest.mark.slow
def test_engagement_accounting_holds_every_step(p_hit):
    """docs/environment.md#engagement bookkeeping on every step, with and without enemies in a cone: hits only where there are
    detections (all of them at p_hit = 1), detections only between active enemies within R_u, one hit point
    per hit taken, dealt totals equal taken totals, and r_d counts the detections."""
    env = uav_confrontation_v0.parallel_env(p_hit=p_hit)
    cfg = env.config
    env.reset(seed=11)
    g = np.random.default_rng(11)
    w = env.world
    team = w.team_index
    steps_with, steps_without = 0, 0
    for _ in range(2000):
        active = w.alive & ~w.done
        blood = w.blood
        env.step({a: g.uniform(-1.0, 1.0, 3) for a in env.agents})
        facts = env.last_facts
        detections, hits = facts.detections, facts.hits
        steps_with += bool(detections.any())
        steps_without += not detections.any()
        assert not (hits & ~detections).any()
        if p_hit == 1.0:
            assert np.array_equal(hits, detections)
        pairs = np.argwhere(detections)
        assert all(team[j] != team[i] and active[j] and active[i] for j, i in pairs)
        assert np.all(w._pair_distance[detections] <= cfg.detect_radius + TOL)
        assert np.array_equal(w.blood, np.maximum(blood - hits.sum(axis=0), 0))
        assert np.array_equal(w.alive, w.blood > 0)
        assert w.hits_dealt.sum() == w.hits_taken.sum()
        np.testing.assert_array_equal(facts.r_detect, cfg.r_detect * detections.sum(axis=1))
        np.testing.assert_array_equal(facts.r_attack, cfg.r_hit * hits.sum(axis=1))
        np.testing.assert_array_equal(facts.newly_destroyed, (blood > 0) & (w.blood == 0))
        if not env.agents:
            env.reset()
    assert steps_with > 20 and steps_without > 200, (steps_with, steps_without)
