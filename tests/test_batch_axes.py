"""The physics kernels take a batch axis: B arenas stacked give what each arena gives alone.

This is the capability the planned vectorised arenas rely on. Component-first vectors stack as
``(3, B, ...)``, per-drone scalars as ``(B, N)``; the public trailing-axis functions take ``(B, N, 3)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs import engagement, observations, rewards
from envs import flow_field as ff
from envs.config import UAVConfig
from envs.kinematics import constrained_move, constrained_move_cf, flight_directions_cf, stall_factor
from envs.world import World


def _worlds(config: UAVConfig, n_arenas: int = 3, steps: int = 40) -> list[World]:
    """Worlds driven apart by different random actions; in arena b > 0, drone b - 1 is destroyed and drone
    N - b done (and in the last one every blue drone but one), so the live-drone masks differ by arena."""
    worlds = []
    for arena in range(n_arenas):
        world = World(config)
        rng = np.random.default_rng(arena)
        for _ in range(steps + 17 * arena):
            world.step(rng.uniform(-1, 1, (world.n_agents, 3)), rng)
        if arena:
            world._alive[arena - 1] = False
            world._blood[arena - 1] = 0
            world._done[world.n_agents - arena] = True
        if arena == n_arenas - 1:
            world._alive[config.n_per_team + 1:] = False
        world._update_geometry()
        worlds.append(world)
    return worlds


def _vectors(worlds, name):
    return np.stack([getattr(w, name) for w in worlds], axis=1)


def _scalars(worlds, name):
    return np.stack([getattr(w, name) for w in worlds])


CONFIGS = {
    "default": UAVConfig(p_hit=0.5),
    "no_obstacles": UAVConfig(obstacle_x=(), obstacle_y=(), p_hit=0.5),
    "paper_obs": UAVConfig(obs_mode="paper", p_hit=0.5, obstacle_max_speed=0.1),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_step_kernels_batch_over_arenas(name):
    cfg = CONFIGS[name]
    worlds = _worlds(cfg)
    w0 = worlds[0]
    assert not all(np.array_equal(w0._pos, w._pos) for w in worlds[1:]), "arenas must differ"
    rng = np.random.default_rng(9)
    actions = rng.uniform(-1, 1, (3, len(worlds), w0.n_agents))
    pos, centres, obstacle_vel = (_vectors(worlds, a) for a in ("_pos", "_centres", "_obstacle_vel"))
    targets = np.broadcast_to(w0._targets[:, None, :], pos.shape)
    headings, path, alive, done = (_scalars(worlds, a) for a in ("_headings", "_path_length", "_alive", "_done"))
    active = alive & ~done

    direction, heading, pitch, ratio = flight_directions_cf(
        pos, targets, headings, actions, centres, obstacle_vel, w0.flow_params, w0.kin_params, w0.x_sign)
    moved, segment, boundary = constrained_move_cf(pos, direction, path, active, w0.kin_params,
                                                   stall_factor(ratio, cfg.stall_ratio))
    for b, w in enumerate(worlds):
        one = flight_directions_cf(w._pos, w._targets, w._headings, actions[:, b], w._centres, w._obstacle_vel,
                                   w.flow_params, w.kin_params, w.x_sign)
        np.testing.assert_allclose(direction[:, b], one[0], rtol=0, atol=1e-13)
        for batched, single in zip((heading, pitch, ratio), one[1:]):
            np.testing.assert_allclose(batched[b], single, rtol=0, atol=1e-13)
        single_move = constrained_move_cf(w._pos, one[0], w._path_length, w._alive & ~w._done, w.kin_params,
                                          stall_factor(one[3], cfg.stall_ratio))
        np.testing.assert_allclose(moved[:, b], single_move[0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(segment[b], single_move[1], rtol=0, atol=1e-13)
        assert np.array_equal(boundary[b], single_move[2])

    # the trailing-axis wrapper takes the batch as a leading axis
    trailing = constrained_move(np.moveaxis(pos, 0, -1), np.moveaxis(direction, 0, -1), path, active, w0.kin_params)
    for b, w in enumerate(worlds):
        alone = constrained_move(w.positions, np.moveaxis(direction[:, b], 0, -1), w._path_length,
                                 w._alive & ~w._done, w0.kin_params)
        np.testing.assert_allclose(trailing[0][b], alone[0], rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_engagement_rewards_and_observations_batch_over_arenas(name):
    cfg = CONFIGS[name]
    worlds = _worlds(cfg)
    w0 = worlds[0]
    facing, vel, pos, obstacle_vel = (_vectors(worlds, a) for a in ("_facing", "_vel", "_pos", "_obstacle_vel"))
    # the entity geometry (drones, then the solid cylinders) of the stacked arenas
    delta, distance = observations.entity_geometry(pos, _vectors(worlds, "_centres"), cfg.obstacle_radius,
                                                   cfg.obstacle_height)
    np.testing.assert_array_equal(delta, _vectors(worlds, "_entity_delta"))
    np.testing.assert_array_equal(distance, _scalars(worlds, "_entity_distance"))
    alive, done, blood = (_scalars(worlds, a) for a in ("_alive", "_done", "_blood"))
    active = alive & ~done
    n = w0.n_agents

    detections = engagement.detection_matrix(delta[..., :n], distance[..., :n], facing, active, w0.enemy_mask,
                                             cfg.detect_radius, w0.cos_half_angle)
    colliders = w0.search_masks[0] & observations.live_entities(active, cfg.n_obstacles)[..., None, :]
    r_collision, collided = rewards.collision_reward(distance, w0.contact, colliders, active, cfg.k_collision)
    steps_left = np.array([1.0 - w.step_count / cfg.max_steps for w in worlds])[:, None]
    obs = observations.local_observations(
        positions=pos, velocities=vel, targets=np.broadcast_to(w0._targets[:, None, :], pos.shape),
        blood_fraction=blood / cfg.blood, alive=alive, done=done, steps_left_fraction=steps_left,
        entity_delta=delta, entity_distance=distance, obstacle_velocities=obstacle_vel,
        search_masks=w0.search_masks, contact=w0.contact, sign_mask=w0.sign_mask[:, None, :], obs_mode=cfg.obs_mode)
    assert obs.shape == (len(worlds), n, observations.obs_dim(cfg.obs_mode))
    for b, w in enumerate(worlds):
        w_active = w._alive & ~w._done
        alone = engagement.detection_matrix(w._pair_delta, w._pair_distance, w._facing, w_active, w.enemy_mask,
                                            cfg.detect_radius, w.cos_half_angle)
        assert np.array_equal(detections[b], alone)
        w_colliders = w.search_masks[0] & observations.live_entities(w_active, cfg.n_obstacles)
        alone_r = rewards.collision_reward(w._entity_distance, w.contact, w_colliders, w_active, cfg.k_collision)
        np.testing.assert_array_equal(r_collision[b], alone_r[0])
        assert np.array_equal(collided[b], alone_r[1])
        np.testing.assert_array_equal(obs[b], w.observations())


def test_public_flow_field_takes_a_leading_batch_axis():
    params = ff.FlowParams.from_config(UAVConfig())
    rng = np.random.default_rng(3)
    positions = np.column_stack((rng.uniform(2, 6, 40), rng.uniform(0.5, 5.5, 40), rng.uniform(0.2, 1.2, 40)))
    positions = positions.reshape(4, 10, 3)
    targets = np.broadcast_to([7.0, 3.0, 0.5], positions.shape)
    centres = np.stack([np.array([[4.0, 1.5, 0.5], [4.0, 3.0, 0.5], [4.0, 4.5, 0.5]]) + [0.0, 0.1 * b, 0.0]
                        for b in range(4)])
    velocities = np.broadcast_to([0.0, 0.05, 0.0], centres.shape)
    flow = ff.attractive_flow(positions, targets, 0.2)
    alpha = rng.uniform(-np.pi, np.pi, (4, 10))
    batched = ff.ifds_velocity(positions, targets, flow, alpha, centres, velocities, params)
    assert batched.shape == (4, 10, 3)
    for b in range(4):
        alone = ff.ifds_velocity(positions[b], targets[b], flow[b], alpha[b], centres[b], velocities[b], params)
        np.testing.assert_allclose(batched[b], alone, rtol=0, atol=1e-15)
