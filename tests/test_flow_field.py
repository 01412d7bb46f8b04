"""Tests of the disturbed flow field (IFDS, docs/environment.md#flow-field): pure functions of :mod:`envs.flow_field` and
:mod:`envs.kinematics`, and zero-action flights through the env's world."""

from __future__ import annotations

import numpy as np
import pytest

from envs import flow_field as ff
from envs.config import UAVConfig
from envs.kinematics import KinematicParams, constrained_move, flight_directions, stall_factor
from envs.world import World

CFG = UAVConfig()
PARAMS = ff.FlowParams.from_config(CFG)
CONTACT = CFG.obstacle_radius + CFG.drone_radius  # the cylinder grown by the drone's radius
DEFAULT_CENTRES = np.array([[4.0, 1.5, 0.5], [4.0, 3.0, 0.5], [4.0, 4.5, 0.5]])


def _surface_points(g, n, centre, params):
    """Points with Gamma = 1 on a grown cylinder (super-ellipsoid) around ``centre``."""
    sz = g.uniform(-0.9, 0.9, n)
    z = centre[2] + sz * params.vertical_radius
    horizontal = params.radius * np.sqrt(1.0 - sz ** (2 * params.z_exponent))
    angle = g.uniform(-np.pi, np.pi, n)
    return np.stack((centre[0] + horizontal * np.cos(angle), centre[1] + horizontal * np.sin(angle), z), axis=-1)


# ---------------------------------------------------------------------------------------------- Gamma
def test_gamma_is_one_on_surface_above_outside_below_inside():
    g = np.random.default_rng(0)
    centre = DEFAULT_CENTRES[1:2]
    pts = _surface_points(g, 500, centre[0], PARAMS)
    gamma, grad, axis = ff.cylinder_gamma(pts, centre, PARAMS)
    assert gamma.shape == (500, 1) and grad.shape == (500, 1, 3)
    assert np.allclose(gamma, 1.0, atol=1e-9)
    outward = centre[0] + (pts - centre[0]) * 1.05
    inward = centre[0] + (pts - centre[0]) * 0.95
    assert np.all(ff.cylinder_gamma(outward, centre, PARAMS)[0] > 1.0)
    assert np.all(ff.cylinder_gamma(inward, centre, PARAMS)[0] < 1.0)
    # gradient = numerical gradient
    eps = 1e-6
    for axis_i in range(3):
        shift = np.zeros(3)
        shift[axis_i] = eps
        num = (ff.cylinder_gamma(pts + shift, centre, PARAMS)[0] - ff.cylinder_gamma(pts - shift, centre, PARAMS)[0]) / (2 * eps)
        assert np.allclose(num[:, 0], grad[:, 0, axis_i], rtol=1e-5, atol=1e-5)
    assert np.allclose(axis[:, 0], np.hypot(pts[:, 0] - 4.0, pts[:, 1] - 3.0))
    # the flow field's grown radius covers drone + obstacle (docs/environment.md#flow-field)
    # ... sideways and upward (c = H/2 + rho_u + margin, docs/design.md#environment)
    assert PARAMS.radius >= CONTACT
    assert PARAMS.vertical_radius >= CFG.obstacle_height / 2 + CFG.drone_radius


def test_attractive_flow_points_to_target_at_speed_c():
    g = np.random.default_rng(1)
    p = g.uniform(0, 6, (50, 3))
    t = g.uniform(0, 6, (50, 3))
    u = ff.attractive_flow(p, t, 0.2)
    assert np.allclose(np.linalg.norm(u, axis=-1), 0.2)
    assert np.allclose(np.cross(u, t - p), 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", u, t - p) > 0)


def test_tangent_alpha_zero_is_horizontal_and_every_tangent_is_normal_to_n():
    g = np.random.default_rng(2)
    grad = g.normal(size=(40, 3, 3))
    alpha = g.uniform(-np.pi, np.pi, 40)
    t = ff.tangent_vectors(grad, alpha)
    assert np.allclose(np.einsum("nki,nki->nk", t, grad), 0.0, atol=1e-12)
    t0 = ff.tangent_vectors(grad, np.zeros(40))
    assert np.allclose(t0, np.stack((grad[..., 1], -grad[..., 0], np.zeros((40, 3))), axis=-1))


# ---------------------------------------------------------------------------------------------- nᵀ M u = 0
@pytest.mark.parametrize("moving", [False, True])
def test_normal_component_vanishes_on_surface(moving):
    """On Gamma = 1, nᵀ M_k w = 0 for flows w pointing into the obstacle (w = u − v_k when it moves)."""
    g = np.random.default_rng(3)
    centres = DEFAULT_CENTRES[1:2]
    pts = _surface_points(g, 2000, centres[0], PARAMS)
    _, grad, _ = ff.cylinder_gamma(pts, centres, PARAMS)
    n_hat = grad[:, 0] / np.linalg.norm(grad[:, 0], axis=-1, keepdims=True)
    # a target behind the obstacle, so that the flow points inward
    targets = pts - 3.0 * n_hat + g.normal(scale=0.5, size=pts.shape)
    u = ff.attractive_flow(pts, targets, CFG.speed)
    velocity = np.array([[0.0, 0.1, 0.0]]) if moving else np.zeros((1, 3))
    w = u - velocity[0]
    inward = np.einsum("ni,ni->n", w, grad[:, 0]) < -1e-3 * np.linalg.norm(grad[:, 0], axis=-1)
    assert inward.sum() > 1000
    pts, targets, u, w, grad = pts[inward], targets[inward], u[inward], w[inward], grad[inward]
    alpha = g.uniform(-np.pi, np.pi, len(pts))
    for a in (np.zeros(len(pts)), alpha):
        m = ff.modulation_matrices(pts, targets, u, a, centres, velocity, PARAMS)[0]
        assert m.shape == (len(pts), 1, 3, 3)
        assert np.allclose(ff.cylinder_gamma(pts, centres, PARAMS)[0], 1.0, atol=1e-9)
        mw = np.einsum("nij,nj->ni", m[:, 0], w)
        n_mw = np.einsum("ni,ni->n", grad[:, 0], mw)
        scale = np.linalg.norm(grad[:, 0], axis=-1) * np.linalg.norm(w, axis=-1)
        assert np.max(np.abs(n_mw) / scale) < 1e-9
        # not trivially: the tangential part of the flow survives on the surface (M w is not zero)
        assert np.median(np.linalg.norm(mw, axis=-1) / np.linalg.norm(w, axis=-1)) > 0.1
    outside = centres[0] + (pts - centres[0]) * np.array([1.3, 1.3, 1.0])
    m = ff.modulation_matrices(outside, targets, u, np.zeros(len(pts)), centres, velocity, PARAMS)[0]
    normal_out = ff.cylinder_gamma(outside, centres, PARAMS)[1][:, 0]
    n_mw = np.einsum("ni,nij,nj->n", normal_out, m[:, 0], w)
    approaching = np.einsum("ni,ni->n", normal_out, w) < 0
    assert approaching.sum() > 500
    assert np.all(n_mw[approaching] < 0.0), "outside the surface the inward flow is damped, not removed"


def test_modulation_is_identity_when_moving_away():
    g = np.random.default_rng(4)
    centres = DEFAULT_CENTRES
    p = np.array([[3.0, 3.0, 0.5], [3.3, 1.2, 0.4]])
    targets = np.array([[0.5, 3.0, 0.5], [0.5, 0.5, 0.4]])  # flying away from every cylinder
    u = ff.attractive_flow(p, targets, 0.2)
    m = ff.modulation_matrices(p, targets, u, g.uniform(-3, 3, 2), centres, np.zeros((3, 3)), PARAMS)[0]
    normal = ff.cylinder_gamma(p, centres, PARAMS)[1]
    assert np.all(np.einsum("nki,ni->nk", normal, u) >= 0)
    assert np.allclose(m, np.eye(3))
    mbar = ff.combined_modulation(p, targets, u, np.zeros(2), centres, np.zeros((3, 3)), PARAMS)
    assert np.allclose(mbar, np.eye(3))
    assert np.allclose(ff.ifds_velocity(p, targets, u, np.zeros(2), centres, np.zeros((3, 3)), PARAMS), u)


def test_ifds_velocity_equals_weighted_matrix_form():
    g = np.random.default_rng(5)
    p = np.column_stack((g.uniform(2.5, 5.5, 200), g.uniform(0.5, 5.5, 200), g.uniform(0.2, 1.2, 200)))
    targets = np.column_stack((np.full(200, 7.0), g.uniform(1, 5, 200), np.full(200, 0.5)))
    centres = DEFAULT_CENTRES + np.array([0.0, 0.3, 0.0])
    velocities = np.tile([0.0, 0.07, 0.0], (3, 1))
    u = ff.attractive_flow(p, targets, 0.2)
    alpha = g.uniform(-np.pi, np.pi, 200)
    m = ff.modulation_matrices(p, targets, u, alpha, centres, velocities, PARAMS)[0]
    weights = ff.obstacle_weights(ff.cylinder_gamma(p, centres, PARAMS)[0])
    w = u[:, None, :] - velocities[None]
    expected = np.einsum("nk,nki->ni", weights, np.einsum("nkij,nkj->nki", m, w) + velocities[None])
    got = ff.ifds_velocity(p, targets, u, alpha, centres, velocities, PARAMS)
    assert np.allclose(got, expected, atol=1e-12)
    mbar = ff.combined_modulation(p, targets, u, alpha, centres, np.zeros((3, 3)), PARAMS)
    static = ff.ifds_velocity(p, targets, u, alpha, centres, np.zeros((3, 3)), PARAMS)
    assert np.allclose(np.einsum("nij,nj->ni", mbar, u), static, atol=1e-12)


# ---------------------------------------------------------------------------------------------- M̄ -> I
def test_combined_modulation_tends_to_identity_far_away():
    centres = DEFAULT_CENTRES
    zero_v = np.zeros((3, 3))
    rng = np.random.default_rng(6)
    for direction_angle in rng.uniform(-np.pi, np.pi, 6):
        ray = np.array([np.cos(direction_angle), np.sin(direction_angle), 0.0])
        distances = np.array([3.0, 10.0, 1e2, 1e3, 1e4, 1e5, 1e6])
        p = np.array([4.0, 3.0, 0.5]) + distances[:, None] * ray
        targets = np.tile([4.0, 3.0, 0.5], (len(distances), 1)) - 2.0 * ray  # flying toward the cylinders
        u = ff.attractive_flow(p, targets, 0.2)
        mbar = ff.combined_modulation(p, targets, u, np.zeros(len(distances)), centres, zero_v, PARAMS)
        error = np.linalg.norm(mbar - np.eye(3), axis=(-2, -1))
        assert np.all(np.diff(error) < 0), f"|M̄ − I| must shrink with distance: {error}"
        assert error[0] > 0.1, "close to the cylinders the field must modulate"
        assert error[-1] < 0.03
    # far above the cylinders too (Gamma grows with z^(2r))
    heights = np.array([1.5, 2.0, 3.0, 5.0, 20.0, 60.0])
    p = np.column_stack((np.full(6, 4.0), np.full(6, 3.0), heights))
    targets = np.tile([4.0, 3.0, -50.0], (6, 1))
    u = ff.attractive_flow(p, targets, 0.2)
    mbar = ff.combined_modulation(p, targets, u, np.zeros(6), centres, zero_v, PARAMS)
    error = np.linalg.norm(mbar - np.eye(3), axis=(-2, -1))
    assert np.all(np.diff(error) < 0) and error[-1] < 1e-2
    # no obstacles at all: exactly the identity
    empty = ff.combined_modulation(p, targets, u, np.zeros(6), np.zeros((0, 3)), np.zeros((0, 3)), PARAMS)
    assert np.array_equal(empty, np.broadcast_to(np.eye(3), (6, 3, 3)))


# ---------------------------------------------------------------------------------------------- weights
def test_obstacle_weights_full_product_hand_computed():
    gamma = np.array([1.5, 2.0, 5.0])
    e1, e2, e3 = gamma - 1.0
    w1 = e2 / (e2 + e1) * e3 / (e3 + e1)
    w2 = e1 / (e1 + e2) * e3 / (e3 + e2)
    w3 = e1 / (e1 + e3) * e2 / (e2 + e3)
    expected = np.array([w1, w2, w3]) / (w1 + w2 + w3)
    got = ff.obstacle_weights(gamma)
    assert np.allclose(got, expected, rtol=1e-12)
    assert np.allclose(got, [0.6722689075630253, 0.3025210084033614, 0.025210084033613446])
    # the first-factor-only bug (docs/environment.md#flow-field) gives something else
    first_only = np.array([e2 / (e2 + e1), e1 / (e1 + e2), e1 / (e1 + e3)])
    assert not np.allclose(got, first_only / first_only.sum(), atol=1e-3)


def test_obstacle_weights_sum_to_one_and_match_brute_force():
    g = np.random.default_rng(7)
    for k in (1, 2, 3, 4, 6):
        gamma = 1.0 + g.exponential(2.0, size=(50, 5, k))
        got = ff.obstacle_weights(gamma)
        assert got.shape == gamma.shape
        assert np.allclose(got.sum(axis=-1), 1.0)
        assert np.all(got >= 0)
        excess = gamma - 1.0
        brute = np.ones_like(gamma)
        for a in range(k):
            for i in range(k):
                if i != a:
                    brute[..., a] *= excess[..., i] / (excess[..., i] + excess[..., a])
        brute /= brute.sum(axis=-1, keepdims=True)
        assert np.allclose(got, brute, rtol=1e-10)
    # on obstacle 1's surface its weight is 1: it alone shapes the flow there
    on_surface = ff.obstacle_weights(np.array([3.0, 1.0, 2.0]))
    assert np.allclose(on_surface, [0.0, 1.0, 0.0], atol=1e-9)
    # the nearer obstacle (smaller Gamma) weighs more
    assert np.all(np.diff(ff.obstacle_weights(np.array([1.1, 1.5, 2.0, 9.0]))) < 0)


# ---------------------------------------------------------------------------------------------- flights
def _entered(positions, centres):
    """Drones whose centre is inside a cylinder grown by the drone radius (below its top)."""
    axis = np.hypot(positions[:, None, 0] - centres[None, :, 0], positions[:, None, 1] - centres[None, :, 1])
    below = positions[:, None, 2] < CFG.obstacle_height
    return ((axis < CONTACT) & below).any(axis=1)


def _zero_action_world_flight(start_y, start_z, v_max, max_steps=1500):
    cfg = UAVConfig(n_per_team=len(start_y), start_y=tuple(start_y), start_z=start_z, p_hit=0.0,
                    obstacle_max_speed=v_max, max_steps=max_steps)
    world = World(cfg)
    rng = np.random.default_rng(0)
    entered = np.zeros(world.n_agents, dtype=bool)
    zeros = np.zeros((world.n_agents, 3))
    steps = 0
    while True:
        facts = world.step(zeros, rng)
        steps += 1
        entered |= _entered(world.positions, world.obstacle_centers)
        if facts.terminated or facts.truncated:
            break
    return world, entered, steps


# 34 evenly spaced lines plus the default start lines; the exact head-on line of the middle cylinder
# (y = 3.0, a saddle of the flow field, docs/environment.md#flow-field) has its own test below
START_LINES = tuple(sorted(set(np.round(np.linspace(0.25, 5.75, 34), 6)) | {1.5, 2.5, 3.5, 4.5}))


@pytest.mark.parametrize("v_max", [0.0, 0.05, 0.1])
@pytest.mark.parametrize("start_z", [0.3, 0.5, 0.8])
@pytest.mark.slow
def test_zero_action_flight_never_enters_grown_cylinder(v_max, start_z, record_property):
    assert len(START_LINES) >= 30 and 3.0 not in START_LINES
    world, entered, steps = _zero_action_world_flight(START_LINES, start_z, v_max)
    assert not entered.any(), f"{entered.sum()} drones entered a grown cylinder: y = " \
        f"{[START_LINES[i % len(START_LINES)] for i in np.flatnonzero(entered)]}"
    fraction = world.reached.mean()
    record_property("reached_fraction", float(fraction))
    print(f"v_max={v_max} z={start_z}: reached {fraction:.3f} of {world.n_agents} drones in {steps} steps")
    assert fraction >= 0.9


def test_zero_action_head_on_line_does_not_enter_grown_cylinder():
    """The exact head-on line of the middle cylinder (V = 0, tau = 0): docs/environment.md#flow-field allows a stall on the surface,
    and the reference prototype flew it with no entry; the drone must not fly into the grown cylinder."""
    world, entered, _ = _zero_action_world_flight((3.0,), 0.5, 0.0, max_steps=800)
    assert not entered.any()


def _gap_to_solid_cylinder(positions, centres):
    """Distance from each drone centre to the nearest solid cylinder (radius rho_o, z in [0, H])."""
    horizontal = np.hypot(positions[:, None, 0] - centres[None, :, 0], positions[:, None, 1] - centres[None, :, 1])
    dh = np.maximum(horizontal - CFG.obstacle_radius, 0.0)
    dz = np.maximum(positions[:, None, 2] - CFG.obstacle_height, 0.0) + np.maximum(-positions[:, None, 2], 0.0)
    return np.hypot(dh, dz).min(axis=1)


@pytest.mark.parametrize("v_max", [0.0, 0.1])
@pytest.mark.parametrize("start_z", [0.5, 0.8, 0.95])
@pytest.mark.slow
def test_zero_action_drone_sphere_never_touches_a_cylinder(v_max, start_z):
    """The drone's sphere must stay out of the solid cylinder everywhere, lid and rim included (docs/environment.md#flow-field: the
    flow field keeps the drone's centre out of the obstacle grown by the drone's radius)."""
    cfg = UAVConfig(n_per_team=len(START_LINES), start_y=START_LINES, start_z=start_z, p_hit=0.0,
                    obstacle_max_speed=v_max)
    world = World(cfg)
    rng = np.random.default_rng(0)
    zeros = np.zeros((world.n_agents, 3))
    min_gap = np.full(world.n_agents, np.inf)
    while True:
        facts = world.step(zeros, rng)
        min_gap = np.minimum(min_gap, _gap_to_solid_cylinder(world.positions, world.obstacle_centers))
        if facts.terminated or facts.truncated:
            break
    touching = min_gap < CFG.drone_radius
    assert not touching.any(), (f"{touching.sum()} of {world.n_agents} drone spheres cut into a cylinder "
                                f"(smallest centre-to-cylinder gap {min_gap.min():.4f} m < rho_u = {CFG.drone_radius})")


def test_zero_action_flight_with_pure_functions():
    """kinematics.flight_directions + constrained_move, one static cylinder, many start points and heights."""
    cfg = CFG
    kin = KinematicParams.from_config(cfg)
    centres = np.array([[4.0, 3.0, 0.5]])
    velocities = np.zeros((1, 3))
    ys = np.linspace(1.01, 4.99, 32)  # none exactly head-on
    zs = (0.3, 0.5, 0.7)
    starts = np.array([[1.0, y, z] for z in zs for y in ys])
    # targets behind the cylinder, crossing lines included
    targets = np.array([[7.0, 6.0 - y, z] for z in zs for y in ys])
    n = len(starts)
    positions = starts.copy()
    to_target = targets - starts
    headings = np.arctan2(to_target[:, 1], to_target[:, 0])
    path = np.zeros(n)
    done = np.zeros(n, dtype=bool)
    entered = np.zeros(n, dtype=bool)
    actions = np.zeros((n, 3))
    for _ in range(900):
        direction, new_heading, _, flow_ratio = flight_directions(positions, targets, headings, actions, centres,
                                                                  velocities, PARAMS, kin)
        positions, seg, _ = constrained_move(positions, direction, path, ~done, kin,
                                             stall_factor(flow_ratio, cfg.stall_ratio))
        headings = np.where(done, headings, new_heading)
        path += seg
        entered |= _entered(positions, centres)
        done |= np.linalg.norm(positions - targets, axis=-1) < cfg.complete_distance
        if done.all():
            break
    assert not entered.any(), f"{entered.sum()} of {n} entered"
    print(f"pure-function flights: reached {done.mean():.3f} of {n}")
    assert done.mean() >= 0.9


# ---------------------------------------------------------------------------------------------- M_k by hand
def _hand_modulation(p, target, alpha, centre, velocity, cfg):
    """M_k of docs/environment.md#flow-field for one drone and one cylinder, written out from the formulas with plain floats (no
    code of :mod:`envs.flow_field`). Returns (M, rho_k, sigma_k, tau, n·w)."""
    a = b = cfg.obstacle_radius + cfg.drone_radius + cfg.safety_margin  # R_eff
    c = cfg.obstacle_height / 2 + cfg.drone_radius + cfg.safety_margin  # docs/design.md: grown upward too
    r = cfg.cylinder_z_exponent
    x, y, z = p - centre
    gamma = (x / a) ** 2 + (y / b) ** 2 + (z / c) ** (2 * r)
    gx, gy, gz = 2 * x / a ** 2, 2 * y / b ** 2, 2 * r * z ** (2 * r - 1) / c ** (2 * r)
    n = np.array([gx, gy, gz])
    t = np.array([[gy, gx * gz, gx], [-gx, gy * gz, gy], [0.0, -(gx ** 2 + gy ** 2), gz]]) @ np.array(
        [np.cos(alpha), np.sin(alpha), 0.0])
    d = np.linalg.norm(p - target)
    u = -cfg.speed * (p - target) / d
    w = u - velocity  # docs/design.md: the relative flow is modulated against a moving cylinder
    d_k = np.hypot(x, y)  # distance to the cylinder's axis (docs/environment.md#flow-field, chosen)
    rho = cfg.rho0 * np.exp(1 - 1 / (d_k * d))
    sigma = cfg.sigma0 * np.exp(1 - 1 / (d_k * d))
    v = (w @ t) * (n @ w)
    threshold = cfg.saturation
    tau = 1.0 if v > threshold else (-1.0 if v < -threshold else v / threshold)
    if n @ w >= 0:
        return np.eye(3), rho, sigma, tau, n @ w
    m = (np.eye(3) - np.outer(n, n) / (abs(gamma) ** (1 / rho) * (n @ n))
         + tau * np.outer(t, n) / (abs(gamma) ** (1 / sigma) * np.linalg.norm(t) * np.linalg.norm(n)))
    return m, rho, sigma, tau, n @ w


@pytest.mark.parametrize("moving", [False, True])
def test_modulation_matches_the_spec_formulas_written_by_hand(moving):
    """rho_k, sigma_k and tau (all three branches) and M_k, built by hand from docs/environment.md#flow-field in the test, against
    :func:`modulation_matrices`. Targets near the cylinder make rho_k and sigma_k far from rho0 and sigma0."""
    cfg = CFG
    g = np.random.default_rng(11)
    centre = np.array([4.0, 3.0, 0.5])
    velocity = np.array([0.0, 0.1, 0.0]) if moving else np.zeros(3)
    # around the cylinder, at heights through the rim, flying past it on both sides, some nearly head-on
    angle = g.uniform(0.6 * np.pi, 1.4 * np.pi, 300)  # on the side away from the targets
    radius = g.uniform(0.53, 1.4, 300)
    p = np.column_stack((centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle),
                         g.uniform(0.2, 1.3, 300)))
    spread = np.where(g.random(300) < 0.3, g.normal(0.0, 0.01, 300), g.normal(0.0, 0.8, 300))
    target = np.column_stack((np.full(300, 4.0) + g.uniform(0.1, 3.0, 300), p[:, 1] + spread, p[:, 2]))
    alpha = g.uniform(-np.pi, np.pi, 300)
    u = ff.attractive_flow(p, target, cfg.speed)
    got = ff.modulation_matrices(p, target, u, alpha, centre[None], velocity[None], PARAMS)[0][:, 0]
    branches = {"above": 0, "band": 0, "below": 0, "away": 0}
    rho_range = []
    for i in range(300):
        m, rho, sigma, tau, n_w = _hand_modulation(p[i], target[i], alpha[i], centre, velocity, cfg)
        np.testing.assert_allclose(got[i], m, rtol=1e-9, atol=1e-12)
        if n_w >= 0:
            branches["away"] += 1
            continue
        branches["above" if tau == 1.0 else "below" if tau == -1.0 else "band"] += 1
        rho_range.append(rho / cfg.rho0)
        assert sigma / cfg.sigma0 == pytest.approx(rho / cfg.rho0)
    assert min(branches.values()) >= 3, branches
    assert min(rho_range) < 0.5 and max(rho_range) > 1.5, "rho_k must vary, on both sides of rho0"
