"""Action mapping and kinematic constraints (SPEC §4 and §2), in pure numpy.

Arrays broadcast over leading batch axes: positions ``(..., N, 3)``, per-drone scalars ``(..., N)``.
"""

from __future__ import annotations

from dataclasses import dataclass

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
                      flow_params: FlowParams, kin: KinematicParams):
    """Map actions to the constrained flight direction of each drone (SPEC §4).

    ``actions`` are in the world frame, each in [-1, 1]: a0 picks the tangent angle alpha = pi * a0,
    a1 offsets the yaw of ū by max_yaw_step * a1, a2 offsets its pitch by max_pitch * a2. The new heading
    may differ from the previous one by at most max_yaw_step, and |pitch| <= max_pitch.

    :return: ``(direction (..., N, 3) unit vectors, heading (..., N), pitch (..., N))``.
    """
    flow = attractive_flow(positions, targets, kin.speed)
    alpha = np.pi * actions[..., 0]
    disturbed = ifds_velocity(positions, targets, flow, alpha, centres, obstacle_velocities, flow_params)
    flow_heading = np.arctan2(disturbed[..., 1], disturbed[..., 0])
    flow_pitch = np.arctan2(disturbed[..., 2], np.hypot(disturbed[..., 0], disturbed[..., 1]))
    wanted_heading = flow_heading + kin.max_yaw_step * actions[..., 1]
    turn = np.clip(wrap_angle(wanted_heading - headings), -kin.max_yaw_step, kin.max_yaw_step)
    heading = wrap_angle(headings + turn)
    pitch = np.clip(flow_pitch + kin.max_pitch * actions[..., 2], -kin.max_pitch, kin.max_pitch)
    cos_p = np.cos(pitch)
    direction = np.stack((cos_p * np.cos(heading), cos_p * np.sin(heading), np.sin(pitch)), axis=-1)
    return direction, heading, pitch


def constrained_move(positions, direction, path_length, active, kin: KinematicParams):
    """Fly one step of length C * dt along ``direction``, then apply the arena, height and L_max limits.

    A segment is C * dt long unless the arena walls, the height band or the remaining path length cut it
    (SPEC §2). Inactive drones do not move.

    :return: ``(new_positions, segment_length (..., N), boundary_hit (..., N) bool)``.
    """
    proposed = positions + (kin.speed * kin.dt) * direction
    low = np.array([0.0, 0.0, kin.z_min])
    high = np.array([kin.arena_x, kin.arena_y, kin.z_max])
    clipped = np.clip(proposed, low, high)
    boundary_hit = np.any(clipped != proposed, axis=-1)
    step = clipped - positions
    length = norm(step)
    remaining = np.maximum(kin.max_path_length - path_length, 0.0)
    scale = np.where(length > remaining, remaining / np.maximum(length, _TINY), 1.0)
    step = step * scale[..., None]
    step = np.where(active[..., None], step, 0.0)
    length = np.where(active, length * scale, 0.0)
    boundary_hit = boundary_hit & active
    return positions + step, length, boundary_hit
