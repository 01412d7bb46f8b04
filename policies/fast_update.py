"""A faster gradient step and a leaner collection for the centralized-critic policy, with SB3's arithmetic.

:class:`CentralCriticDDPG` and :class:`CentralCriticTD3` are SB3's :class:`~stable_baselines3.DDPG` and
:class:`~stable_baselines3.TD3` with one method replaced, ``train``. Their gradient step does the same
floating-point operations on the same numbers in the same order as SB3's ``TD3.train``, so parameters,
optimizer state, target networks and every random stream (numpy's global generator for the minibatch
indices, torch's for the target-policy noise) are bit for bit those of SB3's step
(``tests/test_fast_update.py``). What it leaves out is work whose result SB3 throws away or that only
costs time:

* **Replay sampling.** SB3's ``ReplayBuffer.sample`` fancy-indexes five numpy arrays and wraps each in a
  tensor. Here the buffer's arrays are viewed as torch tensors once (``torch.from_numpy``: the same memory,
  no copy) and each minibatch is gathered with ``index_select`` at the indices SB3 draws, drawn by the same
  two ``np.random.randint`` calls.
* **No autograd** (``manual_backward``, default on): the forward and backward passes of the actor and the
  critic are written out under ``no_grad`` by :class:`~policies.manual_step.ManualStep`, with the ATen calls
  autograd's backward formulas make on operands of the same shapes and strides (``mm`` / ``bmm`` for the
  weight and input gradients, ``sum`` for the biases, ``threshold_backward`` for ReLU, ``tanh_backward``,
  ``mse_loss_backward``, the pre-tanh penalty's hook), so the gradients are autograd's bit for bit
  (``tests/test_manual_step.py`` compares them with ``torch.autograd.grad`` and the parameters after many
  steps with SB3's). The actor loss's backward stops at the critic's input gradient, as SB3's needs no
  critic weight gradient from it, and the gradients go straight to Adam (``.grad`` stays ``None``). It
  covers ReLU MLPs with any number of hidden layers, shared or per-drone (``BatchedLinear``) actor weights,
  one or two critics, batch >= 2, no module hooks, and a plain foreach or fused Adam; anything else, or
  ``manual_backward=False``, runs the next point.
* **With autograd, the actor loss's backward pass** goes to the actor's parameters only
  (``backward(inputs=...)``). SB3's also computes the gradient of every critic weight, which the critic's
  next ``zero_grad`` discards.
* **Adam** runs the multi-tensor (``foreach``) update of ``torch.optim.Adam`` itself, through
  ``torch.optim.adam._multi_tensor_adam`` on parameter / state lists kept between steps; the optimizer's
  bookkeeping per call (hooks, profiling records, rebuilding the lists, grouping by device) is skipped.
  Only a plain ``Adam(foreach=True)`` (the presets' optimizer) or ``Adam(fused=True)`` (the opt-in
  ``adam_fused``: the calls of ``torch.optim.adam._fused_adam``, that optimizer's own bits) takes this path:
  any other optimizer, option or a registered hook calls ``optimizer.step()`` as SB3 does.
* **The Polyak update** of the target networks is two ``torch._foreach_*`` calls per network (the same
  ``mul_`` then ``add(alpha=tau)`` per tensor as SB3's loop).
* **Python per step**: the networks' forward passes skip SB3's feature-extraction layer (the identity on a
  flat float32 observation, which the policy enforces), and the losses are read back once per ``train`` call
  instead of once per step.

**Collection** (``fast_collect``, default on) keeps SB3's ``collect_rollouts`` loop, its callbacks and its
random draws, and trims the per-step methods it calls (``tests/test_fast_collect.py``: after ``learn()`` the
replay buffer, parameters, optimizer state, generators and episode records are SB3's bit for bit):

* ``_sample_action`` after the warm-up runs the actor on the observation batch as a tensor instead of
  ``self.predict`` (its input checks, the observation's ``np.array`` copy, the features extractor, which is
  the identity here), then the same numpy expressions as SB3 (``unscale_action``, ``scale_action``, the
  noise draw, ``np.clip``, ``unscale_action``) in the same order; warm-up steps are SB3's own method;
* ``_store_transition`` copies the observation array with ``copy()`` where SB3 calls ``deepcopy``;
* a plain env given to the constructor is wrapped as SB3 wraps it (``Monitor``, then a one-env vector env),
  with :class:`LeanDummyVecEnv`, whose step returns the same values as ``DummyVecEnv``'s with cheaper copies
  (SB3 deep-copies every info dict each step). A ``VecEnv`` passed in, or an env given to ``load`` /
  ``set_env``, is SB3's.

``fast_collect=False`` runs SB3's methods and SB3's ``DummyVecEnv``; ``VecNormalize``, a non-float32 or dict
observation, or another policy also take SB3's methods.

**Opt-in, other bits** (``fast_arithmetic=True``; the presets' ``fast_arithmetic`` field, which also picks the
fused Adam): the same algorithm with less arithmetic, not SB3's floating-point results. The actor loss's
backward multiplies the critic's upstream gradient by the first layer's action columns only (SB3's computes
the gradient of every critic input, then keeps the action's columns: 12 of 226 for the paper's drones), and the
Polyak update is one ``lerp`` per tensor (``target + tau (param - target)``), one multi-tensor call for both
networks. ``tests/test_fast_arithmetic.py`` checks that it stays within rounding of the exact step.

The fast step needs a plain :class:`~stable_baselines3.common.buffers.ReplayBuffer` (not n-step, not a dict
buffer), no ``VecNormalize``, float32 observations and a :class:`~policies.central_critic.CentralCriticTD3Policy`;
otherwise (or with ``fast_update=False``) ``train`` is SB3's. The presets build these classes
(:func:`policies.presets.make_model`); ``isinstance(model, DDPG)`` / ``TD3`` holds as before, and models saved
by either class load with either.
"""

from __future__ import annotations

import numbers
from copy import deepcopy
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG, TD3
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.patch_gym import _patch_env
from torch.nn import functional as F
from torch.optim import optimizer as torch_optimizer

from policies.action_scaling import is_unit_box, unit_rescale
from policies.central_critic import CentralCriticTD3Policy
from policies.manual_step import ManualStep

__all__ = ["CentralCriticDDPG", "CentralCriticTD3", "FastUpdateMixin", "LeanDummyVecEnv"]

_CACHE_ATTRIBUTE = "_fast_update_cache"
_UNIT_BOX_ATTRIBUTE = "_unit_box_of"  # (action space, is_unit_box(it)): not saved with the model


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return value


def _copy_info_value(value: Any) -> Any:
    """``copy.deepcopy(value)``, short-cut for a numeric array (its ``copy()``) and an immutable scalar."""
    if type(value) is np.ndarray and value.dtype != object:
        return value.copy()
    if value is None or type(value) in (bool, int, float, str, np.bool_, np.float32, np.float64, np.int64):
        return value
    return deepcopy(value)


class LeanDummyVecEnv(DummyVecEnv):
    """SB3's :class:`~stable_baselines3.common.vec_env.DummyVecEnv` with cheaper copies of what a step returns.

    ``DummyVecEnv.step_wait`` returns ``deepcopy`` of its info dicts and of its observation buffer, a
    measurable share of a step for an env whose info holds a dozen small arrays (the team view's per-drone
    facts). Here a Box observation is the buffer's ``copy()``, and each info dict is a new dict whose numeric
    arrays are copied, immutable scalars shared and anything else deep-copied: the same values, and nothing
    the caller receives aliases the buffers (two values of one info that were one object become two copies).
    Dict and Tuple observation spaces take SB3's copy. The models build it for a plain env
    (:class:`FastUpdateMixin`, ``fast_collect``).
    """

    def step_wait(self):
        # DummyVecEnv.step_wait, the copies apart
        for env_idx in range(self.num_envs):
            obs, self.buf_rews[env_idx], terminated, truncated, self.buf_infos[env_idx] = self.envs[env_idx].step(
                self.actions[env_idx])
            self.buf_dones[env_idx] = terminated or truncated
            self.buf_infos[env_idx]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[env_idx]:
                self.buf_infos[env_idx]["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
        infos = [{key: _copy_info_value(value) for key, value in info.items()} for info in self.buf_infos]
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), infos

    def _obs_from_buf(self):
        if isinstance(self.observation_space, (spaces.Dict, spaces.Tuple)):
            return super()._obs_from_buf()
        return self.buf_obs[None].copy()


def lean_vec_env(env: Any, verbose: int = 0) -> Any:
    """What SB3's ``BaseAlgorithm._wrap_env`` makes of a plain env (``Monitor``, unless it is wrapped in one
    already, then a one-env vector env), with :class:`LeanDummyVecEnv` for SB3's ``DummyVecEnv``; a
    :class:`~stable_baselines3.common.vec_env.VecEnv` or a string (an env id) is returned as it is, for SB3."""
    if isinstance(env, (VecEnv, str)):
        return env
    env = _patch_env(env)
    if not is_wrapped(env, Monitor):
        if verbose >= 1:
            print("Wrapping the env with a `Monitor` wrapper")
        env = Monitor(env)
    if verbose >= 1:
        print("Wrapping the env in a DummyVecEnv.")
    return LeanDummyVecEnv([lambda: env])


class _ReplayTensors:
    """SB3's ``ReplayBuffer.sample`` on 2-D views of the buffer's arrays, with fewer calls.

    ``sample`` draws ``batch_inds`` and ``env_indices`` exactly as ``ReplayBuffer.sample`` / ``_get_samples``
    do (the same calls on numpy's global generator), gathers the same rows (one ``take`` per array, at row
    ``batch_ind * n_envs + env_index`` of the array viewed as ``(buffer_size * n_envs, ...)``) and returns
    the same five tensors (observations, actions, next observations, dones without timeouts, rewards),
    sharing memory with the gathered numpy arrays as ``torch.as_tensor`` does.
    """

    def __init__(self, buffer: ReplayBuffer, device: th.device) -> None:
        self.buffer = buffer
        self.device = device
        self.arrays = self._arrays(buffer)
        rows = buffer.buffer_size * buffer.n_envs
        self.observations = buffer.observations.reshape(rows, -1)
        self.next_observations = None if buffer.optimize_memory_usage else buffer.next_observations.reshape(rows, -1)
        self.actions = buffer.actions.reshape(rows, -1)
        self.rewards = buffer.rewards.reshape(rows)
        self.dones = buffer.dones.reshape(rows)
        self.timeouts = buffer.timeouts.reshape(rows)
        views = (self.observations, self.next_observations, self.actions, self.rewards, self.dones, self.timeouts)
        for view, array in zip(views, self.arrays):
            if view is not None and not np.shares_memory(view, array):
                raise ValueError("the replay buffer's arrays are not contiguous")

    @staticmethod
    def _arrays(buffer: ReplayBuffer) -> tuple:
        return (buffer.observations, getattr(buffer, "next_observations", None), buffer.actions, buffer.rewards,
                buffer.dones,
                buffer.timeouts, buffer.buffer_size, buffer.n_envs, buffer.optimize_memory_usage)

    def still_views(self, buffer: ReplayBuffer) -> bool:
        """Whether ``buffer`` still holds the arrays viewed here (a loaded buffer may replace them)."""
        return buffer is self.buffer and all(a is b for a, b in zip(self._arrays(buffer), self.arrays))

    def sample(self, batch_size: int) -> tuple[th.Tensor, ...]:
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
            next_observations = self.observations.take((batch_inds + 1) % buffer.buffer_size * n_envs + env_indices,
                                                       axis=0)
        else:
            next_observations = self.next_observations.take(rows, axis=0)
        batch = (
            self.observations.take(rows, axis=0),
            self.actions.take(rows, axis=0),
            next_observations,
            (self.dones.take(rows) * (1 - self.timeouts.take(rows))).reshape(-1, 1),
            self.rewards.take(rows).reshape(-1, 1),
        )
        device = self.device
        return tuple(th.as_tensor(array, device=device) for array in batch)


class _LeanAdam:
    """``torch.optim.Adam(foreach=True).step()`` without the per-call bookkeeping.

    ``step`` makes the calls ``torch.optim.adam._multi_tensor_adam`` makes for a plain Adam (CPU step
    counters, no AMSGrad, no weight decay, not capturable) in the same order with the same scalars, on lists
    built once; the state tensors are the optimizer's own (``optimizer.state``), so saving, loading and a
    later plain ``step()`` see one optimizer. The first step (which creates the state), and any step after the
    state or the gradients were replaced, is the optimizer's own ``step()``. Built only for an optimizer
    :meth:`applies` accepts. For the opt-in fused Adam (``Adam(fused=True)``, the presets' ``adam_fused``) it
    makes the calls of ``torch.optim.adam._fused_adam`` instead: the step counters, then one
    ``torch._fused_adam_``.
    """

    def __init__(self, optimizer: th.optim.Adam) -> None:
        self.optimizer = optimizer
        self.group = optimizer.param_groups[0]
        self.fused = bool(self.group.get("fused"))
        self.params: list[th.Tensor] = list(self.group["params"])
        self.bound: tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor]] | None = None

    @staticmethod
    def applies(optimizer: th.optim.Optimizer) -> bool:
        """A plain foreach (or fused) Adam on CPU float32 parameters, one parameter group, no hooks."""
        if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1:
            return False
        group = optimizer.param_groups[0]
        foreach_or_fused = ((group.get("foreach") is True and not group.get("fused"))
                            or (group.get("fused") is True and not group.get("foreach")))
        plain = (foreach_or_fused and not group["amsgrad"]
                 and not group["maximize"] and not group["capturable"] and not group["differentiable"]
                 and group["weight_decay"] == 0 and not group.get("decoupled_weight_decay", False)
                 and not th.is_tensor(group["lr"]) and not any(th.is_tensor(b) for b in group["betas"]))
        hooks = (optimizer._optimizer_step_pre_hooks or optimizer._optimizer_step_post_hooks
                 or torch_optimizer._global_optimizer_pre_hooks or torch_optimizer._global_optimizer_post_hooks)
        params_ok = all(p.device.type == "cpu" and p.dtype == th.float32 and not p.is_sparse
                        and not th.is_complex(p) for p in group["params"])
        return plain and not hooks and params_ok

    def zero_grad(self) -> None:
        """``optimizer.zero_grad()`` (``set_to_none=True``)."""
        for p in self.params:
            p.grad = None

    def step(self) -> None:
        bound = self.bound
        if bound is None or not self._still_bound(bound):
            self.optimizer.step()
            self.bound = self._bind()
            return
        self._update(bound, [p.grad for p in self.params])

    def step_with(self, grads: list[th.Tensor]) -> None:
        """:meth:`step` with ``grads`` (one per parameter, in order) as the gradients; the parameters'
        ``.grad`` is left ``None`` (set only for the optimizer's own ``step()``, where that runs)."""
        bound = self.bound
        if bound is None or not self._still_bound(bound, with_grads=False):
            for p, grad in zip(self.params, grads):
                p.grad = grad
            self.optimizer.step()
            for p in self.params:
                p.grad = None
            self.bound = self._bind()
            return
        self._update(bound, grads)

    def _update(self, bound: tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor]],
                grads: list[th.Tensor]) -> None:
        exp_avgs, exp_avg_sqs, steps = bound
        params = self.params
        group = self.group
        beta1, beta2 = group["betas"]
        lr, eps = group["lr"], group["eps"]
        if self.fused:
            with th.no_grad():
                # torch.optim.adam._fused_adam, for one device and dtype, no AMSGrad, no grad scaling
                th._foreach_add_(steps, 1)
                th._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=lr,
                                beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"], eps=eps,
                                maximize=False, grad_scale=None, found_inf=None)
            return
        with th.no_grad():
            # torch.optim.adam._multi_tensor_adam, the branch a plain CPU Adam takes
            th._foreach_add_(steps, th.tensor(1.0, device="cpu"), alpha=1.0)
            th._foreach_lerp_(exp_avgs, grads, 1 - beta1)
            th._foreach_mul_(exp_avg_sqs, beta2)
            th._foreach_addcmul_(exp_avg_sqs, grads, grads, 1 - beta2)
            step_values = [step.item() for step in steps]
            bias_correction1 = [1 - beta1 ** value for value in step_values]
            bias_correction2 = [1 - beta2 ** value for value in step_values]
            step_size = [(lr / bc) * -1 for bc in bias_correction1]
            bias_correction2_sqrt = [bc ** 0.5 for bc in bias_correction2]
            exp_avg_sq_sqrt = th._foreach_sqrt(exp_avg_sqs)
            th._foreach_div_(exp_avg_sq_sqrt, bias_correction2_sqrt)
            th._foreach_add_(exp_avg_sq_sqrt, eps)
            th._foreach_addcdiv_(params, exp_avgs, exp_avg_sq_sqrt, step_size)

    def _bind(self) -> tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor]] | None:
        state = self.optimizer.state
        if not all(p in state and "step" in state[p] for p in self.params):
            return None
        return ([state[p]["exp_avg"] for p in self.params], [state[p]["exp_avg_sq"] for p in self.params],
                [state[p]["step"] for p in self.params])

    def _still_bound(self, bound: tuple[list[th.Tensor], list[th.Tensor], list[th.Tensor]],
                     with_grads: bool = True) -> bool:
        """The optimizer still holds these state tensors and parameters, and (``with_grads``) every parameter
        has a gradient (Adam skips a parameter without one; so does ``optimizer.step()``, which then runs
        instead)."""
        state = self.optimizer.state
        steps = bound[2]
        for p, step in zip(self.params, steps):
            entry = state.get(p)
            if entry is None or entry.get("step") is not step or (with_grads and p.grad is None):
                return False
        return self.optimizer.param_groups[0] is self.group and self.group["params"] == self.params


class _Updater:
    """What the fast step keeps between ``train`` calls for one model (not saved with it)."""

    def __init__(self, model: TD3) -> None:
        self.policy = model.policy
        self.actor, self.actor_target = model.actor, model.actor_target
        self.critic, self.critic_target = model.critic, model.critic_target
        self.replay = _ReplayTensors(model.replay_buffer, model.device)
        self.actor_params = list(self.actor.parameters())
        self.critic_params = list(self.critic.parameters())
        self.actor_target_params = list(self.actor_target.parameters())
        self.critic_target_params = list(self.critic_target.parameters())
        # both networks' parameters and targets in one list each (fast_arithmetic's single Polyak call)
        self.target_sources = self.critic_params + self.actor_params
        self.targets = self.critic_target_params + self.actor_target_params
        self.actor_optimizer = self._lean(self.actor.optimizer)
        self.critic_optimizer = self._lean(self.critic.optimizer)
        self.manual: ManualStep | None = None
        if (isinstance(self.actor_optimizer, _LeanAdam) and isinstance(self.critic_optimizer, _LeanAdam)
                and ManualStep.applies(self.actor, self.actor_target, self.critic, self.critic_target, batch_size=2)):
            self.manual = ManualStep(self.actor, self.actor_target, self.critic, self.critic_target)

    @staticmethod
    def _lean(optimizer: th.optim.Optimizer) -> _LeanAdam | th.optim.Optimizer:
        return _LeanAdam(optimizer) if _LeanAdam.applies(optimizer) else optimizer

    def still_valid(self, model: TD3) -> bool:
        return (model.policy is self.policy and model.actor is self.actor and model.critic is self.critic
                and model.actor_target is self.actor_target and model.critic_target is self.critic_target
                and self.replay.still_views(model.replay_buffer)
                and self._optimizer_of(self.actor_optimizer) is model.actor.optimizer
                and self._optimizer_of(self.critic_optimizer) is model.critic.optimizer)

    @staticmethod
    def _optimizer_of(lean: _LeanAdam | th.optim.Optimizer) -> th.optim.Optimizer:
        return lean.optimizer if isinstance(lean, _LeanAdam) else lean


def _polyak(params: list[th.Tensor], target_params: list[th.Tensor], tau: float) -> None:
    """``stable_baselines3.common.utils.polyak_update`` as two multi-tensor calls (the same per-tensor ops)."""
    with th.no_grad():
        th._foreach_mul_(target_params, 1 - tau)
        th._foreach_add_(target_params, params, alpha=tau)


def _polyak_lerp(params: list[th.Tensor], target_params: list[th.Tensor], tau: float) -> None:
    """The Polyak update as one ``lerp`` per tensor, ``target + tau (param - target)``: the same average up to
    rounding, one multi-tensor call (``fast_arithmetic``; not SB3's bits)."""
    with th.no_grad():
        th._foreach_lerp_(target_params, params, tau)


def _update_targets(run: "_Updater", tau: float, lerp: bool) -> None:
    """Both target networks' Polyak update: SB3's per network (:func:`_polyak`), or with ``lerp``
    (``fast_arithmetic``) one :func:`_polyak_lerp` call for the two."""
    if lerp:
        _polyak_lerp(run.target_sources, run.targets, tau)
    else:
        _polyak(run.critic_params, run.critic_target_params, tau)
        _polyak(run.actor_params, run.actor_target_params, tau)


def _check_optional_positive(name: str, value: Any) -> None:
    """:raises ValueError: naming ``name`` unless ``value`` is None or a finite real number > 0."""
    if value is not None and not (isinstance(value, numbers.Real) and not isinstance(value, bool)
                                  and 0.0 < value < float("inf")):
        raise ValueError(f"{name} must be None or a finite number > 0, got {value!r}")


def check_grad_clip_norm(value: Any) -> None:
    """:raises ValueError: unless ``value`` is None or a finite real number > 0 (``grad_clip_norm``)."""
    _check_optional_positive("grad_clip_norm", value)


def check_actor_learning_rate(value: Any) -> None:
    """:raises ValueError: unless ``value`` is None or a finite real number > 0 (``actor_learning_rate``)."""
    _check_optional_positive("actor_learning_rate", value)


def clip_by_norm(grads: list[th.Tensor], max_norm: float) -> list[th.Tensor]:
    """Each tensor scaled to an L2 norm of at most ``max_norm``: ``g * max_norm / max(|g|, max_norm)``, what
    ``tf.clip_by_norm`` does to each variable's gradient in the original MADDPG code (``grad_clip_norm``)."""
    norms = th._foreach_norm(grads)
    return [grad * (max_norm / th.clamp(norm, min=max_norm)) for grad, norm in zip(grads, norms)]


def _clip_grads(params: list[th.Tensor], max_norm: float) -> None:
    """:func:`clip_by_norm` on the ``.grad`` of ``params`` (those that have one), in place of them."""
    with_grads = [p for p in params if p.grad is not None]
    for param, grad in zip(with_grads, clip_by_norm([p.grad for p in with_grads], max_norm)):
        param.grad = grad


def _td_target(actions: th.Tensor, next_observations: th.Tensor, rewards: th.Tensor, dones: th.Tensor,
               target_actions: Any, target_q_values: Any, noise_std: float, noise_clip: float,
               gamma: float) -> th.Tensor:
    """SB3's ``TD3.train`` target ``r + (1 - done) * gamma * min_k Q'_k(s', clip(mu'(s') + clip(noise)))``, its
    operations in its order (the noise drawn from torch's generator as SB3 draws it); call it under ``no_grad``."""
    noise = actions.clone().normal_(0, noise_std)
    noise = noise.clamp(-noise_clip, noise_clip)
    next_actions = (target_actions(next_observations) + noise).clamp(-1, 1)
    next_q = target_q_values(next_observations, next_actions)
    # the minimum over one critic is that critic's value, bit for bit
    next_q_values = next_q[0] if len(next_q) == 1 else th.min(th.cat(next_q, dim=1), dim=1, keepdim=True)[0]
    return rewards + (1 - dones) * gamma * next_q_values


class FastUpdateMixin:
    """``train`` of SB3's TD3 / DDPG with the same arithmetic and less work (see the module docstring).

    :param fast_update: use the fast step (default); ``False``: SB3's own ``train``.
    :param fast_collect: the lean collection (default); ``False``: SB3's own methods and ``DummyVecEnv``.
    :param manual_backward: the fast step's hand-written backward pass (default) or autograd's (``False``);
        the same numbers either way.
    :param grad_clip_norm: None, or the largest L2 norm of each parameter tensor's gradient (fast step only).
    :param actor_learning_rate: None (the actor follows ``learning_rate`` as in SB3), or the actor's own constant
        learning rate while the critic keeps ``learning_rate`` (two time scales, as the original DDPG's 1e-4 / 1e-3).
    :param fast_arithmetic: opt-in, the fast step only: the actor loss's critic input gradient at the action's
        columns only (``ManualStep.actor_loss_and_grads(action_columns_only=True)``) and the Polyak update as
        one ``lerp`` per tensor (:func:`_polyak_lerp`): the same algorithm, less arithmetic, other last bits
        than SB3's step from the first update on. The presets' ``fast_arithmetic`` also picks the fused Adam.
    :raises ValueError: when ``fast_update``, ``fast_collect``, ``manual_backward`` or ``fast_arithmetic`` is not a
        bool, on a bad ``grad_clip_norm`` / ``actor_learning_rate``, or for ``fast_arithmetic`` without
        ``fast_update``.
    """

    fast_update: bool = True
    fast_collect: bool = True
    manual_backward: bool = True
    grad_clip_norm: float | None = None
    actor_learning_rate: float | None = None
    fast_arithmetic: bool = False

    def __init__(self, *args: Any, fast_update: bool = True, fast_collect: bool = True, manual_backward: bool = True,
                 grad_clip_norm: float | None = None, actor_learning_rate: float | None = None,
                 fast_arithmetic: bool = False, **kwargs: Any) -> None:
        self.fast_update = _check_bool("fast_update", fast_update)
        self.fast_collect = _check_bool("fast_collect", fast_collect)
        self.manual_backward = _check_bool("manual_backward", manual_backward)
        self.fast_arithmetic = _check_bool("fast_arithmetic", fast_arithmetic)
        if fast_arithmetic and not fast_update:
            raise ValueError("fast_arithmetic needs the fast gradient step (fast_update=True): SB3's TD3.train "
                             "keeps its own arithmetic")
        check_actor_learning_rate(actor_learning_rate)
        self.actor_learning_rate = actor_learning_rate
        check_grad_clip_norm(grad_clip_norm)
        if grad_clip_norm is not None:
            if not fast_update:
                raise ValueError("grad_clip_norm needs the fast gradient step (fast_update=True): SB3's "
                                 "TD3.train does not clip gradients")
        self.grad_clip_norm = grad_clip_norm
        super().__init__(*_lean_env_args(fast_collect, args, kwargs), **kwargs)

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        """SB3's schedule for every optimizer, then the actor's own ``actor_learning_rate`` where one is set."""
        super()._update_learning_rate(optimizers)  # type: ignore[misc]
        if self.actor_learning_rate is not None:
            update_learning_rate(self.actor.optimizer, self.actor_learning_rate)
            self.logger.record("train/actor_learning_rate", self.actor_learning_rate)

    def _setup_model(self) -> None:
        super()._setup_model()  # type: ignore[misc]
        if self.actor_learning_rate is not None:  # the actor's Adam starts at its own rate, before the first step
            update_learning_rate(self.actor.optimizer, self.actor_learning_rate)

    def _fast_update_applies(self) -> bool:
        buffer = getattr(self, "replay_buffer", None)
        policy = getattr(self, "policy", None)
        return (self.fast_update and type(buffer) is ReplayBuffer and self._vec_normalize_env is None
                and isinstance(policy, CentralCriticTD3Policy) and buffer.observations.dtype == np.float32
                and buffer.actions.dtype == np.float32
                and not self.actor_batch_norm_stats and not self.critic_batch_norm_stats)

    def _updater(self) -> _Updater:
        updater = self.__dict__.get(_CACHE_ATTRIBUTE)
        if updater is None or not updater.still_valid(self):
            updater = _Updater(self)
            self.__dict__[_CACHE_ATTRIBUTE] = updater
        return updater

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + [_CACHE_ATTRIBUTE, _UNIT_BOX_ATTRIBUTE]  # type: ignore[misc]

    # ------------------------------------------------------------------ collection
    def _lean_collect_applies(self) -> bool:
        """The lean collection path fits: asked for, a flat float32 observation array, no ``VecNormalize``,
        a Box action space and this project's policy (whose features extractor is the identity)."""
        last_obs = self._last_obs
        return (self.fast_collect and self._vec_normalize_env is None and isinstance(last_obs, np.ndarray)
                and last_obs.dtype == np.float32 and last_obs.ndim == 2
                and isinstance(self.policy, CentralCriticTD3Policy) and not self.use_sde
                and isinstance(self.action_space, spaces.Box))

    def _unit_action_box(self) -> bool:
        """:func:`~policies.action_scaling.is_unit_box` of the action space, worked out once per space object."""
        cached = self.__dict__.get(_UNIT_BOX_ATTRIBUTE)
        if cached is None or cached[0] is not self.action_space:
            cached = self.__dict__[_UNIT_BOX_ATTRIBUTE] = (self.action_space, is_unit_box(self.action_space))
        return cached[1]

    def _sample_action(self, learning_starts: int, action_noise: ActionNoise | None = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``_sample_action`` (the action to take, the action to store), with the actor run directly.

        After the warm-up, SB3 calls ``self.predict`` (input checks, ``np.array`` copy of the observation,
        ``th.no_grad``, the actor module through the features extractor, ``unscale_action``), then
        ``scale_action``, the noise draw, ``np.clip`` and ``unscale_action``. Here the actor runs on the
        observation batch as a tensor (what ``obs_to_tensor`` makes of it, without the checks and the copy),
        and the same numpy expressions
        follow in the same order, so the actions and the noise draws are SB3's bit for bit. Warm-up steps,
        and any model the lean path does not fit (:meth:`_lean_collect_applies`), take SB3's method.
        """
        if self.num_timesteps < learning_starts or not self._lean_collect_applies():
            return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]
        policy = self.policy
        with th.inference_mode():
            actions = self.actor.play(th.as_tensor(self._last_obs, device=self.device))
        actions = actions.cpu().numpy().reshape((-1, *self.action_space.shape))
        # BasePolicy.predict with squash_output (the actor's tanh), then OffPolicyAlgorithm._sample_action; on the
        # unit box unscale_action and scale_action are one rounding pair each, bit for bit (policies.action_scaling)
        unit = self._unit_action_box() and actions.dtype == self.action_space.dtype
        unscale = unit_rescale if unit else policy.unscale_action
        unscaled_action = unscale(actions)
        scaled_action = unit_rescale(unscaled_action) if unit else policy.scale_action(unscaled_action)
        if action_noise is not None:
            scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return unscale(scaled_action), scaled_action

    def _store_transition(self, replay_buffer: ReplayBuffer, buffer_action: np.ndarray, new_obs: Any,
                          reward: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """SB3's ``_store_transition``; with the lean path, ``deepcopy`` of the observation array is its
        ``copy()`` (the same array), and the terminal observations replace rows as SB3 does."""
        if not (self._lean_collect_applies() and isinstance(new_obs, np.ndarray)):
            return super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones,  # type: ignore[misc]
                                             infos)
        self._last_original_obs = self._last_obs
        next_obs = new_obs.copy()
        for i in np.flatnonzero(dones):
            terminal = infos[i].get("terminal_observation")
            if terminal is not None:
                next_obs[i] = terminal
        replay_buffer.add(self._last_original_obs, next_obs, buffer_action, reward, dones, infos)
        self._last_obs = new_obs

    def _manual_steps(self, run: _Updater, manual: ManualStep, gradient_steps: int, batch_size: int,
                      actor_losses: list[th.Tensor], critic_losses: list[th.Tensor]) -> None:
        """``gradient_steps`` steps of ``train`` with the gradients of :class:`~policies.manual_step.ManualStep`
        (autograd's operations, written out) instead of ``backward()``."""
        gamma, tau, policy_delay = self.gamma, self.tau, self.policy_delay
        noise_std, noise_clip = self.target_policy_noise, self.target_noise_clip
        critic_optimizer, actor_optimizer = run.critic_optimizer, run.actor_optimizer
        sample = run.replay.sample
        clip = self.grad_clip_norm
        columns_only = self.fast_arithmetic
        with th.no_grad():
            for _ in range(gradient_steps):
                self._n_updates += 1
                observations, actions, next_observations, dones, rewards = sample(batch_size)
                target_q_values = _td_target(actions, next_observations, rewards, dones, manual.target_actions,
                                             manual.target_q_values, noise_std, noise_clip, gamma)

                critic_loss, critic_grads = manual.critic_loss_and_grads(observations, actions, target_q_values)
                critic_losses.append(critic_loss)
                if clip is not None:
                    critic_grads = clip_by_norm(critic_grads, clip)
                critic_optimizer.step_with(critic_grads)

                if self._n_updates % policy_delay == 0:
                    actor_loss, actor_grads = manual.actor_loss_and_grads(observations, columns_only)
                    actor_losses.append(actor_loss)
                    if clip is not None:
                        actor_grads = clip_by_norm(actor_grads, clip)
                    actor_optimizer.step_with(actor_grads)
                    _update_targets(run, tau, columns_only)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's ``TD3.train`` (``gradient_steps`` steps on minibatches of ``batch_size``), faster; then the
        policy's ``actor_average`` (where it keeps one) follows the actor updates made."""
        updates_before = self._n_updates
        if self._fast_update_applies():
            self._fast_train(gradient_steps, batch_size)
        elif self.grad_clip_norm is not None or self.fast_arithmetic:
            option = "grad_clip_norm" if self.grad_clip_norm is not None else "fast_arithmetic"
            raise ValueError(f"{option} needs the fast gradient step, which does not apply to this model "
                             "(fast_update, a plain ReplayBuffer of float32 arrays, no VecNormalize, this "
                             "project's policy, no batch norm)")
        else:
            super().train(gradient_steps, batch_size)  # type: ignore[misc]
        if getattr(self.policy, "actor_average_tau", None) is not None:
            delay = self.policy_delay
            self.policy.update_actor_average(self._n_updates // delay - updates_before // delay)

    def _fast_train(self, gradient_steps: int, batch_size: int) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        run = self._updater()
        actor, actor_target, critic, critic_target = run.actor, run.actor_target, run.critic, run.critic_target
        gamma, tau, policy_delay = self.gamma, self.tau, self.policy_delay
        noise_std, noise_clip = self.target_policy_noise, self.target_noise_clip
        critic_optimizer, actor_optimizer = run.critic_optimizer, run.actor_optimizer

        actor_losses: list[th.Tensor] = []
        critic_losses: list[th.Tensor] = []
        manual = run.manual
        if manual is not None and self.manual_backward and batch_size >= 2:
            self._manual_steps(run, manual, gradient_steps, batch_size, actor_losses, critic_losses)
            gradient_steps = 0
        for _ in range(gradient_steps):
            self._n_updates += 1
            observations, actions, next_observations, dones, rewards = run.replay.sample(batch_size)
            with th.no_grad():
                target_q_values = _td_target(actions, next_observations, rewards, dones,
                                             actor_target.actions_from_features, critic_target.q_values_from_features,
                                             noise_std, noise_clip, gamma)

            current_q_values = critic.q_values_from_features(observations, actions)
            critic_loss = F.mse_loss(current_q_values[0], target_q_values)
            for current_q in current_q_values[1:]:
                critic_loss = critic_loss + F.mse_loss(current_q, target_q_values)
            critic_losses.append(critic_loss.detach())

            critic_optimizer.zero_grad()
            critic_loss.backward()
            if self.grad_clip_norm is not None:
                _clip_grads(run.critic_params, self.grad_clip_norm)
            critic_optimizer.step()

            if self._n_updates % policy_delay == 0:
                actor_loss = -critic.q1_from_features(observations, actor.actions_from_features(observations)).mean()
                actor_losses.append(actor_loss.detach())
                actor_optimizer.zero_grad()
                actor_loss.backward(inputs=run.actor_params)
                if self.grad_clip_norm is not None:
                    _clip_grads(run.actor_params, self.grad_clip_norm)
                actor_optimizer.step()
                _update_targets(run, tau, self.fast_arithmetic)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(th.stack(actor_losses).tolist()))
        self.logger.record("train/critic_loss", np.mean(th.stack(critic_losses).tolist()))


def _lean_env_args(fast_collect: bool, args: tuple, kwargs: dict) -> tuple:
    """The constructor's positional arguments, with a plain ``env`` (positional or keyword; ``kwargs`` is
    updated in place) wrapped by :func:`lean_vec_env` when ``fast_collect``."""
    if not fast_collect:
        return args
    verbose = kwargs.get("verbose", 0)
    if len(args) >= 2:
        return (args[0], lean_vec_env(args[1], verbose), *args[2:])
    if kwargs.get("env") is not None:
        kwargs["env"] = lean_vec_env(kwargs["env"], verbose)
    return args


class CentralCriticDDPG(FastUpdateMixin, DDPG):
    """SB3's :class:`~stable_baselines3.DDPG` with the fast, arithmetic-preserving ``train`` (module docstring).

    :param args: SB3 ``DDPG``'s positional arguments.
    :param fast_update: the fast gradient step (default) or SB3's (``False``).
    :param fast_collect: the lean action sampling and transition storing (default) or SB3's (``False``).
    :param manual_backward: the fast step's hand-written backward pass (default) or autograd's (``False``).
    :param fast_arithmetic: opt-in: the fast step with less arithmetic and other last bits (module docstring).
    :param kwargs: SB3 ``DDPG``'s keyword arguments.
    :raises ValueError: when ``fast_update``, ``fast_collect``, ``manual_backward`` or ``fast_arithmetic`` is not a
        bool, or for ``fast_arithmetic`` without ``fast_update``.
    """


class CentralCriticTD3(FastUpdateMixin, TD3):
    """SB3's :class:`~stable_baselines3.TD3` with the fast, arithmetic-preserving ``train`` (module docstring).

    :param args: SB3 ``TD3``'s positional arguments.
    :param fast_update: the fast gradient step (default) or SB3's (``False``).
    :param fast_collect: the lean action sampling and transition storing (default) or SB3's (``False``).
    :param manual_backward: the fast step's hand-written backward pass (default) or autograd's (``False``).
    :param fast_arithmetic: opt-in: the fast step with less arithmetic and other last bits (module docstring).
    :param kwargs: SB3 ``TD3``'s keyword arguments.
    :raises ValueError: when ``fast_update``, ``fast_collect``, ``manual_backward`` or ``fast_arithmetic`` is not a
        bool, or for ``fast_arithmetic`` without ``fast_update``.
    """
