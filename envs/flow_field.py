"""Interfered fluid dynamical system (IFDS): the disturbed flow field of docs/environment.md#flow-field, in pure numpy.

Every function broadcasts over leading batch axes: positions are ``(..., N, 3)``, obstacle centres and
velocities ``(..., K, 3)``; per-pair quantities come back as ``(..., N, K)`` or ``(..., N, K, 3[, 3])``.
Cylinders are the super-ellipsoids of docs/environment.md#flow-field with a = b = R_eff, z0 = H / 2, p = q = 1 and
c = H / 2 + rho_u + margin: docs/environment.md#flow-field says c = H / 2, but then the grown shape's top sits at z = H and a drone
passing over the rim cuts into the cylinder; growing c by the drone's radius keeps the drone's sphere clear.

The tangent angle alpha may be read in the x-mirrored frame: ``cos_sign = -1`` negates cos(alpha), which is
exactly what x -> -x does to t(alpha) (blue drones use it, so mirrored play stays mirrored to rounding).

The step uses :func:`disturbed_flow`; :func:`modulation_matrices` and :func:`combined_modulation` expose the
matrices M_k and M-bar so tests can check nᵀMu = 0 on the surface and M-bar → I far away.

Layout: the public functions take and return trailing-axis vectors ``(..., 3)``. Each is a view-only wrapper
over one component-first kernel (vectors as ``(3, ...)``, see :mod:`envs._linalg`), which the step calls
directly: there every numpy call works on contiguous blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._linalg import cdot, cnorm, components, norm, vectors

_TINY = 1e-12
_MAX_EXPONENT = 50.0  # caps exp() inside grown obstacles so the field stays finite


@dataclass(frozen=True)
class FlowParams:
    """The flow-field constants of docs/environment.md#flow-field, taken from :class:`envs.config.UAVConfig`."""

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

    def minus_inverse_scales(self, ndim: int) -> np.ndarray:
        """``(-1/rho0, -1/sigma0)`` shaped ``(2, 1, ...)`` to broadcast against ``(..., N, K)`` arrays of ``ndim``
        axes: log(1 / Gamma^(1/rho)) = -log(Gamma) / rho (docs/environment.md#flow-field)."""
        return _minus_inverse_scales(self.rho0, self.sigma0, ndim)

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


@lru_cache(maxsize=None)
def _minus_inverse_scales(rho0: float, sigma0: float, ndim: int) -> np.ndarray:
    scales = np.array([-1.0 / rho0, -1.0 / sigma0]).reshape((2,) + (1,) * ndim)
    scales.flags.writeable = False
    return scales


def attractive_flow(positions: np.ndarray, targets: np.ndarray, speed: float, return_distance: bool = False):
    """Initial flow u(P) = -C (P - P_d) / ||P - P_d|| (docs/environment.md#flow-field); zero at the target itself.

    Trailing-axis or component-first alike (the norm is taken over the last axis; for component-first
    vectors use :func:`attractive_flow_cf`). With ``return_distance`` also returns ||P - P_d||, ``(..., N)``.
    """
    delta = positions - targets
    dist = norm(delta)
    flow = delta * (-speed / np.maximum(dist, _TINY))[..., None]
    return (flow, dist) if return_distance else flow


def attractive_flow_cf(positions, targets, speed: float, distance=None):
    """:func:`attractive_flow` on component-first vectors ``(3, ..., N)``; returns ``(flow, distance)``.
    ``distance`` (||P - P_d||, ``(..., N)``) may be passed if known."""
    delta = positions - targets
    if distance is None:
        distance = cnorm(delta)
    return delta * (-speed / np.maximum(distance, _TINY)), distance


def cylinder_gamma(positions: np.ndarray, centres: np.ndarray, params: FlowParams):
    """Gamma_k(P), its gradient n = ∇Gamma and the horizontal distance to each cylinder's axis.

    :param positions: ``(..., N, 3)`` drone positions.
    :param centres: ``(..., K, 3)`` cylinder centres (x0, y0, z0 = H / 2).
    :return: ``gamma (..., N, K)``, ``grad (..., N, K, 3)``, ``axis_distance (..., N, K)``.
    """
    gamma, normal, horizontal_sq = _gamma_and_normal(components(positions), components(centres), params)
    return gamma, vectors(normal), np.sqrt(horizontal_sq) * params.radius


def _gamma_and_normal(positions, centres, params: FlowParams):
    """Component-first kernel: positions ``(3, ..., N)``, centres ``(3, ..., K)`` -> Gamma ``(..., N, K)``,
    its gradient ``(3, ..., N, K)`` and the scaled horizontal offset squared ``((x−x0)/a)² + ((y−y0)/b)²``."""
    scaled = positions[..., :, None] - centres[..., None, :]
    scaled[:2] *= 1.0 / params.radius
    scaled[2] *= 1.0 / params.vertical_radius
    squares = scaled * scaled
    sz = scaled[2]
    sz_odd = sz * squares[2] ** (params.z_exponent - 1)  # ((z - z0) / c)^(2r - 1)
    horizontal_sq = squares[0] + squares[1]
    gamma = horizontal_sq + sz_odd * sz
    normal = np.empty_like(scaled)
    np.multiply(scaled[:2], 2.0 / params.radius, out=normal[:2])
    np.multiply(sz_odd, 2.0 * params.z_exponent / params.vertical_radius, out=normal[2])
    return gamma, normal, horizontal_sq


def tangent_vectors(grad: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Tangent t(alpha) of docs/environment.md#flow-field; alpha = 0 gives the horizontal tangent t0 = (Γy, −Γx, 0).

    :param grad: ``(..., N, K, 3)`` gradients.
    :param alpha: ``(..., N)`` tangent direction angle of each drone (broadcast over obstacles).
    """
    normal = components(grad)
    horizontal_sq = normal[0] * normal[0] + normal[1] * normal[1]
    return vectors(_tangent(normal, horizontal_sq, np.cos(alpha)[..., None], np.sin(alpha)[..., None]))


def _tangent(normal, horizontal_sq, cos_a, sin_a):
    """Component-first kernel: t(alpha) = cos(alpha) (Γy, −Γx, 0) + sin(alpha) (ΓxΓz, ΓyΓz, −(Γx² + Γy²)) for
    ``normal`` ``(3, ..., N, K)`` with ``horizontal_sq`` = Γx² + Γy²; ``cos_a``/``sin_a`` are ``(..., N, 1)``."""
    gx, gy, gz = normal
    sin_gz = sin_a * gz
    tangent = np.empty_like(normal)
    tangent[0] = gx * sin_gz + cos_a * gy
    tangent[1] = gy * sin_gz - cos_a * gx
    np.multiply(-sin_a, horizontal_sq, out=tangent[2])
    return tangent


def _saturation(value, threshold):
    """tau of docs/environment.md#flow-field: sign(V) outside [-threshold, threshold], V / threshold inside."""
    return np.minimum(np.maximum(value / threshold, -1.0), 1.0)


def modulation_terms(positions, targets, flow, alpha, centres, obstacle_velocities, params, cos_sign=1.0,
                     target_distance=None):
    """Everything M_k needs, per drone and obstacle.

    ``flow`` is the initial flow u; against moving obstacles the relative flow w_k = u − v_k is modulated
    (pass zero velocities for the static field). ``normal_coef`` is 1 / (|Γ|^(1/ρ) nᵀn) and
    ``tangent_coef`` τ / (|Γ|^(1/σ) ‖t‖ ‖n‖), both zero where the flow already leaves the obstacle
    (nᵀw >= 0, M_k = I). ρ_k, σ_k use d_k = distance to the cylinder's axis (docs/environment.md#flow-field).

    :return: dict of ``gamma``, ``n_dot_w``, ``normal_coef``, ``tangent_coef`` ``(..., N, K)`` and
        ``normal``, ``tangent``, ``relative_flow`` ``(..., N, K, 3)``.
    """
    if target_distance is None:
        target_distance = norm(positions - targets)
    terms = _modulation_terms(components(positions), components(flow), np.cos(alpha) * cos_sign, np.sin(alpha),
                              components(centres), components(obstacle_velocities), target_distance, params)
    for name in ("normal", "tangent", "relative_flow"):
        terms[name] = vectors(terms[name])
    approaching = terms["n_dot_w"] < 0.0
    terms["normal_coef"] = terms["normal_coef"] * approaching
    terms["tangent_coef"] = terms["tangent_coef"] * approaching
    return terms


def _modulation_terms(positions, flow, cos_alpha, sin_alpha, centres, obstacle_velocities, target_distance,
                      params):
    """Component-first kernel of :func:`modulation_terms`: vectors ``(3, ..., N)`` / ``(3, ..., K)``;
    ``cos_alpha`` (cos_sign applied), ``sin_alpha`` and ``target_distance`` ``(..., N)``.

    The coefficients are those of an approaching flow: M_k = I where nᵀw >= 0 is the caller's to apply
    (a mask on the coefficients, or nᵀw clipped to <= 0, as :func:`disturbed_flow` does).
    """
    gamma, normal, horizontal_sq = _gamma_and_normal(positions, centres, params)
    normal_horizontal_sq = horizontal_sq * (2.0 / params.radius) ** 2  # Γx² + Γy²
    tangent = _tangent(normal, normal_horizontal_sq, cos_alpha[..., None], sin_alpha[..., None])
    relative_flow = flow[..., :, None] - obstacle_velocities[..., None, :]
    n_dot_w = cdot(normal, relative_flow)
    t_dot_w = cdot(tangent, relative_flow)
    n_sq = normal_horizontal_sq + normal[2] * normal[2]
    tau = _saturation(t_dot_w * n_dot_w, params.saturation)
    # 1 / rho_k = exp(1 / (d_k d) - 1) / rho0 (likewise sigma), with d_k = a sqrt(horizontal_sq); capped so it
    # stays finite near the target
    product = np.maximum(np.sqrt(horizontal_sq) * (params.radius * target_distance)[..., None], _TINY)
    base = np.exp(np.minimum(1.0 / product - 1.0, _MAX_EXPONENT))
    # 1 / Gamma^(1/rho) and 1 / Gamma^(1/sigma) in log space (Gamma >= 0), so they never overflow
    log_gamma_base = np.log(np.maximum(gamma, _TINY)) * base
    inv_pow_rho, inv_pow_sigma = np.exp(_clip_exponent(log_gamma_base * params.minus_inverse_scales(gamma.ndim)))
    # finite (floors keep them so); where t = 0 the tangential coefficient is irrelevant (it multiplies t)
    normal_coef = inv_pow_rho / np.maximum(n_sq, _TINY)
    tangent_coef = tau * inv_pow_sigma / np.maximum(np.sqrt(cdot(tangent, tangent) * n_sq), _TINY)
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

    The full product over every i ≠ k is taken (docs/environment.md#flow-field warns against keeping only its first factor).
    """
    excess = np.maximum(gamma - 1.0, _TINY)
    k = excess.shape[-1]
    if k == 1:
        return np.ones_like(excess)
    # ratio[..., k, i] = G_i / (G_i + G_k). The i == k factor is exactly 1/2 for every k; multiplying by
    # a power of two is exact, and the common factor cancels in the normalisation below.
    ratio = excess[..., None, :] / (excess[..., None, :] + excess[..., :, None])
    omega = np.multiply.reduce(ratio, axis=-1)
    # no floor needed: the k with the smallest excess has every factor >= 1/2, so the sum is >= 2^-K
    return omega / np.add.reduce(omega, axis=-1, keepdims=True)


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
    """Disturbed flow ū = Σ_k ω̃_k [M_k (u − v_k) + v_k] (docs/environment.md#flow-field), shape ``(..., N, 3)``.

    Not rescaled: the caller sets the speed. ``target_distance`` (‖P − P_d‖) may be passed if known.
    """
    if target_distance is None:
        target_distance = norm(positions - targets)
    return vectors(disturbed_flow(components(positions), components(flow), np.cos(alpha) * cos_sign,
                                  np.sin(alpha), components(centres), components(obstacle_velocities),
                                  target_distance, params))


def disturbed_flow(positions, flow, cos_alpha, sin_alpha, centres, obstacle_velocities, target_distance,
                   params: FlowParams) -> np.ndarray:
    """Component-first kernel of :func:`ifds_velocity`: ū ``(3, ..., N)`` from vectors ``(3, ..., N)`` /
    ``(3, ..., K)``; ``cos_alpha`` (times cos_sign), ``sin_alpha`` and ``target_distance`` are ``(..., N)``.

    Computed without forming the 3×3 matrices: M_k w = w − c_n n (nᵀw) + c_t t (nᵀw). With w_k = u − v_k and
    Σ_k ω̃_k = 1 the weighted sum collapses to ū = u + Σ_k ω̃_k (nᵀw_k) (c_t t − c_n n)_k, and M_k = I
    where the flow leaves the obstacle (nᵀw_k >= 0) is nᵀw_k clipped to <= 0.
    """
    if centres.shape[-1] == 0:
        return flow.copy()
    terms = _modulation_terms(positions, flow, cos_alpha, sin_alpha, centres, obstacle_velocities,
                              target_distance, params)
    weighted = obstacle_weights(terms["gamma"]) * np.minimum(terms["n_dot_w"], 0.0)
    correction = (terms["tangent"] * (weighted * terms["tangent_coef"])
                  - terms["normal"] * (weighted * terms["normal_coef"]))
    return flow + np.add.reduce(correction, axis=-1)
