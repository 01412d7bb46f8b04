"""Per-drone and team rewards (SPEC §7), in pure numpy. Arrays broadcast over leading batch axes."""

from __future__ import annotations

import numpy as np

from .observations import off_diagonal


def collision_reward(obstacle_distance, pair_distance, active, drone_radius, obstacle_radius, k_collision):
    """r_c = k_c (d − s) / s summed over every obstacle and drone closer than its contact distance s.

    s = ρ_u + ρ_o for an obstacle (d: distance from the drone's centre to the cylinder's axis segment)
    and s = 2ρ_u for another active drone. Only active drones collide.

    :return: ``(r_collision (..., N) <= 0, collided (..., N) bool)``.
    """
    s_obs = drone_radius + obstacle_radius
    obs_pen = np.minimum(obstacle_distance - s_obs, 0.0) / s_obs
    s_drone = 2.0 * drone_radius
    other_active = active[..., None, :] & off_diagonal(pair_distance.shape[-1])
    drone_pen = np.minimum(pair_distance - s_drone, 0.0) * other_active / s_drone
    penalty = (obs_pen.sum(axis=-1) + drone_pen.sum(axis=-1)) * active
    return k_collision * penalty, penalty < 0.0


def distance_reward(target_distance, start_target_distance, complete_distance):
    """r_e = 0 within d_com of the target, else −d_eu / d_es. Paid by every drone, destroyed ones included."""
    return np.where(target_distance < complete_distance, 0.0, -target_distance / start_target_distance)


def team_rewards(drone_reward, attack_reward, team_one_hot, enemy_attack_weight: float):
    """Team reward: Σ of the team's drone rewards − λ Σ of the enemy's attack rewards (two teams).

    :param drone_reward: ``(..., N)`` r = r_c + r_d + r_a + r_e of each drone.
    :param attack_reward: ``(..., N)`` r_a of each drone.
    :param team_one_hot: ``(N, 2)`` with a 1 in each drone's team column (0 = red, 1 = blue).
    :return: ``(..., 2)``.
    """
    own = drone_reward @ team_one_hot
    attack = attack_reward @ team_one_hot
    return own - enemy_attack_weight * attack[..., ::-1]
