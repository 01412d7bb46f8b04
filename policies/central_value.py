"""Centralized-value PPO policy (MAPPO, Yu et al. 2022) for Stable-Baselines3's :class:`~stable_baselines3.PPO`.

The same team "super-agent" layout as :mod:`policies.central_critic`: the observation is
``[local_obs(drone 0) (L), ..., local_obs(drone n-1) (L), global_state (S)]``, the action
``[a_0 (A), ..., a_{n-1} (A)]`` in ``[-1, 1]^(n*A)``.

* The **actor** is decentralized and is the very :class:`~policies.central_critic.DecentralizedActor` the
  MADDPG-style policy uses: one drone-level MLP (shared weights by default) maps each drone's own ``L`` numbers
  to the mean of its ``A`` actions (tanh-bounded). The policy is a diagonal Gaussian around that mean with one
  learned, state-independent log standard deviation per action entry of a drone, shared by the drones
  (``log_std`` of shape ``(A,)``). Drone ``i``'s action distribution depends on its own slice only.
* The **value** is centralized: one MLP on the whole team observation (every drone's local view and the global
  state) to a scalar, ``V(s)``, used only in training.

Playing needs the actor alone, so a MAPPO snapshot is the same play format as a MADDPG one
(:mod:`selfplay.teamview.snapshots`): :meth:`CentralValuePPOPolicy.play_policy` builds the
:class:`~policies.central_critic.CentralCriticTD3Policy` that flies this actor's mean, bit for bit.

Example::

    PPO(CentralValuePPOPolicy, TeamEnv("red", "idle"), policy_kwargs=dict(net_arch=dict(pi=[64], vf=[64])))
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from policies import sb3_adapter
from policies.central_critic import (CentralCriticTD3Policy, DecentralizedActor, check_action_prior,
                                     resolve_team_layout)

__all__ = ["CentralValuePPOPolicy"]


class CentralValuePPOPolicy(ActorCriticPolicy):
    """PPO actor-critic with a decentralized Gaussian actor and a centralized value (module docstring).

    :param observation_space: flat team observation ``[local_0, ..., local_{n-1}, global_state]``.
    :param action_space: flat team action in ``[-1, 1]^(n*A)``, drone 0 first.
    :param lr_schedule: learning rate schedule.
    :param n_agents: number of drones ``n``; ``None`` reads it from a
        :class:`~policies.central_critic.TeamObservationSpace`.
    :param local_obs_dim: local observation length ``L``; ``None`` reads it from the space.
    :param net_arch: ``dict(pi=[...], vf=[...])``: the drone-level actor MLP and the value MLP (default
        ``dict(pi=[256], vf=[512])``, the sizes of the MADDPG-style actor and critic).
    :param activation_fn: activation between hidden layers.
    :param log_std_init: initial log standard deviation of every action entry.
    :param output_init_scale: initial range of the actor's last layer (``None``: PyTorch's default; 0: zeros, so
        every drone's mean action starts at 0, what its env flies for action 0).
    :param action_prior: ``None`` or a prior name: the action is a residual its env flies over that scripted prior
        (recorded, as :class:`~policies.central_critic.CentralCriticTD3Policy` records it).
    :param action_prior_scale: the residual's authority over the prior.
    :param optimizer_class: optimizer, ``th.optim.Adam`` by default.
    :param optimizer_kwargs: optimizer keyword arguments, excluding the learning rate.
    :param use_sde: what SB3's PPO passes; only ``False`` (gSDE is not supported).
    :raises ValueError: naming the argument when the layout does not fit the spaces or a value is out of range.
    """

    actor: DecentralizedActor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        n_agents: int | None = None,
        local_obs_dim: int | None = None,
        net_arch: dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        log_std_init: float = 0.0,
        output_init_scale: float | None = 0.0,
        action_prior: str | None = None,
        action_prior_scale: float = 1.0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        use_sde: bool = False,
    ) -> None:
        if use_sde:
            raise ValueError("use_sde=True is not supported: the policy's noise is a state-independent Gaussian")
        self.layout = resolve_team_layout(observation_space, action_space, n_agents, local_obs_dim)
        if net_arch is None:
            net_arch = dict(pi=[256], vf=[512])
        if not (isinstance(net_arch, dict) and set(net_arch) == {"pi", "vf"}
                and all(isinstance(v, (list, tuple)) and all(isinstance(w, int) and w >= 1 for w in v)
                        for v in net_arch.values())):
            raise ValueError(f"net_arch must be dict(pi=[...], vf=[...]) of positive ints, got {net_arch!r}")
        if not (isinstance(log_std_init, numbers.Real) and math.isfinite(log_std_init)):
            raise ValueError(f"log_std_init must be a finite number, got {log_std_init!r}")
        check_action_prior(action_prior, action_prior_scale)
        self.n_agents = self.layout.n_agents
        self.local_obs_dim = self.layout.local_obs_dim
        self.output_init_scale = output_init_scale
        self.action_prior = action_prior
        self.action_prior_scale = float(action_prior_scale)
        self.actor_arch = [int(w) for w in net_arch["pi"]]
        self.value_arch = [int(w) for w in net_arch["vf"]]
        super().__init__(observation_space, action_space, lr_schedule,
                         net_arch=dict(pi=self.actor_arch, vf=self.value_arch), activation_fn=activation_fn,
                         ortho_init=False, log_std_init=float(log_std_init),
                         features_extractor_class=FlattenExtractor, share_features_extractor=True,
                         optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = sb3_adapter.parent_constructor_parameters(self, CentralValuePPOPolicy)
        for key in ("use_sde", "full_std", "use_expln", "squash_output", "sde_net_arch", "ortho_init",
                    "features_extractor_class", "features_extractor_kwargs", "share_features_extractor",
                    "normalize_images"):
            data.pop(key, None)
        data.update(n_agents=self.n_agents, local_obs_dim=self.local_obs_dim,
                    net_arch=dict(pi=self.actor_arch, vf=self.value_arch), output_init_scale=self.output_init_scale,
                    action_prior=self.action_prior, action_prior_scale=self.action_prior_scale)
        return data

    def make_actor(self, features_extractor: nn.Module | None = None) -> DecentralizedActor:
        """A fresh decentralized actor of this policy's shape (the mean of the Gaussian)."""
        return DecentralizedActor(
            self.observation_space, self.action_space, net_arch=self.actor_arch,
            features_extractor=features_extractor if features_extractor is not None else FlattenExtractor(
                self.observation_space),
            features_dim=self.layout.obs_dim, n_agents=self.n_agents, local_obs_dim=self.local_obs_dim,
            activation_fn=self.activation_fn, output_init_scale=self.output_init_scale,
        ).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor(self.features_extractor)
        self.value_net = nn.Sequential(*create_mlp(self.layout.obs_dim, 1, self.value_arch, self.activation_fn))
        self.log_std = nn.Parameter(th.full((self.layout.agent_action_dim,), self.log_std_init), requires_grad=True)
        self.action_dist = DiagGaussianDistribution(self.layout.action_dim)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    # ------------------------------------------------------------------ what PPO calls
    def _features(self, obs: PyTorchObs) -> th.Tensor:
        return self.extract_features(obs, self.features_extractor)

    def _distribution(self, features: th.Tensor) -> DiagGaussianDistribution:
        mean = self.actor.actions_from_features(features)
        return self.action_dist.proba_distribution(mean, self.log_std.repeat(self.n_agents))

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Sampled (or, ``deterministic``, mean) actions, their values and log-probabilities."""
        features = self._features(obs)
        distribution = self._distribution(features)
        actions = distribution.get_actions(deterministic=deterministic)
        return actions, self.value_net(features), distribution.log_prob(actions)

    def evaluate_actions(self, obs: PyTorchObs, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Values, log-probabilities and entropy of ``actions`` under the current policy."""
        features = self._features(obs)
        distribution = self._distribution(features)
        return self.value_net(features), distribution.log_prob(actions), distribution.entropy()

    def get_distribution(self, obs: PyTorchObs) -> DiagGaussianDistribution:
        """The action distribution at ``obs``."""
        return self._distribution(self._features(obs))

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:
        """The centralized value ``V(obs)``, shape ``(batch, 1)``."""
        return self.value_net(self._features(obs))

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.get_distribution(observation).get_actions(deterministic=deterministic)

    # ------------------------------------------------------------------ playing
    def play_policy_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the :class:`CentralCriticTD3Policy` that plays this policy's mean action."""
        kwargs: dict[str, Any] = dict(n_agents=self.n_agents, local_obs_dim=self.local_obs_dim,
                                      net_arch=dict(pi=list(self.actor_arch), qf=list(self.value_arch)),
                                      activation_fn=self.activation_fn, n_critics=1,
                                      output_init_scale=self.output_init_scale)
        if self.action_prior is not None:
            kwargs.update(action_prior=self.action_prior, action_prior_scale=self.action_prior_scale)
        return kwargs

    def play_policy(self) -> CentralCriticTD3Policy:
        """A :class:`CentralCriticTD3Policy` whose actor is a copy of this one: its deterministic action is this
        policy's mean, bit for bit (its critic is a fresh one, unused in play). Torch's random stream is left as
        it was."""
        with th.random.fork_rng(devices=[]):
            policy = CentralCriticTD3Policy(self.observation_space, self.action_space, lambda _: 0.0,
                                            **self.play_policy_kwargs())
        policy.actor.load_state_dict(self.actor.state_dict())
        policy.actor_target.load_state_dict(self.actor.state_dict())
        return policy.to(self.device)

    def action_std(self) -> np.ndarray:
        """The current standard deviation of each of a drone's action entries."""
        return self.log_std.detach().exp().cpu().numpy()
