"""The gradient step's forward and backward passes written out by hand, with autograd's own operations.

:class:`ManualStep` computes, under ``torch.no_grad()``, the gradients that ``loss.backward()`` computes in
SB3's ``TD3.train`` for the centralized-critic policy: the critic loss's gradient for every critic weight,
and the actor loss's gradient for every actor weight (through the first critic's input gradient with
respect to the action). It calls the ATen operations autograd's backward formulas call
(``tools/autograd/derivatives.yaml`` and ``FunctionsManual.cpp`` of torch), on operands of the same shapes
and strides, so every gradient is autograd's bit for bit (``tests/test_manual_step.py`` and
``tests/test_fast_update.py`` compare the parameters after many steps exactly):

=============================  ==========================================================================
forward (what SB3 runs)        backward (what autograd then runs, and what is run here)
=============================  ==========================================================================
``F.linear`` on a 2-D input    ``addmm(b, x, W.t())``: ``dx = mm(g, W)``, ``dW = mm(g.t(), x)``
                               (the weight is the transposed ``mat2``), ``db = g.sum(0, keepdim).view``
``F.linear`` on a strided 3-D  ``mm(x.reshape(-1, in), W.t())`` viewed back, then ``+ b``: the same
input (the actor's first       ``dW`` on the reshaped (copied) input, ``db = g.sum((0, 1), keepdim)``
layer, a slice of the obs)
``BatchedLinear``              ``einsum("bni,nio->bno")`` = ``bmm`` on drone-major views:
(``share_actor_weights=False``)  ``dW = bmm(x_t.mT, g_t)``, ``dx = bmm(g_t, W.mT)`` (``_t``: drones first),
                               ``db = g.sum(0, keepdim)``
``relu``                       ``threshold_backward(g, relu_output, 0)``
``tanh``                       ``tanh_backward(g, tanh_output)``
pre-tanh penalty hook          ``g + scale * pre_tanh`` (``scale = 2 c / numel``)
``mse_loss`` (mean)            ``mse_loss_backward(1, q, target, mean)`` for each critic
``-q.mean()``                  ``(-1).expand(B, 1) / B``
``cat``                        the slice of the input gradient at the action's columns
=============================  ==========================================================================

Gradients are returned as lists in the parameters' order (``module.parameters()``, the optimizer's order)
and go straight to the Adam update; the parameters' ``.grad`` stays ``None``. The target networks' forward
passes are the modules' own functions (``F.linear``, ``torch.einsum``), which under ``no_grad`` make the
same calls as with autograd on.

It covers the networks the presets build, with any number of hidden layers: ReLU hidden layers, a tanh
output for the actor (:class:`~policies.central_critic.DecentralizedActor`, shared weights or
:class:`~policies.central_critic.BatchedLinear` per drone, any ``output_init_scale``, any
``preactivation_penalty``), a linear output for each of the critic's Q-networks
(:class:`~policies.central_critic.CentralizedCritic`, 1 or 2 of them), float32 on CPU, batch >= 2, no
module hooks. :meth:`ManualStep.applies` says whether a model fits; anything else takes autograd
(``policies.fast_update``).
"""

from __future__ import annotations

from typing import Any

import torch as th
from torch import nn
from torch.nn import functional as F

from policies.central_critic import (BatchedLinear, CentralizedCritic, DecentralizedActor, _global_module_hooks,
                                     _has_hooks, plain_mlp_layers as _layers)

__all__ = ["ManualStep"]

_threshold_backward = th.ops.aten.threshold_backward.default
_tanh_backward = th.ops.aten.tanh_backward.default
_mse_loss_backward = th.ops.aten.mse_loss_backward.default
_mse_loss = th._C._nn.mse_loss
_MEAN = 1  # torch's Reduction::Mean


def _plain_parameters(module: nn.Module, layers: list[nn.Module]) -> bool:
    flat = [p for layer in layers for p in (layer.weight, layer.bias)]
    params = list(module.parameters())
    return (len(flat) == len(params) and all(a is b for a, b in zip(flat, params))
            and all(p.device.type == "cpu" and p.dtype == th.float32 and p.requires_grad and p.is_contiguous()
                    and not p.is_sparse for p in params))


class ManualStep:
    """Hand-written forward and backward passes of one model's actor and critic (module docstring).

    Built by :meth:`build` for a model :meth:`applies` accepts; it holds the layers' parameter tensors (not
    copies), so it sees every update of them.
    """

    def __init__(self, actor: DecentralizedActor, actor_target: DecentralizedActor, critic: CentralizedCritic,
                 critic_target: CentralizedCritic) -> None:
        linear = nn.Linear if actor.share_actor_weights else BatchedLinear
        self.shared = actor.share_actor_weights
        self.actor_layers = [(m.weight, m.bias) for m in _layers(actor.mu, linear, nn.Tanh)]
        self.actor_target_layers = [(m.weight, m.bias) for m in _layers(actor_target.mu, linear, nn.Tanh)]
        self.critic_nets = [[(m.weight, m.bias) for m in _layers(q, nn.Linear, None)] for q in critic.q_networks]
        self.critic_target_nets = [[(m.weight, m.bias) for m in _layers(q, nn.Linear, None)]
                                   for q in critic_target.q_networks]
        layout = actor.layout
        self.n_agents, self.local_obs_dim = layout.n_agents, layout.local_obs_dim
        self.split = layout.local_block_dim
        self.action_dim = layout.action_dim
        self.critic_uses_local_obs = critic.critic_uses_local_obs
        critic_obs_dim = critic.critic_obs_dim
        self.action_columns = (critic_obs_dim, critic_obs_dim + layout.action_dim)
        self.penalty = actor.preactivation_penalty
        self._mean_grads: dict[int, th.Tensor] = {}

    @staticmethod
    def applies(actor: Any, actor_target: Any, critic: Any, critic_target: Any, batch_size: int) -> bool:
        """Whether the networks are ones this class writes out (module docstring); ``batch_size`` >= 2
        (autograd lays out some gradients otherwise for a single row)."""
        if type(actor) is not DecentralizedActor or type(actor_target) is not DecentralizedActor:
            return False
        if type(critic) is not CentralizedCritic or type(critic_target) is not CentralizedCritic:
            return False
        if _global_module_hooks() or batch_size < 2 or actor.share_actor_weights != actor_target.share_actor_weights:
            return False
        if any(_has_hooks(m) for m in (actor, actor_target, critic, critic_target)):
            return False
        linear = nn.Linear if actor.share_actor_weights else BatchedLinear
        for policy_actor in (actor, actor_target):
            layers = _layers(policy_actor.mu, linear, nn.Tanh)
            if layers is None or not _plain_parameters(policy_actor, layers):
                return False
        for policy_critic in (critic, critic_target):
            nets = [_layers(q, nn.Linear, None) for q in policy_critic.q_networks]
            if any(n is None for n in nets) or not _plain_parameters(policy_critic, [m for n in nets for m in n]):
                return False
        return True

    # ------------------------------------------------------------------ forward passes
    def _local(self, features: th.Tensor) -> th.Tensor:
        return features[:, :self.split].reshape(features.shape[0], self.n_agents, self.local_obs_dim)

    def target_actions(self, features: th.Tensor) -> th.Tensor:
        """``actor_target.actions_from_features(features)`` under ``no_grad`` (the same calls)."""
        x = self._local(features)
        last = len(self.actor_target_layers) - 1
        for i, (weight, bias) in enumerate(self.actor_target_layers):
            if self.shared:
                x = F.linear(x, weight, bias)
            else:
                x = th.einsum("bni,nio->bno", x, weight) + bias
            x = th.relu(x) if i < last else th.tanh(x)
        return x.reshape(x.shape[0], self.action_dim)

    def q_input(self, features: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``CentralizedCritic.q_input``."""
        split = self.split
        if self.critic_uses_local_obs:
            return th.cat([features[:, split:], features[:, :split], actions], dim=1)
        return th.cat([features[:, split:], actions], dim=1)

    def target_q_values(self, features: th.Tensor, actions: th.Tensor) -> list[th.Tensor]:
        """``critic_target.q_values_from_features(features, actions)`` under ``no_grad``."""
        x = self.q_input(features, actions)
        out = []
        for net in self.critic_target_nets:
            h = x
            for weight, bias in net[:-1]:
                h = th.relu(th.addmm(bias, h, weight.t()))
            weight, bias = net[-1]
            out.append(th.addmm(bias, h, weight.t()))
        return out

    @staticmethod
    def _critic_forward(net: list[tuple[th.Tensor, th.Tensor]], x: th.Tensor) -> tuple[th.Tensor, list[th.Tensor]]:
        """The Q-value and the inputs of every layer (the first is ``x``, the others ReLU outputs)."""
        inputs = [x]
        h = x
        for weight, bias in net[:-1]:
            h = th.relu(th.addmm(bias, h, weight.t()))
            inputs.append(h)
        weight, bias = net[-1]
        return th.addmm(bias, h, weight.t()), inputs

    def _actor_forward(self, features: th.Tensor) -> tuple[th.Tensor, list]:
        """The joint action and what the backward pass needs: per layer its input as the gradient of the
        weight meets it, and how the layer ran; the ReLU outputs; the pre-tanh output; the tanh output."""
        x = self._local(features)
        batch, n = x.shape[0], self.n_agents
        layers = self.actor_layers
        last = len(layers) - 1
        saved = []
        for i, (weight, bias) in enumerate(layers):
            if not self.shared:
                out = th.einsum("bni,nio->bno", x, weight) + bias
                saved.append(("bmm", x))
            elif x.is_contiguous():
                # F.linear on a contiguous 3-D input: addmm on the flattened input (_flatten_nd_linear)
                flat = x.view(batch * n, x.shape[2])
                out = th.addmm(bias, flat, weight.t()).view(batch, n, weight.shape[0])
                saved.append(("addmm", flat))
            else:
                # F.linear on a strided 3-D input: matmul (a copy of the folded input, then mm), then + bias
                flat = x.reshape(batch * n, x.shape[2])
                out = th.mm(flat, weight.t()).view(batch, n, weight.shape[0])
                out.add_(bias)
                saved.append(("mm", flat))
            if i < last:
                x = th.relu(out)
                saved.append(x)
            else:
                pre_tanh = out
        per_drone = th.tanh(pre_tanh)
        saved.append(pre_tanh)
        saved.append(per_drone)
        return per_drone.reshape(batch, self.action_dim), saved

    # ------------------------------------------------------------------ gradients
    def critic_loss_and_grads(self, observations: th.Tensor, actions: th.Tensor,
                              target_q_values: th.Tensor) -> tuple[th.Tensor, list[th.Tensor]]:
        """The critic loss (sum over the critics of the mean squared error to ``target_q_values``) and its
        gradient for every critic parameter, in ``critic.parameters()`` order."""
        x = self.q_input(observations, actions)
        loss = None
        grads: list[th.Tensor] = []
        one = th.ones((), dtype=x.dtype)
        for net in self.critic_nets:
            q, inputs = self._critic_forward(net, x)
            mse = _mse_loss(q, target_q_values, _MEAN)
            loss = mse if loss is None else loss + mse
            g = _mse_loss_backward(one, q, target_q_values, _MEAN)
            net_grads: list[th.Tensor] = []
            for i in range(len(net) - 1, -1, -1):
                weight = net[i][0]
                if i > 0:
                    g_input = th.mm(g, weight)
                net_grads.append(g.sum(0, keepdim=True).view(weight.shape[0]))
                net_grads.append(th.mm(g.t(), inputs[i]))
                if i > 0:
                    g = _threshold_backward(g_input, inputs[i], 0)
            grads.extend(reversed(net_grads))
        return loss, grads

    def _mean_grad(self, batch: int) -> th.Tensor:
        """The gradient of ``-q.mean()`` with respect to ``q`` ``(batch, 1)``: ``(-1).expand(batch, 1) / batch``."""
        grad = self._mean_grads.get(batch)
        if grad is None:
            grad = th.ones(()).neg().expand(batch, 1).div(batch)
            self._mean_grads[batch] = grad
        return grad

    def actor_loss_and_grads(self, observations: th.Tensor,
                             action_columns_only: bool = False) -> tuple[th.Tensor, list[th.Tensor]]:
        """The actor loss ``-Q_1(obs, actor(obs)).mean()`` and its gradient for every actor parameter (with
        the pre-tanh penalty's), in ``actor.parameters()`` order.

        :param action_columns_only: compute the critic's input gradient at the action's columns only (a product
            with the first layer's action columns instead of the whole layer, then no slice): the same gradient
            up to rounding and a smaller product, but not autograd's bits (the opt-in ``fast_arithmetic`` of
            :mod:`policies.fast_update`).
        """
        actions, saved = self._actor_forward(observations)
        net = self.critic_nets[0]
        q, inputs = self._critic_forward(net, self.q_input(observations, actions))
        loss = q.mean().neg()
        # the critic: only the gradient of its input
        g = self._mean_grad(q.shape[0])
        start, stop = self.action_columns
        for i in range(len(net) - 1, -1, -1):
            if i == 0 and action_columns_only:
                g = th.mm(g, net[0][0][:, start:stop])
                break
            g = th.mm(g, net[i][0])
            if i > 0:
                g = _threshold_backward(g, inputs[i], 0)
        else:
            g = g[:, start:stop]
        batch, n = actions.shape[0], self.n_agents
        g = g.reshape(batch, n, -1)
        per_drone, pre_tanh = saved[-1], saved[-2]
        g = _tanh_backward(g, per_drone)
        if self.penalty > 0.0:
            g = g + (2.0 * self.penalty / pre_tanh.numel()) * pre_tanh
        layers = self.actor_layers
        grads: list[th.Tensor] = []
        for i in range(len(layers) - 1, -1, -1):
            weight = layers[i][0]
            kind, x = saved[2 * i]
            if kind == "bmm":
                grads.append(g.sum(0, keepdim=True).view(n, weight.shape[2]))
                g_t = g.transpose(0, 1)
                grads.append(th.bmm(x.transpose(0, 1).transpose(1, 2), g_t))
                if i > 0:
                    g_input = th.bmm(g_t, weight.transpose(1, 2)).transpose(0, 1)
            elif kind == "addmm":
                g2 = g.view(batch * n, weight.shape[0])
                if i > 0:
                    g_input = th.mm(g2, weight).view(batch, n, weight.shape[1])
                grads.append(g2.sum(0, keepdim=True).view(weight.shape[0]))
                grads.append(th.mm(g2.t(), x))
            else:
                grads.append(g.sum((0, 1), keepdim=True).view(weight.shape[0]))
                g2 = g.view(batch * n, weight.shape[0])
                if i > 0:
                    g_input = th.mm(g2, weight).view(batch, n, weight.shape[1])
                grads.append(th.mm(g2.t(), x))
            if i > 0:
                g = _threshold_backward(g_input, saved[2 * i - 1], 0)
        grads.reverse()
        # each layer appended (bias, weight); reversed: weight, bias per layer, first layer first
        return loss, grads
