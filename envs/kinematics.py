"""Action mapping and kinematic constraints (SPEC §4 and §2), in pure numpy.

Arrays broadcast over leading batch axes: positions ``(..., N, 3)``, per-drone scalars ``(..., N)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._linalg import dot, norm

from .flow_field import FlowParams, attractive_flow, ifds_velocity

_TINY = 1e-12


@dataclass(frozen=True)
class KinematicParams:
    """Constraint constants of SPEC §2, in radians and metres."""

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
    """Map actions to the constrained flight direction of each drone (SPEC §4).

    ``actions`` are in each drone's own frame, each in [-1, 1]: a0 picks the tangent angle alpha = pi * a0,
    a1 offsets the yaw of ū by max_yaw_step * a1, a2 offsets its pitch by max_pitch * a2. With
    ``x_sign = -1`` (blue) the action is read in the x-mirrored frame: cos(alpha) and the yaw offset change
    sign. The new heading may differ from the previous one by at most max_yaw_step; |pitch| <= max_pitch.

    :return: ``(direction (..., N, 3) unit vectors, heading (..., N), pitch (..., N),
        flow_ratio (..., N) = ||ū|| / C)``.
    """
    flow, target_distance = attractive_flow(positions, targets, kin.speed, return_distance=True)
    disturbed = ifds_velocity(positions, targets, flow, np.pi * actions[..., 0], centres, obstacle_velocities,
                              flow_params, cos_sign=x_sign, target_distance=target_distance)
    horizontal = np.hypot(disturbed[..., 0], disturbed[..., 1])
    flow_heading = np.arctan2(disturbed[..., 1], disturbed[..., 0])
    flow_pitch = np.arctan2(disturbed[..., 2], horizontal)
    wanted_heading = flow_heading + (x_sign * kin.max_yaw_step) * actions[..., 1]
    turn = _clip(wrap_angle(wanted_heading - headings), -kin.max_yaw_step, kin.max_yaw_step)
    heading = wrap_angle(headings + turn)
    pitch = _clip(flow_pitch + kin.max_pitch * actions[..., 2], -kin.max_pitch, kin.max_pitch)
    cos_p = np.cos(pitch)
    direction = np.empty(heading.shape + (3,))
    direction[..., 0] = cos_p * np.cos(heading)
    direction[..., 1] = cos_p * np.sin(heading)
    direction[..., 2] = np.sin(pitch)
    flow_ratio = np.sqrt(horizontal * horizontal + disturbed[..., 2] * disturbed[..., 2]) / kin.speed
    return direction, heading, pitch, flow_ratio


def stall_factor(flow_ratio, stall_ratio: float):
    """Speed factor min(1, (||ū|| / C) / stall_ratio): 1 in normal flight, falling to 0 where the flow field
    itself vanishes (its head-on saddle point, SPEC §3), so a drone stalls there instead of flying in."""
    if stall_ratio <= 0.0:
        return np.ones_like(flow_ratio)
    return np.minimum(flow_ratio / stall_ratio, 1.0)


def constrained_move(positions, direction, path_length, active, kin: KinematicParams, speed_factor=1.0):
    """Fly one step of length C * dt * speed_factor along ``direction``, then apply the arena, height and
    L_max limits.

    A segment is C * dt long unless a flow-field stall (``speed_factor`` < 1), the arena walls, the height
    band or the remaining path length cut it (SPEC §2). Inactive drones do not move.

    :return: ``(new_positions, segment_length (..., N), boundary_hit (..., N) bool)``.
    """
    proposed = positions + ((kin.speed * kin.dt) * speed_factor)[..., None] * direction
    clipped = _clip(proposed, kin.low, kin.high)
    boundary_hit = (clipped != proposed).any(axis=-1)
    step = clipped - positions
    length = norm(step)
    remaining = np.maximum(kin.max_path_length - path_length, 0.0)
    scale = np.where(length > remaining, remaining / np.maximum(length, _TINY), 1.0)
    step = step * scale[..., None]
    step = step * active[..., None]  # finite values: multiplying by the mask zeroes inactive drones
    length = length * scale * active
    boundary_hit = boundary_hit & active
    return positions + step, length, boundary_hit
