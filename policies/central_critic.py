"""Centralized-critic TD3/DDPG policy (MADDPG-style CTDE) for Stable-Baselines3.

The policy works on a team "super-agent" environment whose flat observation is laid out as::

    [local_obs(drone 0) (L), local_obs(drone 1) (L), ..., local_obs(drone n-1) (L), global_state (S)]

and whose action is ``[a_0 (A), a_1 (A), ..., a_{n-1} (A)]`` in ``[-1, 1]^(n*A)``.

* The **actor** is decentralized: one drone-level MLP maps each drone's own ``L`` local numbers
  (and nothing else) to its ``A`` tanh-squashed actions. Weights are shared across drones by
  default; with ``share_actor_weights=False`` every drone has its own weights, computed in one
  batched ``einsum`` (no Python loop over drones).
* The **critic** is centralized: ``Q(global_state [+ all local observations], joint action)``,
  with ``n_critics`` independent Q-networks exactly as in SB3's
  :class:`~stable_baselines3.common.policies.ContinuousCritic` (2 under TD3, 1 under DDPG).

``n_agents`` and ``local_obs_dim`` come with the env when its observation space is a
:class:`TeamObservationSpace` (a ``Box`` that carries the layout, as the team view's does), or through
``policy_kwargs`` (which win over the space's); ``S`` and ``A`` are derived from the spaces::

    TD3(CentralCriticTD3Policy, TeamEnv("red", "idle"))
    TD3(CentralCriticTD3Policy, env, policy_kwargs=dict(n_agents=4, local_obs_dim=L))
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy, ContinuousCritic
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    FlattenExtractor,
    create_mlp,
    get_actor_critic_arch,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from policies import sb3_adapter
from policies.action_scaling import is_unit_box, unit_rescale

__all__ = [
    "ACTION_PRIORS",
    "BatchedLinear",
    "CentralCriticTD3Policy",
    "CentralizedCritic",
    "DecentralizedActor",
    "run_layers",
    "REMOVED_POLICY_KWARGS",
    "drop_removed_options",
    "TeamLayout",
    "TeamObservationSpace",
    "resolve_team_layout",
    "validate_team_layout",
]


ACTION_PRIORS = ("intercept",)
"""The scripted priors a policy's action can be a residual over (``action_prior``; the priors themselves live in
:mod:`selfplay.teamview.action_prior`, which flies them)."""


def check_residual_scale(value: Any, name: str = "residual_scale") -> None:
    """Raise a ValueError naming ``name`` unless ``value`` is a finite number > 0 (a residual's factor)."""
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def check_action_prior(action_prior: Any, action_prior_scale: Any = 1.0) -> None:
    """Raise a ValueError naming ``action_prior`` unless it is None or one of :data:`ACTION_PRIORS`, or naming
    ``action_prior_scale`` unless it is a finite number > 0 (and 1 without a prior)."""
    if action_prior is not None and action_prior not in ACTION_PRIORS:
        raise ValueError(f"action_prior must be None or one of {ACTION_PRIORS}, got {action_prior!r}")
    check_residual_scale(action_prior_scale, "action_prior_scale")
    if action_prior is None and action_prior_scale != 1.0:
        raise ValueError(f"action_prior_scale={action_prior_scale!r} scales the residual over a prior: it needs "
                         "an action_prior")


REMOVED_POLICY_KWARGS: dict[str, Any] = {"actor_average_tau": None, "critic_layer_norm": False}
"""Keyword arguments :class:`CentralCriticTD3Policy` no longer takes, each with its "off" value: a policy saved
with one at that value loads as before; one switched on is refused (:func:`drop_removed_options`)."""


def _is_off(value: Any, off: Any) -> bool:
    if off is None or isinstance(off, bool):
        return value is off
    return not isinstance(value, bool) and value == off


def drop_removed_options(values: Mapping[str, Any], removed: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``values`` without the keys of ``removed`` (removed options, each mapped to its "off" value).

    :raises ValueError: naming ``where`` and the option when one of them holds another value than "off".
    """
    out = dict(values)
    for name, off in removed.items():
        if name in out and not _is_off(out.pop(name), off):
            raise ValueError(f"{where}: the option {name}={values[name]!r} was removed (only {name}={off!r} "
                             "is still understood); it cannot be loaded or used")
    return out


class TeamObservationSpace(spaces.Box):
    """A flat ``Box`` that carries its team layout, so the policy needs no ``policy_kwargs``.

    It is a ``Box`` in every other respect (equality, sampling, ``contains``, SB3's buffers and checks) and
    keeps its layout through ``copy``, ``deepcopy``, pickling and SB3's ``save`` / ``load`` (plain
    attributes in the instance dict). A wrapper that builds a new ``Box`` (frame stacking, normalisation
    into a new space) drops the layout: pass ``policy_kwargs`` then.

    :param low: lower bound(s), as for ``Box``.
    :param high: upper bound(s).
    :param shape: ``(n_agents * local_obs_dim + state_dim,)``.
    :param n_agents: agents of the team ``n``.
    :param local_obs_dim: length ``L`` of one agent's local slice.
    :param dtype: the dtype, float32 by default.
    :raises ValueError: when the layout does not fit the shape.
    """

    def __init__(self, low: Any, high: Any, shape: tuple[int, ...], *, n_agents: int, local_obs_dim: int,
                 dtype: Any = "float32", seed: int | None = None) -> None:
        super().__init__(low, high, shape, dtype=dtype, seed=seed)
        if not _is_positive_int(n_agents):
            raise ValueError(f"n_agents must be a positive int, got {n_agents!r}")
        if not _is_positive_int(local_obs_dim):
            raise ValueError(f"local_obs_dim must be a positive int, got {local_obs_dim!r}")
        if len(self.shape) != 1 or n_agents * local_obs_dim > self.shape[0]:
            raise ValueError(f"n_agents={n_agents} local slices of {local_obs_dim} do not fit the shape {self.shape}")
        self.n_agents = int(n_agents)
        self.local_obs_dim = int(local_obs_dim)

    def __repr__(self) -> str:
        return f"TeamObservationSpace({super().__repr__()}, n_agents={self.n_agents}, local_obs_dim={self.local_obs_dim})"


def layout_of_space(observation_space: spaces.Space) -> tuple[int, int] | None:
    """``(n_agents, local_obs_dim)`` carried by a :class:`TeamObservationSpace`; ``None`` for any other space."""
    if isinstance(observation_space, TeamObservationSpace):
        return observation_space.n_agents, observation_space.local_obs_dim
    return None


class TeamLayout:
    """Sizes of the flat team observation / action vectors.

    :param n_agents: number of drones ``n``.
    :param local_obs_dim: length ``L`` of one drone's local observation.
    :param state_dim: length ``S`` of the global state block at the end of the observation.
    :param agent_action_dim: length ``A`` of one drone's action.
    """

    def __init__(self, n_agents: int, local_obs_dim: int, state_dim: int, agent_action_dim: int) -> None:
        self.n_agents = n_agents
        self.local_obs_dim = local_obs_dim
        self.state_dim = state_dim
        self.agent_action_dim = agent_action_dim

    @property
    def local_block_dim(self) -> int:
        """Length ``n * L`` of the block of all local observations."""
        return self.n_agents * self.local_obs_dim

    @property
    def obs_dim(self) -> int:
        """Total observation length ``n * L + S``."""
        return self.local_block_dim + self.state_dim

    @property
    def action_dim(self) -> int:
        """Total action length ``n * A``."""
        return self.n_agents * self.agent_action_dim

    def __repr__(self) -> str:
        return (
            f"TeamLayout(n_agents={self.n_agents}, local_obs_dim={self.local_obs_dim}, "
            f"state_dim={self.state_dim}, agent_action_dim={self.agent_action_dim})"
        )


def _is_positive_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool) and int(value) >= 1


def validate_team_layout(
    observation_space: spaces.Space,
    action_space: spaces.Space,
    n_agents: Any,
    local_obs_dim: Any,
) -> TeamLayout:
    """Check that the spaces fit the team layout contract and derive ``S`` and ``A``.

    :param observation_space: the team observation space (flat 1-D ``Box``).
    :param action_space: the team action space (flat 1-D ``Box``).
    :param n_agents: number of drones (positive int).
    :param local_obs_dim: local observation length per drone (positive int).
    :return: the derived :class:`TeamLayout`.
    :raises ValueError: naming the offending argument when something does not fit.
    """
    if not _is_positive_int(n_agents):
        raise ValueError(f"n_agents must be a positive int, got {n_agents!r}")
    if not _is_positive_int(local_obs_dim):
        raise ValueError(f"local_obs_dim must be a positive int, got {local_obs_dim!r}")
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(
            f"observation_space must be a flat 1-D gymnasium.spaces.Box, got {observation_space!r}"
        )
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"action_space must be a flat 1-D gymnasium.spaces.Box, got {action_space!r}")
    obs_dim = int(observation_space.shape[0])
    act_dim = int(action_space.shape[0])
    if n_agents * local_obs_dim > obs_dim:
        raise ValueError(
            f"local_obs_dim={local_obs_dim} with n_agents={n_agents} needs n_agents*local_obs_dim="
            f"{n_agents * local_obs_dim} observation entries, but the observation has only {obs_dim}"
        )
    if act_dim % n_agents != 0:
        raise ValueError(
            f"n_agents={n_agents} does not divide the action dimension {act_dim}: "
            "the action must be n_agents equal per-drone blocks"
        )
    n_agents, local_obs_dim = int(n_agents), int(local_obs_dim)
    return TeamLayout(
        n_agents=n_agents,
        local_obs_dim=local_obs_dim,
        state_dim=obs_dim - n_agents * local_obs_dim,
        agent_action_dim=act_dim // n_agents,
    )


def resolve_team_layout(observation_space: spaces.Space, action_space: spaces.Space, n_agents: Any = None,
                        local_obs_dim: Any = None) -> TeamLayout:
    """:func:`validate_team_layout` with ``n_agents`` and ``local_obs_dim`` defaulting to what a
    :class:`TeamObservationSpace` carries (given values win).

    :raises ValueError: naming the missing argument when neither the caller nor the space gives it, or as
        :func:`validate_team_layout`.
    """
    carried = layout_of_space(observation_space)
    if carried is not None:
        n_agents = carried[0] if n_agents is None else n_agents
        local_obs_dim = carried[1] if local_obs_dim is None else local_obs_dim
    for name, value in (("n_agents", n_agents), ("local_obs_dim", local_obs_dim)):
        if value is None:
            raise ValueError(f"{name} is required: the observation space carries no team layout (not a "
                             "TeamObservationSpace); pass policy_kwargs=dict(n_agents=..., local_obs_dim=...)")
    return validate_team_layout(observation_space, action_space, n_agents, local_obs_dim)


class BatchedLinear(nn.Module):
    """``n`` independent linear layers applied in one batched call.

    Input ``(batch, n, in_features)`` -> output ``(batch, n, out_features)``; group ``k`` of the
    input only meets ``weight[k]`` and ``bias[k]``. Each group is initialised like
    :class:`torch.nn.Linear` (uniform in ``+-1/sqrt(in_features)``).

    :param n_groups: number of independent layers (drones).
    :param in_features: input size of each layer.
    :param out_features: output size of each layer.
    """

    def __init__(self, n_groups: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.n_groups = n_groups
        self.in_features = in_features
        self.out_features = out_features
        self.weight = nn.Parameter(th.empty(n_groups, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_groups, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Initialise every group like ``nn.Linear`` does."""
        bound = 1.0 / math.sqrt(self.in_features) if self.in_features > 0 else 0.0
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """:param x: tensor of shape ``(batch, n_groups, in_features)``."""
        return th.einsum("bni,nio->bno", x, self.weight) + self.bias

    def extra_repr(self) -> str:
        return f"n_groups={self.n_groups}, in_features={self.in_features}, out_features={self.out_features}"


def run_layers(layers: Iterable[nn.Module], x: th.Tensor) -> th.Tensor:
    """``nn.Sequential(*layers)(x)`` through each layer's own ``forward``: the same operations on the same
    operands, without the module-call machinery (a measurable share of a small network's call at one row or
    at batch 32), so hooks registered on these layers do not run."""
    for layer in layers:
        x = layer.forward(x)
    return x


def _make_per_drone_mlp(
    n_groups: int, input_dim: int, output_dim: int, net_arch: list[int], activation_fn: type[nn.Module]
) -> nn.Sequential:
    """Per-drone analogue of SB3's ``create_mlp(..., squash_output=True)`` built from :class:`BatchedLinear`."""
    layers: list[nn.Module] = []
    last = input_dim
    for width in net_arch:
        layers += [BatchedLinear(n_groups, last, width), activation_fn()]
        last = width
    layers += [BatchedLinear(n_groups, last, output_dim), nn.Tanh()]
    return nn.Sequential(*layers)


def _check_output_init_scale(value: Any) -> None:
    if value is not None and not (isinstance(value, numbers.Real) and not isinstance(value, bool)
                                  and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"output_init_scale must be None or a finite number >= 0, got {value!r}")


def _check_preactivation_penalty(value: Any) -> None:
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) and value >= 0.0):
        raise ValueError(f"preactivation_penalty must be a finite number >= 0, got {value!r}")


def _init_output_layer(layer: nn.Module, scale: float) -> None:
    """Draw the actor's last layer uniformly in ``+-scale`` (0: all zeros, so every action starts at 0)."""
    with th.no_grad():
        for parameter in (layer.weight, layer.bias):
            if scale == 0.0:
                parameter.zero_()
            else:
                parameter.uniform_(-scale, scale)


class DecentralizedActor(BasePolicy):
    """Decentralized deterministic actor: drone ``i``'s action depends only on its own local slice.

    Drop-in replacement for :class:`stable_baselines3.td3.policies.Actor`. Its MLP ``mu`` runs through
    :func:`run_layers` (each layer's ``forward``): hooks registered on the layers inside ``mu`` do not run.

    :param observation_space: the flat team observation space.
    :param action_space: the flat team action space.
    :param net_arch: hidden layer sizes of the drone-level MLP.
    :param features_extractor: the (identity) features extractor; it must output the raw flat observation.
    :param features_dim: output size of the features extractor (the observation length).
    :param n_agents: number of drones.
    :param local_obs_dim: local observation length per drone.
    :param share_actor_weights: one MLP for all drones (``True``) or one per drone (``False``).
    :param activation_fn: activation between hidden layers.
    :param normalize_images: kept for SB3 API compatibility (unused: observations are vectors).
    :param output_init_scale: ``None`` keeps PyTorch's initialisation of the last layer; a number draws its
        weights and biases uniformly in ``+-output_init_scale``, and 0 zeroes them, so that every drone's
        action starts at exactly 0: the pure flow field (SPEC §4), a residual policy on top of IFDS.
    :param preactivation_penalty: weight ``c`` of the penalty ``c * mean(pre_tanh^2)`` on the actor's
        pre-tanh outputs in the actor loss (the original MADDPG code uses 1e-3); it keeps the actions out
        of tanh's flat, saturated ends. 0 disables it.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        n_agents: int,
        local_obs_dim: int,
        share_actor_weights: bool = True,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        output_init_scale: float | None = None,
        preactivation_penalty: float = 0.0,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        _check_output_init_scale(output_init_scale)
        _check_preactivation_penalty(preactivation_penalty)
        self.layout = validate_team_layout(observation_space, action_space, n_agents, local_obs_dim)
        if features_dim != self.layout.obs_dim:
            raise ValueError(
                f"features_dim={features_dim} must equal the observation length {self.layout.obs_dim}: "
                "the actor slices the raw observation, so the features extractor must be the identity"
            )
        self.net_arch = list(net_arch)
        self.features_dim = features_dim
        self.n_agents = self.layout.n_agents
        self.local_obs_dim = self.layout.local_obs_dim
        self.share_actor_weights = bool(share_actor_weights)
        self.activation_fn = activation_fn

        agent_action_dim = self.layout.agent_action_dim
        if self.share_actor_weights:
            # nn.Linear acts on the last dim, so (batch, n, L) -> (batch, n, A) with shared weights.
            self.mu = nn.Sequential(
                *create_mlp(self.local_obs_dim, agent_action_dim, self.net_arch, activation_fn, squash_output=True)
            )
        else:
            self.mu = _make_per_drone_mlp(
                self.n_agents, self.local_obs_dim, agent_action_dim, self.net_arch, activation_fn
            )
        self.output_init_scale = output_init_scale
        self.preactivation_penalty = float(preactivation_penalty)
        if output_init_scale is not None:
            _init_output_layer(self.mu[-2], output_init_scale)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = sb3_adapter.parent_constructor_parameters(self, DecentralizedActor)
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                n_agents=self.n_agents,
                local_obs_dim=self.local_obs_dim,
                share_actor_weights=self.share_actor_weights,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
                output_init_scale=self.output_init_scale,
                preactivation_penalty=self.preactivation_penalty,
            )
        )
        return data

    def local_observations(self, obs: PyTorchObs) -> th.Tensor:
        """Return the per-drone local observations, shape ``(batch, n_agents, local_obs_dim)``."""
        return self._local_slices(self.extract_features(obs, self.features_extractor))

    def _local_slices(self, features: th.Tensor) -> th.Tensor:
        local = features[:, : self.layout.local_block_dim]
        return local.reshape(features.shape[0], self.n_agents, self.local_obs_dim)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """Joint action ``(batch, n_agents * A)``, drone 0 first; each block sees only its own slice."""
        return self.actions_from_features(self.extract_features(obs, self.features_extractor))

    def actions_from_features(self, features: th.Tensor) -> th.Tensor:
        """:meth:`forward` after the features extractor: ``features`` is the flat float32 ``(batch, obs_dim)``
        observation (what the identity extractor returns), so a caller holding one may skip the extractor."""
        local = self._local_slices(features)
        if self.preactivation_penalty > 0.0 and th.is_grad_enabled():
            *hidden, squash = self.mu
            pre_tanh = run_layers(hidden, local)
            if pre_tanh.requires_grad:
                # The original MADDPG code's actor regulariser, c * mean(pre_tanh^2), added as its gradient
                # 2c * pre_tanh / numel at the pre-tanh output: only a backward pass through the actor (the
                # actor loss) meets it, and the loss value SB3 logs stays the critic's -Q.
                scale = 2.0 * self.preactivation_penalty / pre_tanh.numel()
                pre_tanh.register_hook(lambda grad, pre=pre_tanh.detach(): grad + scale * pre)
            per_drone = squash.forward(pre_tanh)
        else:
            if not th.is_grad_enabled():
                # inference: a contiguous copy of the drones' slices makes the first layer one plain matrix
                # product (about twice as fast for many rows; the same values here, tests/test_policies.py)
                local = local.contiguous()
            per_drone = run_layers(self.mu, local)  # (batch, n, A)
        return per_drone.reshape(per_drone.shape[0], self.layout.action_dim)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # The TD3 actor is deterministic; ``deterministic`` is ignored as in SB3.
        return self(observation)


class CentralizedCritic(ContinuousCritic):
    """Centralized Q-networks ``Q(global_state [+ all local obs], joint action)``.

    Same interface as :class:`~stable_baselines3.common.policies.ContinuousCritic` (``forward``
    returns a tuple of ``n_critics`` tensors, ``q1_forward`` the first one), but the Q-network input
    is built from the team observation layout: ``[global_state, local_obs(0..n-1)]`` when
    ``critic_uses_local_obs`` else ``[global_state]``, followed by the joint action. The Q-networks run
    through :func:`run_layers` (each layer's ``forward``): hooks registered on their layers do not run.

    :param observation_space: the flat team observation space.
    :param action_space: the flat team action space.
    :param net_arch: hidden layer sizes of each Q-network.
    :param features_extractor: the (identity) features extractor.
    :param features_dim: output size of the features extractor (the observation length).
    :param n_agents: number of drones.
    :param local_obs_dim: local observation length per drone.
    :param critic_uses_local_obs: also feed every drone's local observation to the critic.
    :param activation_fn: activation between hidden layers.
    :param normalize_images: kept for SB3 API compatibility.
    :param n_critics: number of independent Q-networks (2 for TD3, 1 for DDPG).
    :param share_features_extractor: whether the features extractor is shared with the actor.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        n_agents: int,
        local_obs_dim: int,
        critic_uses_local_obs: bool = True,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
        share_features_extractor: bool = True,
    ) -> None:
        layout = validate_team_layout(observation_space, action_space, n_agents, local_obs_dim)
        if features_dim != layout.obs_dim:
            raise ValueError(
                f"features_dim={features_dim} must equal the observation length {layout.obs_dim}: "
                "the critic slices the raw observation, so the features extractor must be the identity"
            )
        if not critic_uses_local_obs and layout.state_dim == 0:
            raise ValueError(
                "critic_uses_local_obs=False leaves the critic no observation input: "
                "the observation has no global_state block (n_agents*local_obs_dim == obs_dim)"
            )
        critic_obs_dim = layout.state_dim + (layout.local_block_dim if critic_uses_local_obs else 0)
        # ContinuousCritic builds n_critics MLPs of input size features_dim + action_dim.
        super().__init__(
            observation_space,
            action_space,
            net_arch=net_arch,
            features_extractor=features_extractor,
            features_dim=critic_obs_dim,
            activation_fn=activation_fn,
            normalize_images=normalize_images,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )
        self.layout = layout
        self.n_agents = layout.n_agents
        self.local_obs_dim = layout.local_obs_dim
        self.critic_uses_local_obs = bool(critic_uses_local_obs)
        self.critic_obs_dim = critic_obs_dim

    def critic_observation(self, features: th.Tensor) -> th.Tensor:
        """Select the critic's observation input from the flat team observation features."""
        split = self.layout.local_block_dim
        state = features[:, split:]
        if self.critic_uses_local_obs:
            return th.cat([state, features[:, :split]], dim=1)
        return state

    def q_input(self, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The Q-networks' input ``[global_state, (local observations,) joint action]`` from the flat team
        observation features, in one concatenation (the same numbers as selecting, then appending)."""
        split = self.layout.local_block_dim
        if self.critic_uses_local_obs:
            return th.cat([features[:, split:], features[:, :split], actions], dim=1)
        return th.cat([features[:, split:], actions], dim=1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """Q-values of every Q-network, each of shape ``(batch, 1)``."""
        # the extractor has no parameters (FlattenExtractor): its output needs no graph
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return self.q_values_from_features(features, actions)

    def q_values_from_features(self, features: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """:meth:`forward` after the features extractor (``features``: the flat float32 observation)."""
        qvalue_input = self.q_input(features, actions)
        return tuple(run_layers(q_net, qvalue_input) for q_net in self.q_networks)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """Q-value of the first Q-network only (used for the actor loss)."""
        with th.no_grad():
            features = self.extract_features(obs, self.features_extractor)
        return self.q1_from_features(features, actions)

    def q1_from_features(self, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """:meth:`q1_forward` after the features extractor."""
        return run_layers(self.q_networks[0], self.q_input(features, actions))


def _with_features_extractor(policy: BasePolicy, net_kwargs: dict[str, Any],
                             features_extractor: BaseFeaturesExtractor | None = None) -> dict[str, Any]:
    """``net_kwargs`` with a features extractor and its ``features_dim``: ``features_extractor`` (shared) or, for
    None, a fresh one from the policy's public ``make_features_extractor``, as SB3's ``make_actor`` /
    ``make_critic`` add them."""
    if features_extractor is None:
        features_extractor = policy.make_features_extractor()
    return {**net_kwargs, "features_extractor": features_extractor, "features_dim": features_extractor.features_dim}


class CentralCriticTD3Policy(TD3Policy):
    """TD3/DDPG policy with a decentralized actor and a centralized critic (MADDPG-style CTDE).

    Use it with :class:`stable_baselines3.TD3` (``n_critics=2``) or :class:`stable_baselines3.DDPG`
    (``n_critics=1``)::

        TD3(CentralCriticTD3Policy, env,
            policy_kwargs=dict(n_agents=4, local_obs_dim=L, net_arch=dict(pi=[256], qf=[512])))

    :param observation_space: flat team observation ``[local_0, ..., local_{n-1}, global_state]``.
    :param action_space: flat team action in ``[-1, 1]^(n*A)``, drone 0 first.
    :param lr_schedule: learning rate schedule.
    :param n_agents: number of drones ``n``; ``None`` reads it from a :class:`TeamObservationSpace`.
    :param local_obs_dim: local observation length ``L`` per drone; ``None`` reads it from the space.
    :param share_actor_weights: one drone-level actor MLP shared by all drones (default) or one per drone.
    :param critic_uses_local_obs: feed all local observations to the critic besides the global state.
    :param net_arch: hidden sizes, SB3 convention: ``dict(pi=[...], qf=[...])`` or a list used for both.
        ``pi`` is the drone-level actor MLP, ``qf`` each centralized Q-network.
        Default ``dict(pi=[256], qf=[512])``.
    :param activation_fn: activation function.
    :param features_extractor_class: must be :class:`FlattenExtractor` (identity on flat vectors).
    :param features_extractor_kwargs: keyword arguments for the features extractor.
    :param normalize_images: kept for SB3 API compatibility.
    :param optimizer_class: optimizer, ``th.optim.Adam`` by default.
    :param optimizer_kwargs: optimizer keyword arguments, excluding the learning rate.
    :param n_critics: number of Q-networks (SB3's DDPG sets 1).
    :param share_features_extractor: share the (parameter-free) features extractor between actor and critic.
    :param output_init_scale: initial range of the actor's last layer (``None``: PyTorch's default; 0: zeros,
        so every action starts at 0, the pure flow field). See :class:`DecentralizedActor`.
    :param preactivation_penalty: weight of the actor's pre-tanh penalty ``c * mean(pre_tanh^2)`` (0: off).
    :param action_prior: ``None`` (default) or a name of :data:`ACTION_PRIORS`: the actor's action is then a
        residual that the team flies over that scripted prior, ``clip(prior(obs) + actor(obs), -1, 1)``. The
        networks are the same; the name is recorded (snapshots keep it), and whoever flies the policy adds the
        prior: :class:`selfplay.teamview.action_prior.PriorActionEnv` in training,
        :class:`selfplay.teamview.opponents.FrozenPolicy` in play. ``predict`` returns the residual.
    :param action_prior_scale: the residual's authority over the prior: the team flies
        ``clip(prior(obs) + action_prior_scale * actor(obs), -1, 1)`` (default 1; needs ``action_prior``).
    :param removed_kwargs: only :data:`REMOVED_POLICY_KWARGS` at their "off" value (what a policy saved with
        them records); they change nothing.
    :raises ValueError: naming the offending keyword argument when the layout does not fit the spaces, or a
        removed keyword argument that is switched on.
    :raises TypeError: for any other keyword argument.
    """

    actor: DecentralizedActor  # type: ignore[assignment]
    actor_target: DecentralizedActor  # type: ignore[assignment]
    critic: CentralizedCritic
    critic_target: CentralizedCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        n_agents: int | None = None,
        local_obs_dim: int | None = None,
        share_actor_weights: bool = True,
        critic_uses_local_obs: bool = True,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        output_init_scale: float | None = None,
        preactivation_penalty: float = 0.0,
        action_prior: str | None = None,
        action_prior_scale: float = 1.0,
        **removed_kwargs: Any,
    ) -> None:
        unknown = sorted(set(removed_kwargs) - set(REMOVED_POLICY_KWARGS))
        if unknown:
            raise TypeError(f"CentralCriticTD3Policy got an unexpected keyword argument {unknown[0]!r}")
        drop_removed_options(removed_kwargs, REMOVED_POLICY_KWARGS, "CentralCriticTD3Policy")
        layout = resolve_team_layout(observation_space, action_space, n_agents, local_obs_dim)
        if not (isinstance(features_extractor_class, type) and issubclass(features_extractor_class, FlattenExtractor)):
            raise ValueError(
                f"features_extractor_class must be FlattenExtractor (the actor slices the raw observation), "
                f"got {features_extractor_class!r}"
            )
        if not _is_positive_int(n_critics):
            raise ValueError(f"n_critics must be a positive int, got {n_critics!r}")
        if not critic_uses_local_obs and layout.state_dim == 0:
            raise ValueError(
                "critic_uses_local_obs=False leaves the critic no observation input: "
                "the observation has no global_state block (n_agents*local_obs_dim == obs_dim)"
            )
        if net_arch is None:
            net_arch = dict(pi=[256], qf=[512])
        elif isinstance(net_arch, tuple):
            net_arch = list(net_arch)
        try:
            get_actor_critic_arch(net_arch)
        except (AssertionError, KeyError, TypeError) as exc:
            raise ValueError(f"net_arch must be a list of ints or dict(pi=[...], qf=[...]), got {net_arch!r}") from exc

        # Needed by make_actor / make_critic, which TD3Policy.__init__ calls through _build().
        self.layout = layout
        self.n_agents = layout.n_agents
        self.local_obs_dim = layout.local_obs_dim
        self.share_actor_weights = bool(share_actor_weights)
        self.critic_uses_local_obs = bool(critic_uses_local_obs)
        _check_output_init_scale(output_init_scale)
        _check_preactivation_penalty(preactivation_penalty)
        self.output_init_scale = output_init_scale
        self.preactivation_penalty = float(preactivation_penalty)
        check_action_prior(action_prior, action_prior_scale)
        self.action_prior = action_prior
        self.action_prior_scale = float(action_prior_scale)

        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = sb3_adapter.parent_constructor_parameters(self, CentralCriticTD3Policy)
        data.update(
            dict(
                n_agents=self.n_agents,
                local_obs_dim=self.local_obs_dim,
                share_actor_weights=self.share_actor_weights,
                critic_uses_local_obs=self.critic_uses_local_obs,
                output_init_scale=self.output_init_scale,
                preactivation_penalty=self.preactivation_penalty,
                action_prior=self.action_prior,
                action_prior_scale=self.action_prior_scale,
            )
        )
        return data

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DecentralizedActor:  # type: ignore[override]
        actor_kwargs = _with_features_extractor(self, self.actor_kwargs, features_extractor)
        return DecentralizedActor(
            n_agents=self.n_agents,
            local_obs_dim=self.local_obs_dim,
            share_actor_weights=self.share_actor_weights,
            output_init_scale=self.output_init_scale,
            preactivation_penalty=self.preactivation_penalty,
            **actor_kwargs,
        ).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CentralizedCritic:
        critic_kwargs = _with_features_extractor(self, self.critic_kwargs, features_extractor)
        return CentralizedCritic(
            n_agents=self.n_agents,
            local_obs_dim=self.local_obs_dim,
            critic_uses_local_obs=self.critic_uses_local_obs,
            **critic_kwargs,
        ).to(self.device)

    @property
    def device(self) -> th.device:
        """SB3's (the device of the first parameter), read from the actor's first layer once it is built (SB3's
        walks the sub-modules, once per ``predict``)."""
        actor = getattr(self, "actor", None)
        if isinstance(actor, DecentralizedActor):
            return actor.mu[0].weight.device
        return super().device

    def predict(self, observation: np.ndarray | dict[str, np.ndarray], state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = False) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``. A float32 array of one observation or a batch of them takes a shorter path to the same
        actions: SB3's copy of the array, the actor, SB3's reshape and ``unscale_action``, without SB3's checks of
        other input kinds; anything else is SB3's own path."""
        shape = self.observation_space.shape
        if not (type(observation) is np.ndarray and observation.dtype == np.float32
                and observation.shape[-len(shape):] == shape and observation.ndim in (len(shape), len(shape) + 1)):
            return super().predict(observation, state, episode_start, deterministic)
        self.set_training_mode(False)
        observation = np.array(observation)  # BasePolicy.obs_to_tensor's copy: fresh memory, the same bits
        vectorized = observation.ndim > len(shape)
        with th.no_grad():
            actions = self._predict(th.as_tensor(observation.reshape((-1, *shape)), device=self.device), deterministic)
        actions = self.unscale_action(actions.cpu().numpy().reshape((-1, *self.action_space.shape)))
        return (actions if vectorized else actions.squeeze(axis=0)), state

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # TD3Policy's (the actor; deterministic either way): a flat float32 batch skips the features extractor,
        # the identity on it, so the actions are the same numbers
        if isinstance(observation, th.Tensor) and observation.dtype == th.float32 and observation.dim() == 2:
            return self.actor.actions_from_features(observation)
        return self.actor(observation)

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """SB3's ``scale_action``; on the unit box :func:`~policies.action_scaling.unit_rescale`, the same bits."""
        if self._unit_box(action):
            return unit_rescale(action)
        return super().scale_action(action)

    def unscale_action(self, scaled_action: np.ndarray) -> np.ndarray:
        """SB3's ``unscale_action``; on the unit box :func:`~policies.action_scaling.unit_rescale`, the same bits."""
        if self._unit_box(scaled_action):
            return unit_rescale(scaled_action)
        return super().unscale_action(scaled_action)

    def _unit_box(self, action: Any) -> bool:
        """``action`` is a float array of the action space's dtype and the space is the unit box (worked out once
        per space object)."""
        space = self.action_space
        cached = self.__dict__.get("_unit_box_of")
        if cached is None or cached[0] is not space:
            cached = self.__dict__["_unit_box_of"] = (space, is_unit_box(space))
        return cached[1] and isinstance(action, np.ndarray) and action.dtype == space.dtype

    def set_training_mode(self, mode: bool) -> None:
        """As SB3's, but a no-op when the mode is unchanged: SB3 calls it on every ``predict`` (each env
        step), and walking every sub-module each time is a measurable share of a small-network step."""
        if getattr(self, "_mode_set", None) is mode and self.actor.training is mode and self.critic.training is mode:
            return
        super().set_training_mode(mode)
        self._mode_set = mode
