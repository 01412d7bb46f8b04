"""The one place the project touches Stable-Baselines3's private members, and the gradient-step counter.

Everything else in ``selfplay/`` and ``policies/`` uses SB3's public API (``learn``, ``set_env``, ``get_env``,
``BaseAlgorithm.load``, ``num_timesteps``, ``policy.set_training_mode``, ``VecEnv.seed`` ...). Where SB3 offers
no public way to do what the project needs, a small function here does it, and its docstring names the SB3
member it relies on and why no public API does it. :data:`RELIED_ON` lists those members, and
``tests/test_sb3_adapter.py`` checks that each one still exists on freshly built SB3 objects (so an SB3 upgrade
that renames one fails there, naming it, instead of deep inside a league run) and that no module outside this one
uses any of them.

:data:`HOOKS` lists SB3's private methods the project's policies *override* by name
(:class:`~policies.central_critic.CentralCriticTD3Policy`, :class:`~policies.central_value.CentralValuePPOPolicy`):
SB3 calls them on the policy, so the overrides must stay in those classes; the test checks that SB3 still
defines them, so a rename cannot silently bypass an override.

:class:`GradientStepCounter` counts the gradient steps a model takes by counting the steps of the optimizer that
steps once per gradient step, through torch's public ``Optimizer.register_step_post_hook``; it reads no SB3
private member (SB3's ``_n_updates`` counts gradient steps for DDPG/TD3 but epochs for PPO).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import torch as th

__all__ = ["GradientStepCounter", "HOOKS", "PrivateMember", "RELIED_ON", "ROLLOUT_LOCALS", "add_gradient_step",
           "construct_without_setup", "gradient_step_optimizer", "n_updates", "normal_noise_parameters",
           "parent_constructor_parameters", "restore_saved_attributes", "setup_model", "store_stopping_step",
           "update_learning_rate"]


@dataclass(frozen=True)
class PrivateMember:
    """One SB3 private member the project relies on.

    :param name: the member's name.
    :param owner: what has it: ``"algorithm"`` (every SB3 algorithm: DDPG, TD3, PPO), ``"off_policy"`` (DDPG,
        TD3), ``"policy"`` (every SB3 policy), ``"normal_noise"`` (``NormalActionNoise``).
    :param kind: ``"method"`` (callable), ``"attribute"`` (a value), ``"keyword"`` (a constructor keyword).
    """

    name: str
    owner: str
    kind: str


RELIED_ON: tuple[PrivateMember, ...] = (
    PrivateMember("_update_info_buffer", "algorithm", "method"),
    PrivateMember("_store_transition", "off_policy", "method"),
    PrivateMember("_episode_num", "algorithm", "attribute"),
    PrivateMember("_n_updates", "algorithm", "attribute"),
    PrivateMember("_update_learning_rate", "algorithm", "method"),
    PrivateMember("_setup_model", "algorithm", "method"),
    PrivateMember("_init_setup_model", "algorithm", "keyword"),
    PrivateMember("_get_constructor_parameters", "policy", "method"),
    PrivateMember("_mu", "normal_noise", "attribute"),
    PrivateMember("_sigma", "normal_noise", "attribute"),
)
"""The SB3 private members the functions of this module use (the test checks each on fresh SB3 objects)."""

HOOKS: tuple[PrivateMember, ...] = (
    PrivateMember("_get_constructor_parameters", "policy", "method"),  # what SB3's save records to rebuild it
    PrivateMember("_predict", "policy", "method"),  # what SB3's predict calls
    PrivateMember("_build", "actor_critic_policy", "method"),  # what SB3's ActorCriticPolicy.__init__ calls
)
"""SB3's private methods the project's policies override (they stay in the policy classes: SB3 calls them)."""

ROLLOUT_LOCALS = ("buffer_actions", "new_obs", "rewards", "dones", "infos")
"""The local variables of SB3's ``OffPolicyAlgorithm.collect_rollouts`` that :func:`store_stopping_step` reads
from a callback's ``locals`` (public, but its keys are SB3's local variable names)."""


# ---------------------------------------------------------------------------------------------- collection
def store_stopping_step(model: Any, step_locals: Mapping[str, Any]) -> None:
    """Do for the step a callback stops ``learn()`` at what SB3's ``collect_rollouts`` does after a callback lets
    a step go on: record its episode infos, store its transition in the replay buffer, count its ended episodes.

    SB3 calls the callback before it stores the step's transition, so a callback that returns False drops it;
    SB3 offers no public way to stop ``learn()`` right after a step with that step stored (a stop at an
    episode's end would lose the episode's terminal transition). Relies on ``BaseAlgorithm._update_info_buffer``,
    ``OffPolicyAlgorithm._store_transition`` and ``BaseAlgorithm._episode_num``, and on the rollout's local
    variables :data:`ROLLOUT_LOCALS` (``step_locals`` is the callback's ``self.locals``).
    """
    dones = step_locals["dones"]
    infos = step_locals["infos"]
    model._update_info_buffer(infos, dones)
    model._store_transition(model.replay_buffer, step_locals["buffer_actions"], step_locals["new_obs"],
                            step_locals["rewards"], dones, infos)
    model._episode_num += int(np.sum(dones))


# ---------------------------------------------------------------------------------------------- training
def n_updates(model: Any) -> int:
    """SB3's own update counter (``BaseAlgorithm._n_updates``): gradient steps for DDPG/TD3, epochs for PPO.

    A replacement ``train`` (:mod:`policies.fast_update`) keeps it as SB3's does: TD3's policy delay is counted
    on it, SB3 logs it (``train/n_updates``) and saves it with the model. SB3 has no public accessor. Count
    gradient steps with :class:`GradientStepCounter`, not with this.
    """
    return int(model._n_updates)


def add_gradient_step(model: Any) -> int:
    """Add one to SB3's update counter, as SB3's ``TD3.train`` does at each gradient step, and return it.

    Relies on ``BaseAlgorithm._n_updates`` (no public setter), for a ``train`` that replaces SB3's
    (:mod:`policies.fast_update`).
    """
    model._n_updates += 1
    return model._n_updates


def update_learning_rate(model: Any, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
    """Set the optimizers' learning rate from the model's schedule at the current progress, and log it, as SB3's
    ``train`` methods do first.

    Relies on ``BaseAlgorithm._update_learning_rate``: the progress it reads (``_current_progress_remaining``) has
    no public accessor, so a ``train`` that replaces SB3's (:mod:`policies.fast_update`) calls SB3's own.
    """
    model._update_learning_rate(optimizers)


# ---------------------------------------------------------------------------------------------- building models
def construct_without_setup(algorithm_class: type, **kwargs: Any) -> Any:
    """An SB3 algorithm built with ``_init_setup_model=False``: its attributes set, no policy, buffer or
    optimizer built yet (finish it with :func:`setup_model`).

    SB3's constructor builds everything from the env's spaces; a model rebuilt from a snapshot without an env
    needs the spaces set first, and one rebuilt from an older ``.zip`` needs the file's attributes set first.
    SB3's own ``BaseAlgorithm.load`` does this, with these private members; it cannot be used here because it
    loads every parameter (``exact_match=True``) where a snapshot holds some networks only.
    Relies on the ``_init_setup_model`` keyword of SB3's algorithm constructors.
    """
    return algorithm_class(_init_setup_model=False, **kwargs)


def setup_model(model: Any) -> None:
    """Build the policy, the buffer and the optimizers of a model made by :func:`construct_without_setup`.

    Relies on ``BaseAlgorithm._setup_model``, what SB3's constructor and ``BaseAlgorithm.load`` call (no public
    equivalent).
    """
    model._setup_model()


def restore_saved_attributes(model: Any, data: Mapping[str, Any]) -> None:
    """Set the attributes an SB3 ``.zip`` recorded (its ``data`` entry, private ones included) on a model made by
    :func:`construct_without_setup`, as SB3's ``BaseAlgorithm.load`` does (``model.__dict__.update(data)``).

    SB3 offers no public way to restore them short of ``load``, which cannot load a partial snapshot (see
    :func:`construct_without_setup`).
    """
    model.__dict__.update(data)


def parent_constructor_parameters(policy: Any, owner: type) -> dict[str, Any]:
    """What the SB3 class above ``owner`` records to rebuild ``policy``:
    ``super(owner, policy)._get_constructor_parameters()``, for an override of that hook (:data:`HOOKS`) in
    ``owner`` that adds its own arguments.

    Relies on ``BaseModel._get_constructor_parameters``, what SB3's ``save`` stores a policy's constructor
    arguments from (no public equivalent).
    """
    return super(owner, policy)._get_constructor_parameters()


def normal_noise_parameters(noise: Any) -> tuple[np.ndarray, np.ndarray]:
    """(mean, sigma) of an SB3 ``NormalActionNoise``, as given to its constructor.

    Relies on ``NormalActionNoise._mu`` and ``_sigma``: SB3 keeps them only there (no public property).
    """
    return noise._mu, noise._sigma


# ---------------------------------------------------------------------------------------------- counting steps
def gradient_step_optimizer(model: Any) -> th.optim.Optimizer:
    """The optimizer that steps once per gradient step of ``model``: the critic's for an actor-critic learner
    with a separate critic (DDPG/TD3: ``policy.critic.optimizer``, which steps every gradient step where the
    actor's waits out the policy delay), else the policy's (PPO: ``policy.optimizer``, once per minibatch).

    :raises ValueError: when the model has no such optimizer.
    """
    policy = model.policy
    critic = getattr(policy, "critic", None)
    optimizer = getattr(critic, "optimizer", None) if critic is not None else None
    if optimizer is None:
        optimizer = getattr(policy, "optimizer", None)
    if not isinstance(optimizer, th.optim.Optimizer):
        raise ValueError(f"{type(model).__name__} has no critic or policy optimizer to count gradient steps on")
    return optimizer


class GradientStepCounter:
    """Counts the gradient steps ``model`` takes while it is open: the steps of
    :func:`gradient_step_optimizer`'s optimizer, through torch's public ``Optimizer.register_step_post_hook``.

    It counts what ran, whatever ``train`` runs (SB3's, :mod:`policies.fast_update`'s) and wherever PPO stops
    an update early (``target_kl``). Use it around one training phase::

        with GradientStepCounter(model) as counter:
            model.learn(...)
        counter.steps

    The hook is removed on leaving (it is not saved with the model, and a copy of the model made meanwhile does
    not count into this counter twice: only this optimizer's steps count). Optimizers replaced while it is open
    (a model rebuilt) are not followed: open it again.
    """

    def __init__(self, model: Any) -> None:
        self.optimizer = gradient_step_optimizer(model)
        self.steps = 0
        self._handle: Any = None

    def _count(self, optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
        if optimizer is self.optimizer:
            self.steps += 1

    def __enter__(self) -> "GradientStepCounter":
        if self._handle is None:
            self._handle = self.optimizer.register_step_post_hook(self._count)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Stop counting (the count is kept)."""
        if self._handle is not None:
            self._handle.remove()
            self._handle = None
