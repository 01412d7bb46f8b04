"""Interfered fluid dynamical system (IFDS): the disturbed flow field of SPEC §3, in pure numpy.

Every function broadcasts over leading batch axes: positions are ``(..., N, 3)``, obstacle centres and
velocities ``(..., K, 3)``; per-pair quantities come back as ``(..., N, K)`` or ``(..., N, K, 3[, 3])``.
Cylinders are the super-ellipsoids of SPEC §3 with a = b = R_eff, z0 = H / 2, p = q = 1 and
c = H / 2 + rho_u + margin: SPEC §3 says c = H / 2, but then the grown shape's top sits at z = H and a drone
passing over the rim cuts into the cylinder; growing c by the drone's radius keeps the drone's sphere clear.

The tangent angle alpha may be read in the x-mirrored frame: ``cos_sign = -1`` negates cos(alpha), which is
exactly what x -> -x does to t(alpha) (blue drones use it, so mirrored play stays mirrored to rounding).

The step uses :func:`ifds_velocity`; :func:`modulation_matrices` and :func:`combined_modulation` expose the
matrices M_k and M-bar so tests can check nᵀMu = 0 on the surface and M-bar → I far away.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._linalg import dot, norm

_TINY = 1e-12
_MAX_EXPONENT = 50.0  # caps exp() inside grown obstacles so the field stays finite


@dataclass(frozen=True)
class FlowParams:
    """The flow-field constants of SPEC §3, taken from :class:`envs.config.UAVConfig`."""

    radius: float
    """Grown cylinder radius R_eff = rho_o + rho_u + margin (a = b)."""
    vertical_radius: float
    """c = H / 2 + rho_u + margin: the cylinder grown by the drone's radius upward too (centre z0 = H / 2)."""
    z_exponent: int
    """r of the z term ((z - z0) / c)^(2r)."""
    rho0: float
    """Repulsion weight scale."""
    sigma0: float
    """Tangential weight scale."""
    saturation: float
    """Threshold of the saturation function tau."""

    @cached_property
    def inverse_radii(self) -> np.ndarray:
        """(1/a, 1/b, 1/c): position offsets to super-ellipsoid units."""
        return np.array([1.0 / self.radius, 1.0 / self.radius, 1.0 / self.vertical_radius])

    @cached_property
    def inverse_weight_scales(self) -> np.ndarray:
        """(1/rho0, 1/sigma0): 1/rho_k and 1/sigma_k share exp(1/(d_k d) - 1) and differ by these factors."""
        return np.array([1.0 / self.rho0, 1.0 / self.sigma0])

    @cached_property
    def gradient_scale(self) -> np.ndarray:
        """dΓ/d(offset) factors: 2/a, 2/b on the scaled offsets, 2r/c on the z power."""
        return np.array([2.0 / self.radius, 2.0 / self.radius, 2.0 * self.z_exponent / self.vertical_radius])

    @classmethod
    def from_config(cls, config) -> "FlowParams":
        return cls(
            radius=config.flow_radius,
            vertical_radius=config.obstacle_height / 2.0 + config.drone_radius + config.safety_margin,
            z_exponent=config.cylinder_z_exponent,
            rho0=config.rho0,
            sigma0=config.sigma0,
            saturation=config.saturation,
        )


def attractive_flow(positions: np.ndarray, targets: np.ndarray, speed: float, return_distance: bool = False):
    """Initial flow u(P) = -C (P - P_d) / ||P - P_d|| (SPEC §3); zero at the target itself.

    With ``return_distance`` also returns ||P - P_d||, ``(..., N)``.
    """
    delta = positions - targets
    dist = norm(delta)
    flow = delta * (-speed / np.maximum(dist, _TINY))[..., None]
    return (flow, dist) if return_distance else flow


def cylinder_gamma(positions: np.ndarray, centres: np.ndarray, params: FlowParams):
    """Gamma_k(P), its gradient n = ∇Gamma and the horizontal distance to each cylinder's axis.

    :param positions: ``(..., N, 3)`` drone positions.
    :param centres: ``(..., K, 3)`` cylinder centres (x0, y0, z0 = H / 2).
    :return: ``gamma (..., N, K)``, ``grad (..., N, K, 3)``, ``axis_distance (..., N, K)``.
    """
    gamma, normal, horizontal_sq = _gamma_and_normal(positions, centres, params)
    return gamma, normal, np.sqrt(horizontal_sq) * params.radius


def _gamma_and_normal(positions, centres, params: FlowParams):
    """Gamma ``(..., N, K)``, its gradient ``(..., N, K, 3)`` and the scaled horizontal offset squared
    ``((x−x0)/a)² + ((y−y0)/b)²``. Vectors sit on a trailing axis of 3, so each formula is one numpy call."""
    scaled = (positions[..., :, None, :] - centres[..., None, :, :]) * params.inverse_radii
    sz = scaled[..., 2]
    sz_pow = sz ** (2 * params.z_exponent - 1)
    squares = scaled * scaled
    horizontal_sq = squares[..., 0] + squares[..., 1]
    gamma = horizontal_sq + sz_pow * sz
    normal = scaled * params.gradient_scale
    normal[..., 2] = params.gradient_scale[2] * sz_pow
    return gamma, normal, horizontal_sq


def tangent_vectors(grad: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Tangent t(alpha) of SPEC §3; alpha = 0 gives the horizontal tangent t0 = (Γy, −Γx, 0).

    :param grad: ``(..., N, K, 3)`` gradients.
    :param alpha: ``(..., N)`` tangent direction angle of each drone (broadcast over obstacles).
    """
    return _tangent(grad, np.cos(alpha)[..., None], np.sin(alpha)[..., None])


def _tangent(normal, cos_a, sin_a):
    """t(alpha) = cos(alpha) (Γy, −Γx, 0) + sin(alpha) (ΓxΓz, ΓyΓz, −(Γx² + Γy²)); ``cos_a``/``sin_a`` are
    ``(..., N, 1)``."""
    gx, gy, gz = normal[..., 0], normal[..., 1], normal[..., 2]
    tangent = normal * (sin_a * gz)[..., None]
    tangent[..., 0] += cos_a * gy
    tangent[..., 1] -= cos_a * gx
    tangent[..., 2] = -sin_a * (gx * gx + gy * gy)
    return tangent


def _saturation(value, threshold):
    """tau of SPEC §3: sign(V) outside [-threshold, threshold], V / threshold inside."""
    return np.minimum(np.maximum(value / threshold, -1.0), 1.0)


def modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign=1.0,
                     target_distance=None):
    """Everything M_k needs, per drone and obstacle.

    ``flow`` is the initial flow u; against moving obstacles the relative flow w_k = u − v_k is modulated
    (pass zero velocities for the static field). ``normal_coef`` is 1 / (|Γ|^(1/ρ) nᵀn) and
    ``tangent_coef`` τ / (|Γ|^(1/σ) ‖t‖ ‖n‖), both zero where the flow already leaves the obstacle
    (nᵀw >= 0, M_k = I). ρ_k, σ_k use d_k = distance to the cylinder's axis (SPEC §3).

    :return: dict of ``gamma``, ``n_dot_w``, ``normal_coef``, ``tangent_coef`` ``(..., N, K)`` and
        ``normal``, ``tangent``, ``relative_flow`` ``(..., N, K, 3)``.
    """
    gamma, normal, horizontal_sq = _gamma_and_normal(positions, centres, params)
    tangent = _tangent(normal, (cos_sign * np.cos(alpha))[..., None], np.sin(alpha)[..., None])
    relative_flow = flow[..., :, None, :] - obstacle_velocities[..., None, :, :]
    n_dot_w = dot(normal, relative_flow)
    t_dot_w = dot(tangent, relative_flow)
    n_sq = dot(normal, normal)
    t_norm = norm(tangent)
    approaching = n_dot_w < 0.0
    tau = _saturation(t_dot_w * n_dot_w, params.saturation)
    # 1 / rho_k = exp(1 / (d_k d) - 1) / rho0 (likewise sigma), capped so it stays finite near the target
    axis_distance = np.sqrt(horizontal_sq) * params.radius
    if target_distance is None:
        target_distance = norm(positions - targets)
    product = np.maximum(axis_distance * target_distance[..., None], _TINY)
    base = np.exp(np.minimum(1.0 / product - 1.0, _MAX_EXPONENT))
    # 1 / |Gamma|^(1/weight) in log space, so it never overflows
    minus_log_gamma = -np.log(np.maximum(np.abs(gamma), _TINY))
    inv_pow = np.exp(_clip_exponent((minus_log_gamma * base)[..., None] * params.inverse_weight_scales))
    inv_pow_rho, inv_pow_sigma = inv_pow[..., 0], inv_pow[..., 1]
    # both coefficients are finite (floors keep them so), so multiplying by the mask zeroes them where M_k = I;
    # where t = 0 the tangential coefficient is irrelevant (it multiplies t)
    normal_coef = inv_pow_rho / np.maximum(n_sq, _TINY) * approaching
    tangent_coef = tau * inv_pow_sigma / np.maximum(t_norm * np.sqrt(n_sq), _TINY) * approaching
    return {"gamma": gamma, "normal": normal, "tangent": tangent, "relative_flow": relative_flow,
            "n_dot_w": n_dot_w, "normal_coef": normal_coef, "tangent_coef": tangent_coef}


def _clip_exponent(x):
    return np.minimum(np.maximum(x, -_MAX_EXPONENT), _MAX_EXPONENT)


def modulation_matrices(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign=1.0):
    """M_k = I − n nᵀ / (|Γ|^{1/ρ} nᵀn) + τ t nᵀ / (|Γ|^{1/σ} ‖t‖ ‖n‖), shape ``(..., N, K, 3, 3)``.

    :return: ``(matrices, terms)`` with ``terms`` from :func:`modulation_terms`.
    """
    terms = modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign)
    n, t = terms["normal"], terms["tangent"]
    outer_nn = n[..., :, None] * n[..., None, :]
    outer_tn = t[..., :, None] * n[..., None, :]
    return (np.eye(3) - terms["normal_coef"][..., None, None] * outer_nn
            + terms["tangent_coef"][..., None, None] * outer_tn), terms


def obstacle_weights(gamma: np.ndarray) -> np.ndarray:
    """Normalised weights ω̃_k = ω_k / Σ_j ω_j with ω_k = Π_{i≠k} (Γ_i−1) / ((Γ_i−1) + (Γ_k−1)).

    The full product over every i ≠ k is taken (SPEC §3 warns against keeping only its first factor).
    """
    excess = np.maximum(gamma - 1.0, _TINY)
    k = excess.shape[-1]
    if k == 1:
        return np.ones_like(excess)
    # ratio[..., k, i] = G_i / (G_i + G_k). The i == k factor is exactly 1/2 for every k; multiplying by
    # a power of two is exact, and the common factor cancels in the normalisation below.
    ratio = excess[..., None, :] / (excess[..., None, :] + excess[..., :, None])
    omega = np.prod(ratio, axis=-1)
    return omega / np.maximum(omega.sum(axis=-1, keepdims=True), _TINY)


def combined_modulation(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign=1.0):
    """M-bar = Σ_k ω̃_k M_k, shape ``(..., N, 3, 3)`` (the identity when there are no obstacles)."""
    if centres.shape[-2] == 0:
        return np.broadcast_to(np.eye(3), positions.shape[:-1] + (3, 3)).copy()
    matrices, terms = modulation_matrices(positions, targets, flow, alpha, centres, obstacle_velocities, params,
                                          cos_sign)
    weights = obstacle_weights(terms["gamma"])
    return np.einsum("...k,...kij->...ij", weights, matrices)


def ifds_velocity(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign=1.0,
                  target_distance=None):
    """Disturbed flow ū = Σ_k ω̃_k [M_k (u − v_k) + v_k] (SPEC §3), shape ``(..., N, 3)``.

    Computed without forming the 3×3 matrices: M_k w = w − c_n n (nᵀw) + c_t t (nᵀw).
    Not rescaled: the caller sets the speed. ``target_distance`` (‖P − P_d‖) may be passed if known.
    """
    if centres.shape[-2] == 0:
        return flow.copy()
    terms = modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign,
                             target_distance)
    weights = obstacle_weights(terms["gamma"])
    n_dot_w = terms["n_dot_w"]
    modulated = (terms["relative_flow"]
                 + terms["tangent"] * (terms["tangent_coef"] * n_dot_w)[..., None]
                 - terms["normal"] * (terms["normal_coef"] * n_dot_w)[..., None])
    return (weights[..., None] * modulated).sum(axis=-2) + weights @ obstacle_velocities
