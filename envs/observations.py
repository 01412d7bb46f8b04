"""Local observations and the global state (docs/environment.md#observations), in pure numpy.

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
21-23  nearest obstacle: vector toward the nearest point of the solid cylinder, of length d = g + rho_o
       (beside the cylinder: the vector to its axis; see :func:`entity_geometry`)
24-26  nearest obstacle: velocity
27     own blood fraction
28     steps-left fraction
29     alive flag
30     done flag
====== ===================================================================================

``paper`` layout (11 numbers): entries 0-8 as above (the paper's 9 numbers, docs/environment.md#observations), then 9 the alive
flag and 10 the done flag. The flags are ours: docs/environment.md#observations gives a dead or done drone's observation as "zeros
plus its flags", and the paper's 9 numbers alone cannot tell a finished drone from one at rest.

Missing entities (no enemy left, no obstacles) give zeros. A destroyed or done drone's observation is zeros
except its flags (and, in ``extended`` mode, its blood fraction, entry 27).

Global state (critic only), from one team's point of view (own team first, mirrored for blue): per drone
position (3), velocity (3), blood fraction, alive, done — 9 numbers each — then per obstacle its centre (3)
and velocity (3).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ._linalg import cnorm, vectors

PAPER_CORE_DIM = 9
"""The paper's own numbers (docs/environment.md#observations), entries 0-8 of either layout."""
PAPER_ALIVE, PAPER_DONE = PAPER_CORE_DIM, PAPER_CORE_DIM + 1
"""Columns of the flags in the ``paper`` layout."""
PAPER_OBS_DIM = PAPER_CORE_DIM + 2
EXTENDED_BLOOD, EXTENDED_STEPS_LEFT, EXTENDED_ALIVE, EXTENDED_DONE = 27, 28, 29, 30
"""Columns of the scalars in the ``extended`` layout."""
EXTENDED_OBS_DIM = 31
DRONE_STATE_DIM = 9
OBSTACLE_STATE_DIM = 6
# columns that hold an x component (mirrored for blue)
_X_COLUMNS = {"paper": (0, 3, 6), "extended": (0, 3, 6, 9, 12, 15, 18, 21, 24)}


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
    mask = np.ones((obs_dim(obs_mode), x_sign.shape[0]))
    for col in _X_COLUMNS[obs_mode]:
        mask[col] = x_sign
    return mask


@lru_cache(maxsize=None)
def off_diagonal(n: int) -> np.ndarray:
    """Read-only (n, n) mask, True off the diagonal (pairs of different drones)."""
    mask = ~np.eye(n, dtype=bool)
    mask.flags.writeable = False
    return mask


SEARCH_KINDS = ("neighbour", "enemy", "teammate", "cylinder")
"""The nearest-entity searches of a local observation, in the order of :func:`search_masks`. Entities are
the N drones, then the K cylinders; a neighbour is any other drone or any cylinder."""


@lru_cache(maxsize=None)
def _row_starts(rows: int, width: int) -> np.ndarray:
    """Read-only ``(rows,)`` flat offsets of the rows of a C-contiguous ``(rows, width)`` array."""
    starts = np.arange(rows) * width
    starts.flags.writeable = False
    return starts


def search_masks(team_index: np.ndarray, n_obstacles: int) -> np.ndarray:
    """``(4, N, N + K)`` read-only masks ``[kind, j, e]``: entity e is a candidate of kind ``SEARCH_KINDS[kind]``
    for drone j. Whether a drone is still flying is applied per step (:func:`live_entities`)."""
    n = team_index.shape[0]
    same_team = team_index[:, None] == team_index[None, :]
    others = off_diagonal(n)
    masks = np.zeros((len(SEARCH_KINDS), n, n + n_obstacles), dtype=bool)
    masks[:3, :, :n] = (others, ~same_team, same_team & others)  # drones: neighbour, enemy, teammate
    masks[0, :, n:] = True  # cylinders: neighbour and cylinder
    masks[3, :, n:] = True
    masks.flags.writeable = False
    return masks


def contact_distances(n_agents: int, n_obstacles: int, drone_radius: float, obstacle_radius: float) -> np.ndarray:
    """``(N + K,)`` contact distance s of each entity: 2 rho_u for a drone, rho_u + rho_o for a cylinder."""
    return np.concatenate((np.full(n_agents, 2.0 * drone_radius), np.full(n_obstacles, drone_radius + obstacle_radius)))


_TINY = 1e-12


def entity_geometry(positions: np.ndarray, centres: np.ndarray, obstacle_radius: float,
                    obstacle_height: float) -> tuple[np.ndarray, np.ndarray]:
    """Vectors and distances from every drone to every entity (the drones, then the cylinders).

    A drone entity is its centre. For cylinder k let g be the distance from the drone's centre to the
    nearest point q of the *solid* cylinder (radius rho_o, z in [0, H]): the radial gap beside it, the height
    above the lid over it, the hypotenuse of both at the rim, 0 inside. docs/environment.md#rewards measures contact with
    d = g + rho_o against rho_u + rho_o, so the cylinder's distance is d and its vector points from the drone
    toward q with length d (to the point rho_o beyond q). Beside the cylinder (q at the drone's height) that
    is the vector to the axis; over the lid it points straight down. With this d the paper's gap
    (p_nb - p_u)(d_nb - s) / d_nb of docs/environment.md#observations (s = rho_o + rho_u) is the drone's clearance g - rho_u.
    Inside the solid cylinder (g = 0) the vector is zero and d = rho_o.

    :param positions: ``(3, ..., N)`` component-first drone centres.
    :param centres: ``(3, ..., K)`` component-first cylinder centres (the world's centres, z0 = H / 2; only
        x and y are read: every cylinder stands on z = 0).
    :param obstacle_radius: rho_o, m.
    :param obstacle_height: H, m.
    :return: ``(delta (3, ..., N, N + K), distance (..., N, N + K))``, ``delta[:, j, e]`` from drone j.
    """
    n = positions.shape[-1]
    delta = np.concatenate((positions, centres), axis=-1)[..., None, :] - positions[..., :, None]
    squares = delta * delta  # one call for all three components
    horizontal_sq = squares[0] + squares[1]
    distance = np.sqrt(horizontal_sq + squares[2])  # the drones' part; the cylinders' is replaced below
    if centres.shape[-1]:
        axis_distance = np.sqrt(horizontal_sq[..., n:])
        radial_gap = np.maximum(axis_distance - obstacle_radius, 0.0)
        z = positions[2][..., :, None]
        vertical_gap = np.minimum(np.maximum(z, 0.0), obstacle_height) - z  # to the nearest z in [0, H]
        gap = np.hypot(radial_gap, vertical_gap)  # g
        cylinder_distance = gap + obstacle_radius  # d = g + rho_o (docs/environment.md#rewards)
        distance[..., n:] = cylinder_distance
        stretch = cylinder_distance / np.maximum(gap, _TINY)  # |q - p| = g -> d; q = p inside, so 0 there
        delta[:2, ..., n:] *= radial_gap / np.maximum(axis_distance, _TINY) * stretch
        delta[2, ..., n:] = vertical_gap * stretch
    return delta, distance


def live_entities(active: np.ndarray, n_obstacles: int) -> np.ndarray:
    """``(..., N + K)``: the active drones, then every cylinder (always there)."""
    return np.concatenate((active, _all_present(active.shape[:-1] + (n_obstacles,))), axis=-1)


@lru_cache(maxsize=None)
def _all_present(shape: tuple[int, ...]) -> np.ndarray:
    present = np.ones(shape, dtype=bool)
    present.flags.writeable = False
    return present


def local_observations(*, positions, velocities, targets, blood_fraction, alive, done, steps_left_fraction,
                       entity_delta, entity_distance, obstacle_velocities, search_masks, contact, sign_mask,
                       obs_mode):
    """Every drone's local observation, ``(..., N, obs_dim)`` float64 (see the module docstring).

    Vectors are component-first (:mod:`envs._linalg`): ``positions``, ``velocities``, ``targets`` ``(3, ..., N)``,
    ``obstacle_velocities`` ``(3, ..., K)``.

    :param entity_delta: ``(3, ..., N, N + K)``: from drone j to drone i's centre, then toward each cylinder
        (:func:`entity_geometry`); ``entity_distance`` ``(..., N, N + K)`` the matching distances d.
    :param search_masks: from :func:`search_masks`; :param contact: from :func:`contact_distances`;
        :param sign_mask: from :func:`x_sign_mask`.
    :return: a view of a component-first ``(obs_dim, ..., N)`` array.
    """
    n = positions.shape[-1]
    k = obstacle_velocities.shape[-1]
    batch = entity_distance.ndim - 2
    active = alive & ~done
    everyone_flies = np.count_nonzero(active) == active.size  # most steps: no mask to apply
    out = np.zeros((obs_dim(obs_mode),) + positions.shape[1:])

    # every search at once, by surface gap d - s (within drones or within cylinders the same order as d):
    # nearest, exists, gap and distance are (kind, ..., N), delta and velocity (3, kind, ..., N)
    kinds = search_masks.shape[0]
    masks = search_masks.reshape((kinds,) + (1,) * batch + search_masks.shape[1:]) if batch else search_masks
    valid = masks if everyone_flies else masks & live_entities(active, k)[..., None, :]
    gaps = np.where(valid, entity_distance - contact, np.inf)
    nearest = gaps.argmin(axis=-1)
    entity_velocities = np.concatenate((velocities, obstacle_velocities), axis=-1)
    # gathers by flat indices into the C-contiguous arrays (several times faster than take_along_axis)
    arena_shape = entity_distance.shape[:-2]
    arenas = math.prod(arena_shape)
    width = entity_distance.shape[-1]
    flat = _row_starts(arenas * n, width).reshape(arena_shape + (n,)) + nearest  # into the (..., N, N + K) pairs
    kind_starts = _row_starts(kinds, arenas * n * width).reshape((kinds,) + (1,) * (batch + 1))
    gap = gaps.ravel()[kind_starts + flat]
    distance = entity_distance.ravel()[flat]
    delta = np.take(entity_delta.reshape(3, -1), flat, axis=1)
    velocity = np.take(entity_velocities.reshape(3, -1),
                       _row_starts(arenas, n + k).reshape(arena_shape + (1,)) + nearest, axis=1)
    exists = gap < np.inf  # the nearest gap is inf only where no candidate exists

    out[0:3] = targets - positions
    # nearest neighbour: the gap vector (p_nb - p_u) (d_nb - s) / d_nb and its velocity; the gathered rows
    # are finite, so a multiply by the mask gives the zeros of a missing one (only without cylinders)
    if k:  # a cylinder is always there
        out[3:6] = velocity[:, 0]
        out[6:9] = delta[:, 0] * (gap[0] / np.maximum(distance[0], 1e-12))
    else:
        out[3:6] = velocity[:, 0] * exists[0]
        out[6:9] = delta[:, 0] * (np.where(exists[0], gap[0], 0.0) / np.maximum(distance[0], 1e-12))
    if obs_mode == "paper":
        out *= sign_mask
        if not everyone_flies:
            out[:PAPER_CORE_DIM] *= active  # inactive: zeros plus the two flags
        out[PAPER_ALIVE] = alive
        out[PAPER_DONE] = done
        return vectors(out)

    out[9:12] = velocities
    # missing entities give zeros, as above
    out[12:15] = delta[:, 1] * exists[1]
    out[15:18] = (velocity[:, 1] - velocities) * exists[1]
    out[18:21] = delta[:, 2] * exists[2]
    if k:
        out[21:24] = delta[:, 3]
        out[24:27] = velocity[:, 3]
    out *= sign_mask
    out[EXTENDED_STEPS_LEFT] = steps_left_fraction
    out[EXTENDED_ALIVE] = alive
    out[EXTENDED_DONE] = done
    if not everyone_flies:
        out[:EXTENDED_ALIVE] *= active  # inactive: zeros plus blood fraction and the two flags
    out[EXTENDED_BLOOD] = blood_fraction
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
