"""Interfered fluid dynamical system (IFDS): the disturbed flow field of SPEC §3, in pure numpy.

Every function broadcasts over leading batch axes: positions are ``(..., N, 3)``, obstacle centres and
velocities ``(..., K, 3)``; per-pair quantities come back as ``(..., N, K)`` or ``(..., N, K, 3[, 3])``.
Cylinders are the super-ellipsoids of SPEC §3 with a = b = R_eff, c = H / 2, z0 = H / 2, p = q = 1.

The step uses :func:`ifds_velocity`; :func:`modulation_matrices` and :func:`combined_modulation` expose the
matrices M_k and M-bar so tests can check nᵀMu = 0 on the surface and M-bar → I far away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._linalg import dot, norm

_TINY = 1e-12
_MAX_EXPONENT = 50.0  # caps exp() inside grown obstacles so the field stays finite


@dataclass(frozen=True)
class FlowParams:
    """The flow-field constants of SPEC §3, taken from :class:`envs.config.UAVConfig`."""

    radius: float
    """Grown cylinder radius R_eff = rho_o + rho_u + margin (a = b)."""
    half_height: float
    """c = H / 2; the cylinder's centre height z0 is also H / 2."""
    z_exponent: int
    """r of the z term ((z - z0) / c)^(2r)."""
    rho0: float
    """Repulsion weight scale."""
    sigma0: float
    """Tangential weight scale."""
    saturation: float
    """Threshold of the saturation function tau."""

    @classmethod
    def from_config(cls, config) -> "FlowParams":
        return cls(
            radius=config.flow_radius,
            half_height=config.obstacle_height / 2.0,
            z_exponent=config.cylinder_z_exponent,
            rho0=config.rho0,
            sigma0=config.sigma0,
            saturation=config.saturation,
        )


def attractive_flow(positions: np.ndarray, targets: np.ndarray, speed: float) -> np.ndarray:
    """Initial flow u(P) = -C (P - P_d) / ||P - P_d|| (SPEC §3); zero at the target itself."""
    delta = positions - targets
    dist = norm(delta)[..., None]
    return -speed * delta / np.maximum(dist, _TINY)


def cylinder_gamma(positions: np.ndarray, centres: np.ndarray, params: FlowParams):
    """Gamma_k(P), its gradient n = ∇Gamma and the horizontal distance to each cylinder's axis.

    :param positions: ``(..., N, 3)`` drone positions.
    :param centres: ``(..., K, 3)`` cylinder centres (x0, y0, z0 = H / 2).
    :return: ``gamma (..., N, K)``, ``grad (..., N, K, 3)``, ``axis_distance (..., N, K)``.
    """
    rel = positions[..., :, None, :] - centres[..., None, :, :]
    sx = rel[..., 0] / params.radius
    sy = rel[..., 1] / params.radius
    sz = rel[..., 2] / params.half_height
    two_r = 2 * params.z_exponent
    sz_pow = sz ** (two_r - 1)
    gamma = sx * sx + sy * sy + sz_pow * sz
    grad = np.stack(
        (2.0 * sx / params.radius, 2.0 * sy / params.radius, two_r * sz_pow / params.half_height),
        axis=-1,
    )
    axis_distance = np.hypot(rel[..., 0], rel[..., 1])
    return gamma, grad, axis_distance


def tangent_vectors(grad: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Tangent t(alpha) of SPEC §3; alpha = 0 gives the horizontal tangent t0 = (Γy, −Γx, 0).

    :param grad: ``(..., N, K, 3)`` gradients.
    :param alpha: ``(..., N)`` tangent direction angle of each drone (broadcast over obstacles).
    """
    gx, gy, gz = grad[..., 0], grad[..., 1], grad[..., 2]
    cos_a = np.cos(alpha)[..., None]
    sin_a = np.sin(alpha)[..., None]
    return np.stack(
        (
            cos_a * gy + sin_a * gx * gz,
            -cos_a * gx + sin_a * gy * gz,
            -sin_a * (gx * gx + gy * gy),
        ),
        axis=-1,
    )


def _weights(gamma, axis_distance, target_distance, scale):
    """rho_k or sigma_k = scale * exp(1 - 1 / (d_k d)), returned as 1 / weight (SPEC §3, d_k = axis distance)."""
    product = np.maximum(axis_distance * target_distance[..., None], _TINY)
    inv = np.exp(np.minimum(1.0 / product - 1.0, _MAX_EXPONENT)) / scale
    return inv


def _inverse_power(gamma, inv_weight):
    """1 / |Gamma|^(1 / weight), computed in log space so it never overflows."""
    log_gamma = np.log(np.maximum(np.abs(gamma), _TINY))
    return np.exp(np.clip(-log_gamma * inv_weight, -_MAX_EXPONENT, _MAX_EXPONENT))


def _saturation(value, threshold):
    """tau of SPEC §3: sign(V) outside [-threshold, threshold], V / threshold inside."""
    return np.clip(value / threshold, -1.0, 1.0)


def modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params):
    """Everything M_k needs, per drone and obstacle.

    ``flow`` is the initial flow u; against moving obstacles the relative flow w_k = u − v_k is modulated
    (pass zero velocities for the static field).

    :return: dict with ``gamma``, ``normal``, ``tangent``, ``relative_flow``, ``normal_coef``
        (1 / (|Γ|^(1/ρ) nᵀn), zero where the flow already leaves the obstacle), ``tangent_coef``
        (τ / (|Γ|^(1/σ) ‖t‖ ‖n‖), zero likewise).
    """
    gamma, normal, axis_distance = cylinder_gamma(positions, centres, params)
    tangent = tangent_vectors(normal, alpha)
    target_distance = norm(positions - targets)
    relative_flow = flow[..., :, None, :] - obstacle_velocities[..., None, :, :]
    n_dot_w = dot(normal, relative_flow)
    t_dot_w = dot(tangent, relative_flow)
    n_sq = dot(normal, normal)
    n_norm = np.sqrt(n_sq)
    t_norm = norm(tangent)
    approaching = n_dot_w < 0.0  # M_k = I when nᵀw >= 0 (moving away from obstacle k)
    tau = _saturation(t_dot_w * n_dot_w, params.saturation)
    inv_rho = _weights(gamma, axis_distance, target_distance, params.rho0)
    inv_sigma = _weights(gamma, axis_distance, target_distance, params.sigma0)
    normal_coef = np.where(approaching, _inverse_power(gamma, inv_rho) / np.maximum(n_sq, _TINY), 0.0)
    tangent_coef = np.where(
        approaching & (t_norm > _TINY),
        tau * _inverse_power(gamma, inv_sigma) / np.maximum(t_norm * n_norm, _TINY),
        0.0,
    )
    return {
        "gamma": gamma,
        "normal": normal,
        "tangent": tangent,
        "relative_flow": relative_flow,
        "n_dot_w": n_dot_w,
        "normal_coef": normal_coef,
        "tangent_coef": tangent_coef,
    }


def modulation_matrices(positions, targets, flow, alpha, centres, obstacle_velocities, params):
    """M_k = I − n nᵀ / (|Γ|^{1/ρ} nᵀn) + τ t nᵀ / (|Γ|^{1/σ} ‖t‖ ‖n‖), shape ``(..., N, K, 3, 3)``."""
    terms = modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params)
    n, t = terms["normal"], terms["tangent"]
    eye = np.eye(3)
    outer_nn = n[..., :, None] * n[..., None, :]
    outer_tn = t[..., :, None] * n[..., None, :]
    return (eye - terms["normal_coef"][..., None, None] * outer_nn
            + terms["tangent_coef"][..., None, None] * outer_tn), terms


def obstacle_weights(gamma: np.ndarray) -> np.ndarray:
    """Normalised weights ω̃_k = ω_k / Σ_j ω_j with ω_k = Π_{i≠k} (Γ_i−1) / ((Γ_i−1) + (Γ_k−1)).

    The full product over every i ≠ k is taken (SPEC §3 warns against keeping only its first factor).
    """
    excess = np.maximum(gamma - 1.0, _TINY)
    k = excess.shape[-1]
    if k == 1:
        return np.ones_like(excess)
    # ratio[..., k, i] = G_i / (G_i + G_k), with the i == k factor set to 1
    ratio = excess[..., None, :] / (excess[..., None, :] + excess[..., :, None])
    ratio = np.where(np.eye(k, dtype=bool), 1.0, ratio)
    omega = np.prod(ratio, axis=-1)
    return omega / np.maximum(omega.sum(axis=-1, keepdims=True), _TINY)


def combined_modulation(positions, targets, flow, alpha, centres, obstacle_velocities, params):
    """M-bar = Σ_k ω̃_k M_k, shape ``(..., N, 3, 3)`` (the identity when there are no obstacles)."""
    if centres.shape[-2] == 0:
        return np.broadcast_to(np.eye(3), positions.shape[:-1] + (3, 3)).copy()
    matrices, terms = modulation_matrices(positions, targets, flow, alpha, centres, obstacle_velocities, params)
    weights = obstacle_weights(terms["gamma"])
    return np.einsum("...k,...kij->...ij", weights, matrices)


def ifds_velocity(positions, targets, flow, alpha, centres, obstacle_velocities, params):
    """Disturbed flow ū = Σ_k ω̃_k [M_k (u − v_k) + v_k] (SPEC §3), shape ``(..., N, 3)``.

    Computed without forming the 3×3 matrices: M_k w = w − c_n n (nᵀw) + c_t t (nᵀw).
    Not rescaled: the caller sets the speed.
    """
    if centres.shape[-2] == 0:
        return flow.copy()
    terms = modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params)
    n_dot_w = terms["n_dot_w"][..., None]
    modulated = (terms["relative_flow"]
                 - terms["normal_coef"][..., None] * terms["normal"] * n_dot_w
                 + terms["tangent_coef"][..., None] * terms["tangent"] * n_dot_w)
    per_obstacle = modulated + obstacle_velocities[..., None, :, :]
    weights = obstacle_weights(terms["gamma"])
    return np.einsum("...k,...ki->...i", weights, per_obstacle)
