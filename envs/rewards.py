"""Per-drone and team rewards (docs/environment.md#rewards), in pure numpy. Arrays broadcast over leading batch axes."""

from __future__ import annotations

import numpy as np


def collision_reward(entity_distance, contact, colliders, active, k_collision):
    """r_c = k_c (d − s) / s summed over every obstacle and drone closer than its contact distance s.

    s = 2ρ_u for another active drone (d: distance between the centres) and s = ρ_u + ρ_o for a cylinder,
    where d = g + ρ_o with g the distance from the drone's centre to the solid cylinder (docs/environment.md#rewards; see
    :func:`envs.observations.entity_geometry`). Only active drones collide.

    :param entity_distance: ``(..., N, N + K)`` d from each drone to every drone, then every cylinder.
    :param contact: ``(N + K,)`` contact distance s of each entity.
    :param colliders: ``(..., N, N + K)`` true where drone j can hit entity e (another active drone, any cylinder).
    :param active: ``(..., N)``.
    :return: ``(r_collision (..., N) <= 0, collided (..., N) bool)``.
    """
    overlap = np.minimum(entity_distance - contact, 0.0) / contact * colliders
    penalty = np.add.reduce(overlap, axis=-1) * active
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
    if drone_reward.ndim > 1:
        # one (1, N) @ (N, 2) product per arena: the same BLAS call, so the same sums, as one arena alone (a
        # single (B, N) @ (N, 2) product adds in another order and differs in the last bit)
        own = (drone_reward[..., None, :] @ team_one_hot)[..., 0, :]
        attack = (attack_reward[..., None, :] @ team_one_hot)[..., 0, :]
    else:
        own = drone_reward @ team_one_hot
        attack = attack_reward @ team_one_hot
    return own - enemy_attack_weight * attack[..., ::-1]
