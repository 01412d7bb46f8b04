"""Action mapping and kinematic constraints (docs/environment.md#action-and-constraints), in pure numpy.

Arrays broadcast over leading batch axes: positions ``(..., N, 3)``, per-drone scalars ``(..., N)``. The
public functions are view-only wrappers over component-first kernels (suffix ``_cf``, vectors ``(3, ..., N)``,
see :mod:`envs._linalg`) that the world's step calls directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._linalg import cnorm, components, vectors

from .flow_field import FlowParams, attractive_flow_cf, disturbed_flow

_TINY = 1e-12


@dataclass(frozen=True)
class KinematicParams:
    """Constraint constants of docs/environment.md#scenario-defaults, in radians and metres."""

    speed: float
    dt: float
    max_yaw_step: float
    max_pitch: float
    z_min: float
    z_max: float
    arena_x: float
    arena_y: float
    max_path_length: float

    @classmethod
    def from_config(cls, config) -> "KinematicParams":
        return cls(
            speed=config.speed,
            dt=config.dt,
            max_yaw_step=np.deg2rad(config.max_yaw_step_deg),
            max_pitch=np.deg2rad(config.max_pitch_deg),
            z_min=config.z_min,
            z_max=config.z_max,
            arena_x=config.arena_x,
            arena_y=config.arena_y,
            max_path_length=config.max_path_length,
        )

    @cached_property
    def low(self) -> np.ndarray:
        """Lower corner (0, 0, z_min) of the flyable box."""
        return np.array([0.0, 0.0, self.z_min])

    @cached_property
    def high(self) -> np.ndarray:
        """Upper corner (arena_x, arena_y, z_max) of the flyable box."""
        return np.array([self.arena_x, self.arena_y, self.z_max])

    def box_columns(self, ndim: int) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` shaped ``(3, 1, ...)`` to broadcast against component-first arrays of ``ndim`` axes."""
        shape = (3,) + (1,) * (ndim - 1)
        return self.low.reshape(shape), self.high.reshape(shape)


def _clip(x, low, high):
    """np.clip without its Python-level overhead (two ufunc calls)."""
    return np.minimum(np.maximum(x, low), high)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def mirror_actions(actions: np.ndarray) -> np.ndarray:
    """The action that does in the x-mirrored world what ``actions`` does in this one.

    Under x -> arena_x - x the tangent angle alpha maps to pi - alpha and the yaw offset changes sign;
    the pitch offset is unchanged. Blue drones read their actions in this mirrored (egocentric) frame,
    so the same action means the same manoeuvre for either team.
    """
    actions = np.asarray(actions, dtype=np.float64)
    out = actions.copy()
    a0 = actions[..., 0]
    out[..., 0] = np.where(a0 > 0.0, 1.0 - a0, -1.0 - a0)
    out[..., 1] = -actions[..., 1]
    return out


def flight_directions(positions, targets, headings, actions, centres, obstacle_velocities,
                      flow_params: FlowParams, kin: KinematicParams, x_sign=1.0):
    """Map actions to the constrained flight direction of each drone (docs/environment.md#action-and-constraints).

    ``actions`` are in each drone's own frame, each in [-1, 1]: a0 picks the tangent angle alpha = pi * a0,
    a1 offsets the yaw of ū by max_yaw_step * a1, a2 offsets its pitch by max_pitch * a2. With
    ``x_sign = -1`` (blue) the action is read in the x-mirrored frame: cos(alpha) and the yaw offset change
    sign. The new heading may differ from the previous one by at most max_yaw_step; |pitch| <= max_pitch.

    :return: ``(direction (..., N, 3) unit vectors, heading (..., N), pitch (..., N),
        flow_ratio (..., N) = ||ū|| / C)``.
    """
    direction, heading, pitch, flow_ratio = flight_directions_cf(
        components(positions), components(targets), headings, components(actions), components(centres),
        components(obstacle_velocities), flow_params, kin, x_sign)
    return vectors(direction), heading, pitch, flow_ratio


def flight_directions_cf(positions, targets, headings, actions, centres, obstacle_velocities,
                         flow_params: FlowParams, kin: KinematicParams, x_sign=1.0, target_distance=None):
    """Component-first kernel of :func:`flight_directions`: positions, targets, actions ``(3, ..., N)``,
    centres and velocities ``(3, ..., K)``; returns the direction as ``(3, ..., N)``. ``target_distance``
    (||P - P_d||, ``(..., N)``) may be passed if known."""
    flow, target_distance = attractive_flow_cf(positions, targets, kin.speed, target_distance)
    alpha = np.pi * actions[0]
    disturbed = disturbed_flow(positions, flow, np.cos(alpha) * x_sign, np.sin(alpha), centres,
                               obstacle_velocities, target_distance, flow_params)
    ux, uy, uz = disturbed
    horizontal_sq = ux * ux + uy * uy
    horizontal = np.sqrt(horizontal_sq)
    flow_heading = np.arctan2(uy, ux)
    flow_pitch = np.arctan2(uz, horizontal)
    wanted_heading = flow_heading + (x_sign * kin.max_yaw_step) * actions[1]
    turn = _clip(wrap_angle(wanted_heading - headings), -kin.max_yaw_step, kin.max_yaw_step)
    heading = wrap_angle(headings + turn)
    pitch = _clip(flow_pitch + kin.max_pitch * actions[2], -kin.max_pitch, kin.max_pitch)
    cos_p = np.cos(pitch)
    direction = np.empty((3,) + heading.shape)
    np.multiply(cos_p, np.cos(heading), out=direction[0])
    np.multiply(cos_p, np.sin(heading), out=direction[1])
    np.sin(pitch, out=direction[2])
    flow_ratio = np.sqrt(horizontal_sq + uz * uz) / kin.speed
    return direction, heading, pitch, flow_ratio


def stall_factor(flow_ratio, stall_ratio: float):
    """Speed factor min(1, (||ū|| / C) / stall_ratio): 1 in normal flight, falling to 0 where the flow field
    itself vanishes (its head-on saddle point, docs/environment.md#flow-field), so a drone stalls there instead of flying in."""
    if stall_ratio <= 0.0:
        return np.ones_like(flow_ratio)
    return np.minimum(flow_ratio / stall_ratio, 1.0)


def constrained_move(positions, direction, path_length, active, kin: KinematicParams, speed_factor=1.0):
    """Fly one step of length C * dt * speed_factor along ``direction``, then apply the arena, height and
    L_max limits.

    A segment is C * dt long unless a flow-field stall (``speed_factor`` < 1), the arena walls, the height
    band or the remaining path length cut it (docs/environment.md#scenario-defaults). Inactive drones do not move.

    :return: ``(new_positions, segment_length (..., N), boundary_hit (..., N) bool)``.
    """
    new_positions, length, boundary_hit = constrained_move_cf(
        components(positions), components(direction), path_length, active, kin, speed_factor)
    return vectors(new_positions), length, boundary_hit


def constrained_move_cf(positions, direction, path_length, active, kin: KinematicParams, speed_factor=1.0):
    """Component-first kernel of :func:`constrained_move`: positions and direction ``(3, ..., N)``."""
    low, high = kin.box_columns(positions.ndim)
    proposed = positions + direction * ((kin.speed * kin.dt) * speed_factor)
    clipped = _clip(proposed, low, high)
    outside = clipped != proposed
    boundary_hit = outside[0] | outside[1] | outside[2]
    step = clipped - positions
    length = cnorm(step)
    remaining = np.maximum(kin.max_path_length - path_length, 0.0)
    # 1 where the segment fits, else the fraction of it that does; 0 for inactive drones (finite values, so a
    # multiply by the mask zeroes them)
    scale = np.minimum(remaining / np.maximum(length, _TINY), 1.0) * active
    return positions + step * scale, length * scale, boundary_hit & active
