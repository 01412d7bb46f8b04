"""Local observations and the global state (SPEC §6), in pure numpy.

Local observations are egocentric: blue drones see the world mirrored in x (x -> arena_x - x), so a red
and a blue drone in mirrored situations get identical observations, and one policy can fly either team.
Every x component of a vector entry is multiplied by the drone's ``x_sign`` (+1 red, -1 blue).

``extended`` layout (31 numbers, index: content):

====== ===================================================================================
0-2    p_target - p_u (vector to own target)
3-5    v_nb, velocity of the nearest neighbour (drone or obstacle, smallest surface gap)
6-8    (p_nb - p_u) (d_nb - s) / d_nb, the gap vector to that neighbour (s = 2 rho_u or rho_o + rho_u)
9-11   own velocity
12-14  nearest live enemy: relative position
15-17  nearest live enemy: relative velocity
18-20  nearest live teammate: relative position
21-23  nearest obstacle: vector to the closest point of its axis
24-26  nearest obstacle: velocity
27     own blood fraction
28     steps-left fraction
29     alive flag
30     done flag
====== ===================================================================================

``paper`` mode is entries 0-8. Missing entities (no enemy left, no obstacles) give zeros. A destroyed or
done drone's observation is zeros except entries 27, 29, 30 (paper mode: all zeros).

Global state (critic only), from one team's point of view (own team first, mirrored for blue): per drone
position (3), velocity (3), blood fraction, alive, done — 9 numbers each — then per obstacle its centre (3)
and velocity (3).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ._linalg import vectors

PAPER_OBS_DIM = 9
EXTENDED_OBS_DIM = 31
DRONE_STATE_DIM = 9
OBSTACLE_STATE_DIM = 6
# columns of the extended observation that hold an x component (mirrored for blue)
_X_COLUMNS = (0, 3, 6, 9, 12, 15, 18, 21, 24)


def obs_dim(obs_mode: str) -> int:
    """Length of one drone's local observation."""
    return PAPER_OBS_DIM if obs_mode == "paper" else EXTENDED_OBS_DIM


def state_dim(n_agents: int, n_obstacles: int) -> int:
    """Length of the global state."""
    return n_agents * DRONE_STATE_DIM + n_obstacles * OBSTACLE_STATE_DIM


def observation_bound(config) -> float:
    """A bound B with |entry| <= B for every local-observation and state entry (for finite Box spaces)."""
    diagonal = float(np.sqrt(config.arena_x ** 2 + config.arena_y ** 2 + config.z_max ** 2))
    return diagonal + 2.0 * config.speed + 2.0 * config.obstacle_max_speed + 1.0


def x_sign_mask(x_sign: np.ndarray, obs_mode: str) -> np.ndarray:
    """``(obs_dim, N)`` multipliers (component-first, like the kernel's output) that mirror each drone's x
    components into its own frame."""
    dim = obs_dim(obs_mode)
    mask = np.ones((dim, x_sign.shape[0]))
    for col in _X_COLUMNS:
        if col < dim:
            mask[col] = x_sign
    return mask


@lru_cache(maxsize=None)
def off_diagonal(n: int) -> np.ndarray:
    """Read-only (n, n) mask, True off the diagonal (pairs of different drones)."""
    mask = ~np.eye(n, dtype=bool)
    mask.flags.writeable = False
    return mask


NEIGHBOUR_KINDS = ("drone", "enemy", "teammate")
"""The three nearest-drone searches of a local observation, in the order of :func:`neighbour_masks`."""


def neighbour_masks(team_index: np.ndarray) -> np.ndarray:
    """``(3, N, N)`` read-only masks ``[kind, j, i]``: drone i is a candidate of kind ``NEIGHBOUR_KINDS[kind]``
    for drone j (any other drone, an enemy, a teammate)."""
    same_team = team_index[:, None] == team_index[None, :]
    others = off_diagonal(team_index.shape[0])
    masks = np.stack((others, ~same_team, same_team & others))
    masks.flags.writeable = False
    return masks


def local_observations(*, positions, velocities, targets, blood_fraction, alive, done, steps_left_fraction,
                       pair_delta, pair_distance, obstacle_delta, obstacle_distance, obstacle_velocities,
                       neighbour_masks, drone_radius, obstacle_radius, sign_mask, obs_mode):
    """Every drone's local observation, ``(..., N, obs_dim)`` float64 (see the module docstring).

    Vectors are component-first (:mod:`envs._linalg`): ``positions``, ``velocities``, ``targets`` ``(3, ..., N)``,
    ``obstacle_velocities`` ``(3, ..., K)``. :param pair_delta: ``(3, ..., N, N)``, ``[:, j, i] = p_i - p_j``;
    :param obstacle_delta: ``(3, ..., N, K)`` vector from each drone to the closest point of each cylinder's
    axis, ``obstacle_distance`` ``(..., N, K)`` its norm; :param neighbour_masks: from
    :func:`neighbour_masks`; :param sign_mask: from :func:`x_sign_mask`.
    The result is a view of a component-first ``(obs_dim, ..., N)`` array.
    """
    n = positions.shape[-1]
    k = obstacle_distance.shape[-1]
    batch = pair_distance.ndim - 2
    active = alive & ~done
    out = np.zeros((obs_dim(obs_mode),) + positions.shape[1:])

    # the nearest active drone of each kind, all three searches at once: index, existence, distance, delta
    # and velocity are (kind, ..., N), vectors (3, kind, ..., N)
    masks = neighbour_masks.reshape((3,) + (1,) * batch + (n, n)) if batch else neighbour_masks
    valid = masks & active[..., None, :]
    nearest = np.where(valid, pair_distance, np.inf).argmin(axis=-1)
    exists = valid.any(axis=-1)
    if batch:
        distance = np.take_along_axis(pair_distance[None], nearest[..., None], axis=-1)[..., 0]
        delta = np.take_along_axis(pair_delta[:, None], nearest[None, ..., None], axis=-1)[..., 0]
        velocity = np.take_along_axis(velocities[:, None], nearest[None], axis=-1)
    else:  # one arena: plain fancy indexing is several times faster
        rows = np.arange(n)
        distance = pair_distance[rows, nearest]
        delta = pair_delta[:, rows, nearest]
        velocity = velocities[:, nearest]

    # nearest neighbour: the drone or cylinder with the smallest surface gap d - s
    drone_gap = distance[0] - 2.0 * drone_radius
    if k:
        nearest_obstacle = np.argmin(obstacle_distance, axis=-1)
        if batch:
            obstacle_dist = np.take_along_axis(obstacle_distance, nearest_obstacle[..., None], axis=-1)[..., 0]
            obstacle_vec = np.take_along_axis(obstacle_delta, nearest_obstacle[None, ..., None], axis=-1)[..., 0]
            obstacle_vel = np.take_along_axis(obstacle_velocities, nearest_obstacle[None], axis=-1)
        else:
            obstacle_dist = obstacle_distance[rows, nearest_obstacle]
            obstacle_vec = obstacle_delta[:, rows, nearest_obstacle]
            obstacle_vel = obstacle_velocities[:, nearest_obstacle]
        obstacle_gap = obstacle_dist - (drone_radius + obstacle_radius)
        use_drone = exists[0] & (drone_gap <= obstacle_gap)
        nb_delta = np.where(use_drone, delta[:, 0], obstacle_vec)
        nb_velocity = np.where(use_drone, velocity[:, 0], obstacle_vel)
        nb_distance = np.where(use_drone, distance[0], obstacle_dist)
        nb_gap = np.where(use_drone, drone_gap, obstacle_gap)
    else:
        nb_delta, nb_velocity, nb_distance, nb_gap = delta[:, 0], velocity[:, 0], distance[0], drone_gap
    out[0:3] = targets - positions
    gap_vector = nb_delta * (nb_gap / np.maximum(nb_distance, 1e-12))
    if k:  # a cylinder is always there
        out[3:6] = nb_velocity
        out[6:9] = gap_vector
    else:  # the gathered rows are finite, so a multiply by the mask gives the zeros of a missing neighbour
        out[3:6] = nb_velocity * exists[0]
        out[6:9] = gap_vector * exists[0]
    if obs_mode == "paper":
        out *= sign_mask
        out *= active
        return vectors(out)

    out[9:12] = velocities
    # missing entities give zeros: the gathered rows are finite, so a multiply by the mask does it
    out[12:15] = delta[:, 1] * exists[1]
    out[15:18] = (velocity[:, 1] - velocities) * exists[1]
    out[18:21] = delta[:, 2] * exists[2]
    if k:
        out[21:24] = obstacle_vec
        out[24:27] = obstacle_vel
    out *= sign_mask
    out[28] = steps_left_fraction
    out[29] = alive
    out[30] = done
    out[:29] *= active  # inactive: zeros plus blood fraction and the two flags
    out[27] = blood_fraction
    return vectors(out)


def drone_state_features(positions, velocities, blood_fraction, alive, done):
    """``(..., N, 9)`` per-drone state rows in the world frame, from component-first ``(3, ..., N)``
    positions and velocities."""
    return vectors(np.concatenate((positions, velocities, blood_fraction[None], alive[None], done[None]), axis=0))


def global_state(drone_rows, obstacle_centres, obstacle_velocities, order, mirror, arena_x):
    """The flat global state from one team's view.

    :param drone_rows: ``(..., N, 9)`` from :func:`drone_state_features`.
    :param obstacle_centres: ``(3, ..., K)`` component-first, like ``obstacle_velocities``.
    :param order: drone indices, own team first.
    :param mirror: mirror x (blue's view).
    """
    rows = drone_rows[..., order, :]
    obstacles = vectors(np.concatenate((obstacle_centres, obstacle_velocities), axis=0))
    if mirror:
        rows = rows.copy()
        rows[..., 0] = arena_x - rows[..., 0]
        rows[..., 3] = -rows[..., 3]
        obstacles = obstacles.copy()
        obstacles[..., 0] = arena_x - obstacles[..., 0]
        obstacles[..., 3] = -obstacles[..., 3]
    lead = rows.shape[:-2]
    return np.concatenate((rows.reshape(lead + (-1,)), obstacles.reshape(lead + (-1,))), axis=-1)
