"""Contact and detection geometry by value: r_c against drones and against the solid cylinder (side, lid,
rim; docs/environment.md#rewards), the cylinder distance of :func:`envs.observations.entity_geometry`, and the detection cone's
angle (docs/environment.md#engagement)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs import engagement, observations, rewards
from envs.config import UAVConfig
from envs.world import World

# one drone per team, static cylinders at x = 4, y = 1.5, 3.0, 4.5 (rho_o = 0.4, H = 1), rho_u = 0.1
CFG = UAVConfig(n_per_team=1, start_y=(3.0,), obstacle_max_speed=0.0, p_hit=0.0)
RHO_U, RHO_O, H = CFG.drone_radius, CFG.obstacle_radius, CFG.obstacle_height
AXIS = np.array([4.0, 3.0])  # the middle cylinder's axis
FAR = np.array([7.5, 5.8, 1.9])  # a place for the other drone, more than contact away from everything


def _world_at(red, blue=FAR, config=CFG) -> World:
    """A world with the two drones put at ``red`` and ``blue`` and its geometry recomputed."""
    world = World(config)
    world._pos = np.array([red, blue], dtype=float).T.copy()
    world._update_geometry()
    return world


def _collision(world: World) -> np.ndarray:
    """r_c of each drone, as the step computes it from the world's geometry (every drone active)."""
    active = np.ones(world.n_agents, dtype=bool)
    r_c, collided = rewards.collision_reward(world._entity_distance, world.contact, world.search_masks[0], active,
                                             world.config.k_collision)
    assert np.array_equal(collided, r_c < 0.0)
    return r_c


def _over_axis(radial: float, height_above_lid: float) -> list[float]:
    """A point ``radial`` metres from the middle cylinder's axis (toward +x), ``height_above_lid`` over z = H."""
    return [AXIS[0] + radial, AXIS[1], H + height_above_lid]


def _spec_penalty(d: float, s: float, k_c: float = 1.0) -> float:
    """docs/environment.md#rewards: r_c = k_c (d - s) / s when d < s, else 0."""
    return k_c * (d - s) / s if d < s else 0.0


# ---------------------------------------------------------------------------------------------- the lid
def test_sphere_clear_of_the_lid_is_not_penalised():
    """0.2 m above the lid's centre the sphere (rho_u = 0.1) is 0.1 m clear: no penalty (measured to the axis
    segment it was d = 0.2 < 0.5 and r_c = -0.6)."""
    world = _world_at(_over_axis(0.0, 0.2))
    r_c = _collision(world)
    assert r_c[0] == 0.0 and r_c[1] == 0.0
    assert world.obstacle_distance[0, 1] == pytest.approx(0.2 + RHO_O, abs=1e-12)  # d = g + rho_o


@pytest.mark.parametrize("height", [0.08, 0.05, 0.01])
def test_sphere_cutting_into_the_lid_pays_the_formula(height):
    """Over the lid g is the height above it; d = g + rho_o goes into docs/environment.md#rewards's formula."""
    r_c = _collision(_world_at(_over_axis(0.1, height)))
    expected = _spec_penalty(height + RHO_O, RHO_U + RHO_O)
    assert expected < 0.0
    assert r_c[0] == pytest.approx(expected, abs=1e-12)
    assert r_c[1] == 0.0


@pytest.mark.parametrize("radial, height, g", [
    (0.46, 0.03, math.hypot(0.06, 0.03)),  # sphere cuts the rim
    (0.47, 0.06, math.hypot(0.07, 0.06)),  # just cuts it
    (0.48, 0.07, math.hypot(0.08, 0.07)),  # 0.106 > rho_u: clear (to the axis segment it was 0.485 < 0.5)
])
def test_rim_is_measured_to_the_edge(radial, height, g):
    """Beyond the radius and above the lid the nearest point is the rim: g = hypot(radial gap, height)."""
    world = _world_at(_over_axis(radial, height))
    assert world.obstacle_distance[0, 1] == pytest.approx(g + RHO_O, abs=1e-12)
    assert _collision(world)[0] == pytest.approx(_spec_penalty(g + RHO_O, RHO_U + RHO_O), abs=1e-12)


def test_side_contact_and_the_penalty_inside():
    """Beside the cylinder d is the distance to the axis; inside the solid cylinder g = 0 (d = rho_o)."""
    for radial, z in ((0.45, 0.5), (0.42, 0.05), (0.499, 0.9)):
        r_c = _collision(_world_at([AXIS[0] - radial, AXIS[1], z]))
        assert r_c[0] == pytest.approx(_spec_penalty(radial, RHO_U + RHO_O), abs=1e-12)
    assert _collision(_world_at([AXIS[0] - 0.51, AXIS[1], 0.5]))[0] == 0.0
    inside = _collision(_world_at([AXIS[0] - 0.2, AXIS[1], 0.5]))
    assert inside[0] == pytest.approx(-RHO_U / (RHO_U + RHO_O), abs=1e-12)  # the deepest penalty, -0.2


def test_drone_contacts_pay_the_formula_and_add_up():
    """Two drones 0.15 m apart: both pay k_c (d - 2 rho_u) / (2 rho_u); beside a cylinder too, the terms add."""
    cfg = CFG.replace(k_collision=2.0)
    r_c = _collision(_world_at([2.0, 3.0, 0.5], [2.0, 3.15, 0.5], cfg))
    expected = _spec_penalty(0.15, 2 * RHO_U, k_c=2.0)
    assert expected == pytest.approx(-0.5)
    np.testing.assert_allclose(r_c, [expected, expected], rtol=0, atol=1e-12)
    # red 0.45 from the axis, blue 0.12 beyond it (0.57 from the axis, clear of the cylinder)
    r_c = _collision(_world_at([AXIS[0] - 0.45, 3.0, 0.5], [AXIS[0] - 0.57, 3.0, 0.5], cfg))
    drone = _spec_penalty(0.12, 2 * RHO_U, k_c=2.0)
    np.testing.assert_allclose(r_c, [drone + _spec_penalty(0.45, RHO_U + RHO_O, k_c=2.0), drone], atol=1e-12)


def test_step_pays_the_lid_penalty_and_the_observation_sees_the_clearance():
    """Through :meth:`World.step`: a drone flying over the lid 0.2 m up pays nothing, and the paper's gap vector
    (entries 6-8) to its nearest neighbour, the cylinder below, is its clearance g - rho_u straight down."""
    cfg = CFG.replace(start_z=H + 0.2, red_start_x=3.0, obs_mode="paper")
    world = World(cfg)
    world._done[1] = True  # blue would fly the same line the other way; parked, it has left the game
    rng = np.random.default_rng(0)
    over = 0
    for _ in range(150):
        facts = world.step(np.zeros((world.n_agents, 3)), rng)
        p = world.positions[0]
        if np.hypot(*(p[:2] - AXIS)) < RHO_O - 0.05 and p[2] > H + RHO_U + 0.02:
            over += 1
            assert facts.r_collision[0] == 0.0
            gap = world.observations()[0, 6:9]
            np.testing.assert_allclose(gap, [0.0, 0.0, -(p[2] - H - RHO_U)], atol=1e-12)
    assert over > 10, "the drone should fly over the lid"


# ---------------------------------------------------------------------------------------------- the kernel
def test_entity_geometry_finds_the_nearest_point_of_the_solid_cylinder():
    """d - rho_o is the distance to the solid cylinder, and the vector scaled to g ends on the cylinder."""
    rng = np.random.default_rng(1)
    centres = np.array([[4.0, 1.5, 0.5], [4.0, 3.0, 0.5], [4.0, 4.5, 0.5]]).T
    positions = np.stack((rng.uniform(3.0, 5.0, 400), rng.uniform(0.5, 5.5, 400), rng.uniform(0.2, 2.0, 400)))
    delta, distance = observations.entity_geometry(positions, centres, RHO_O, H)
    n = positions.shape[1]
    assert delta.shape == (3, n, n + 3) and distance.shape == (n, n + 3)
    horizontal = np.hypot(positions[0][:, None] - centres[0], positions[1][:, None] - centres[1])
    radial = np.maximum(horizontal - RHO_O, 0.0)
    vertical = np.maximum(positions[2][:, None] - H, 0.0)
    g = np.hypot(radial, vertical)
    np.testing.assert_allclose(distance[:, n:], g + RHO_O, rtol=0, atol=1e-12)
    outside = g > 1e-9
    q = positions[:, :, None] + delta[:, :, n:] * (g / distance[:, n:])  # the nearest point
    q_radial = np.hypot(q[0] - centres[0], q[1] - centres[1])
    assert np.all(q_radial[outside] <= RHO_O + 1e-9) and np.all(q[2][outside] <= H + 1e-9)
    length = np.linalg.norm(delta[:, :, n:], axis=0)
    np.testing.assert_allclose(length[outside], distance[:, n:][outside], rtol=0, atol=1e-12)
    assert 0 < np.count_nonzero(~outside) and np.all(length[~outside] == 0.0)  # inside: no direction
    np.testing.assert_allclose(distance[:, :n], np.linalg.norm(positions[:, :, None] - positions[:, None, :], axis=0),
                               rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------------------- the cone
@pytest.mark.parametrize("plane", ["horizontal", "vertical", "oblique"])
def test_cone_half_angle_detects_29_degrees_not_31(plane):
    """docs/environment.md#engagement: chi_u = 60 deg is the cone's full angle. An enemy 0.3 m away (inside R_u = 0.4) is detected 29
    deg off the flight direction and not 31 deg off, whichever way off the axis it lies."""
    facing = np.array([math.cos(0.7), math.sin(0.7), 0.0])  # any horizontal flight direction
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, facing)
    off_axis = {"horizontal": side, "vertical": up, "oblique": (side + up) / math.sqrt(2.0)}[plane]
    red = np.array([2.0, 3.0, 0.8])
    seen = {}
    for angle in (29.0, 31.0):
        a = math.radians(angle)
        blue = red + 0.3 * (math.cos(a) * facing + math.sin(a) * off_axis)
        world = _world_at(red, blue)
        world._facing = np.array([facing, facing]).T.copy()  # blue looks away from red
        active = np.ones(2, dtype=bool)
        detections = engagement.detection_matrix(world._pair_delta, world._pair_distance, world._facing, active,
                                                 world.enemy_mask, CFG.detect_radius, world.cos_half_angle)
        assert not detections[1, 0]
        seen[angle] = bool(detections[0, 1])
    assert seen == {29.0: True, 31.0: False}


def test_done_drones_are_intangible_and_invisible():
    """A design choice (docs/design.md): a done drone leaves collisions and the nearest-entity searches (and the engagement).
    Red flies one step with blue 0.15 m ahead of it: blue active, both pay r_c and see each other; blue done,
    red pays nothing and its nearest neighbour is a cylinder."""
    outcomes = {}
    for blue_done in (False, True):
        world = _world_at([2.0, 3.0, 0.5], [2.15, 3.0, 0.5], CFG.replace(obs_mode="paper"))
        world._done[1] = blue_done
        facts = world.step(np.zeros((2, 3)), np.random.default_rng(0))
        neighbour_gap = np.linalg.norm(world.observations()[0, 6:9])
        outcomes[blue_done] = (facts.r_collision[0], neighbour_gap)
    assert outcomes[False][0] < 0.0 and outcomes[False][1] < 0.2  # a drone within 0.2 m: overlapping
    assert outcomes[True][0] == 0.0
    cylinder_gap = np.linalg.norm(world.positions[0, :2] - [4.0, 3.0]) - (RHO_O + RHO_U)
    assert outcomes[True][1] == pytest.approx(cylinder_gap, abs=1e-9)
