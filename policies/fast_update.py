"""SB3's DDPG and TD3 with a leaner ``train`` for the centralized-critic policy, and SB3's floating-point results.

:class:`CentralCriticDDPG` and :class:`CentralCriticTD3` are SB3's :class:`~stable_baselines3.DDPG` and
:class:`~stable_baselines3.TD3` with one method replaced, ``train``. It makes the floating-point operations of
SB3's ``TD3.train`` on the same numbers in the same order, so parameters, optimizer state, target networks and
the random streams (numpy's global generator for the minibatch indices, torch's for the target-policy noise) are
SB3's bit for bit (``tests/test_fast_update.py``). It leaves out work whose result SB3 throws away:

* **Replay sampling**: the buffer's arrays are viewed as 2-D arrays (no copy) and each minibatch is gathered
  with one ``take`` per array at the rows ``ReplayBuffer.sample`` picks, drawn by the same ``np.random.randint``
  calls, instead of five fancy-indexed copies and five tensor copies.
* **Gradients** come from ``torch.autograd.grad`` and are set as the parameters' ``.grad`` (what ``zero_grad``
  and ``backward`` leave there); the actor loss's go to the actor's parameters only, where SB3's backward also
  computes every critic weight's gradient, which the critic's next ``zero_grad`` discards.
* **Forward passes** skip the features extractor (the identity on the flat float32 observation the policy
  requires); with one critic the target skips the copy and the minimum over one column, and the critic loss
  ``sum()``'s leading ``0 +``; the losses are read back once per ``train`` call instead of once per step.

The optimizer steps (``optimizer.step()``) and the collection are SB3's own; the Polyak update makes
``polyak_update``'s two in-place operations per tensor. ``train`` is SB3's where this one does not fit:
``fast_update=False``, a buffer other than a plain :class:`~stable_baselines3.common.buffers.ReplayBuffer` of
contiguous float32 arrays (n-step, dict), a ``VecNormalize``, a policy other than
:class:`~policies.central_critic.CentralCriticTD3Policy`, or batch-norm statistics. ``isinstance(model, DDPG)`` /
``TD3`` holds, and a model saved by either class loads with either.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.buffers import ReplayBuffer
from torch.nn import functional as F

from policies import sb3_adapter
from policies.central_critic import CentralCriticTD3Policy

__all__ = ["CentralCriticDDPG", "CentralCriticTD3", "FastUpdateMixin"]


class _ReplayTensors:
    """``ReplayBuffer.sample`` on 2-D views of the buffer's arrays: the same draws, rows and values, in fewer calls."""

    def __init__(self, buffer: ReplayBuffer, device: th.device) -> None:
        self.buffer = buffer
        self.device = device
        rows = buffer.buffer_size * buffer.n_envs
        # views (reshape of a C-contiguous array, which applies() asks for): (buffer_size * n_envs, ...)
        self.observations = buffer.observations.reshape(rows, -1)
        self.next_observations = None if buffer.optimize_memory_usage else buffer.next_observations.reshape(rows, -1)
        self.actions = buffer.actions.reshape(rows, -1)
        self.rewards = buffer.rewards.reshape(rows)
        self.dones = buffer.dones.reshape(rows)
        self.timeouts = buffer.timeouts.reshape(rows)

    @staticmethod
    def applies(buffer: Any) -> bool:
        """A plain ReplayBuffer whose arrays are C-contiguous, float32 observations and actions."""
        if type(buffer) is not ReplayBuffer:
            return False
        arrays = [buffer.observations, buffer.actions, buffer.rewards, buffer.dones, buffer.timeouts]
        if not buffer.optimize_memory_usage:
            arrays.append(buffer.next_observations)
        return (buffer.observations.dtype == np.float32 and buffer.actions.dtype == np.float32
                and all(a.flags.c_contiguous for a in arrays))

    def sample(self, batch_size: int) -> tuple[th.Tensor, ...]:
        """(observations, actions, next observations, dones without timeouts, rewards), as SB3 samples them: one
        ``take`` per array at row ``batch_ind * n_envs + env_index``, each wrapped as ``torch.as_tensor`` does."""
        buffer = self.buffer
        # ReplayBuffer.sample, then _get_samples: the same draws in the same order
        if buffer.optimize_memory_usage:
            if buffer.full:
                batch_inds = (np.random.randint(1, buffer.buffer_size, size=batch_size) + buffer.pos) % buffer.buffer_size
            else:
                batch_inds = np.random.randint(0, buffer.pos, size=batch_size)
        else:
            upper_bound = buffer.buffer_size if buffer.full else buffer.pos
            batch_inds = np.random.randint(0, upper_bound, size=batch_size)
        env_indices = np.random.randint(0, high=buffer.n_envs, size=(len(batch_inds),))
        n_envs = buffer.n_envs
        rows = batch_inds * n_envs + env_indices if n_envs > 1 else batch_inds
        if buffer.optimize_memory_usage:
            next_rows = (batch_inds + 1) % buffer.buffer_size * n_envs + env_indices
            next_observations = self.observations.take(next_rows, axis=0)
        else:
            next_observations = self.next_observations.take(rows, axis=0)
        batch = (
            self.observations.take(rows, axis=0),
            self.actions.take(rows, axis=0),
            next_observations,
            (self.dones.take(rows) * (1 - self.timeouts.take(rows))).reshape(-1, 1),
            self.rewards.take(rows).reshape(-1, 1),
        )
        return tuple(th.as_tensor(array, device=self.device) for array in batch)


def _mean(losses: list[th.Tensor]) -> np.float64:
    """``np.mean`` of the losses' values, as SB3 logs it (one loss: its value as float64, the same number)."""
    if len(losses) == 1:
        return np.float64(losses[0].item())
    return np.mean(th.stack(losses).tolist())


def _set_grads(params: list[th.Tensor], grads: tuple[th.Tensor | None, ...]) -> None:
    """What ``optimizer.zero_grad()`` (to None) and then ``loss.backward()`` leave in ``params``' ``.grad``."""
    for param, grad in zip(params, grads):
        param.grad = grad


def _polyak(params: list[th.Tensor], target_params: list[th.Tensor], tau: float) -> None:
    """SB3's ``polyak_update``: per tensor ``target * (1 - tau)``, then ``+ tau * param``, in place."""
    with th.no_grad():
        for param, target in zip(params, target_params):
            target.mul_(1 - tau)
            target.add_(param, alpha=tau)


class FastUpdateMixin:
    """``train`` of SB3's TD3 / DDPG with the same arithmetic and less work (see the module docstring).

    :param fast_update: the leaner ``train`` (default); ``False``: SB3's own.
    :raises ValueError: when ``fast_update`` is not a bool.
    """

    fast_update: bool = True

    def __init__(self, *args: Any, fast_update: bool = True, **kwargs: Any) -> None:
        if not isinstance(fast_update, bool):
            raise ValueError(f"fast_update must be a bool, got {fast_update!r}")
        self.fast_update = fast_update
        super().__init__(*args, **kwargs)

    def fast_update_applies(self) -> bool:
        """Whether ``train`` takes the leaner step (module docstring) rather than SB3's."""
        return (self.fast_update and _ReplayTensors.applies(getattr(self, "replay_buffer", None))
                and self.get_vec_normalize_env() is None
                and isinstance(getattr(self, "policy", None), CentralCriticTD3Policy)
                and not self.actor_batch_norm_stats and not self.critic_batch_norm_stats)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's ``TD3.train``: ``gradient_steps`` steps on minibatches of ``batch_size``, with its results."""
        if not self.fast_update_applies():
            super().train(gradient_steps, batch_size)  # type: ignore[misc]
            return
        self.policy.set_training_mode(True)
        sb3_adapter.update_learning_rate(self, [self.actor.optimizer, self.critic.optimizer])
        replay = _ReplayTensors(self.replay_buffer, self.device)
        actor, actor_target, critic, critic_target = self.actor, self.actor_target, self.critic, self.critic_target
        actor_params, critic_params = list(actor.parameters()), list(critic.parameters())
        actor_target_params, critic_target_params = list(actor_target.parameters()), list(critic_target.parameters())

        actor_losses: list[th.Tensor] = []
        critic_losses: list[th.Tensor] = []
        for _ in range(gradient_steps):
            n_updates = sb3_adapter.add_gradient_step(self)
            observations, actions, next_observations, dones, rewards = replay.sample(batch_size)
            with th.no_grad():
                noise = actions.clone().normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (actor_target.actions_from_features(next_observations) + noise).clamp(-1, 1)
                next_q = critic_target.q_values_from_features(next_observations, next_actions)
                # the minimum over one critic is that critic's value, bit for bit
                next_q_values = next_q[0] if len(next_q) == 1 else th.min(th.cat(next_q, dim=1), dim=1, keepdim=True)[0]
                target_q_values = rewards + (1 - dones) * self.gamma * next_q_values

            current_q_values = critic.q_values_from_features(observations, actions)
            # SB3's sum() of the losses, less its leading 0 + (exact: the first loss is >= 0)
            critic_loss = F.mse_loss(current_q_values[0], target_q_values)
            for current_q in current_q_values[1:]:
                critic_loss = critic_loss + F.mse_loss(current_q, target_q_values)
            critic_losses.append(critic_loss.detach())
            _set_grads(critic_params, th.autograd.grad(critic_loss, critic_params, allow_unused=True))
            critic.optimizer.step()

            if n_updates % self.policy_delay == 0:
                actor_loss = -critic.q1_from_features(observations, actor.actions_from_features(observations)).mean()
                actor_losses.append(actor_loss.detach())
                _set_grads(actor_params, th.autograd.grad(actor_loss, actor_params, allow_unused=True))
                actor.optimizer.step()
                _polyak(critic_params + actor_params, critic_target_params + actor_target_params, self.tau)

        self.logger.record("train/n_updates", sb3_adapter.n_updates(self), exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", _mean(actor_losses))
        self.logger.record("train/critic_loss", _mean(critic_losses))


class CentralCriticDDPG(FastUpdateMixin, DDPG):
    """SB3's :class:`~stable_baselines3.DDPG` with the leaner ``train`` (module docstring).

    :param args: SB3 ``DDPG``'s positional arguments.
    :param fast_update: the leaner ``train`` (default) or SB3's (``False``).
    :param kwargs: SB3 ``DDPG``'s keyword arguments.
    :raises ValueError: when ``fast_update`` is not a bool.
    """


class CentralCriticTD3(FastUpdateMixin, TD3):
    """SB3's :class:`~stable_baselines3.TD3` with the leaner ``train`` (module docstring).

    :param args: SB3 ``TD3``'s positional arguments.
    :param fast_update: the leaner ``train`` (default) or SB3's (``False``).
    :param kwargs: SB3 ``TD3``'s keyword arguments.
    :raises ValueError: when ``fast_update`` is not a bool.
    """
