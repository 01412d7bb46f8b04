"""Detection, attacks and hit points (docs/environment.md#engagement), in pure numpy.

Matrices are indexed ``[..., attacker j, target i]``. All attacks of a step are resolved at once from the
same post-motion state, so the result does not depend on drone order.
"""

from __future__ import annotations

import numpy as np

from ._linalg import cdot


def detection_matrix(pair_delta, pair_distance, facing, active, enemy_mask, detect_radius, cos_half_angle):
    """D[j, i]: active drone j detects active enemy i (distance <= R_u, angle to j's facing <= chi/2).

    :param pair_delta: ``(3, ..., N, N)`` component-first, ``pair_delta[:, j, i] = p_i - p_j``.
    :param pair_distance: ``(..., N, N)`` norms of ``pair_delta``.
    :param facing: ``(3, ..., N)`` component-first unit flight directions.
    :param active: ``(..., N)`` alive and not done.
    :param enemy_mask: ``(N, N)`` true where j and i are on different teams.
    """
    candidates = (pair_distance <= detect_radius) & enemy_mask
    if not np.count_nonzero(candidates):  # no enemy within R_u (most steps): nothing to look at
        return candidates
    along = cdot(facing[..., :, None], pair_delta)  # facing_j · (p_i - p_j)
    in_cone = along >= cos_half_angle * pair_distance
    both_active = active[..., :, None] & active[..., None, :]
    return candidates & in_cone & both_active


def resolve_hits(detections, uniforms, p_hit):
    """Each detection is an attack that hits with probability p_hit; ``uniforms`` are U[0, 1) draws, same shape."""
    return detections & (uniforms < p_hit)


def apply_hits(blood, alive, hits):
    """Remove one hit point per hit taken; drones at zero are destroyed.

    :return: ``(new_blood, new_alive, hits_taken (..., N))``.
    """
    hits_taken = hits.sum(axis=-2)
    new_blood = np.maximum(blood - hits_taken, 0)
    new_alive = alive & (new_blood > 0)
    return new_blood, new_alive, hits_taken
