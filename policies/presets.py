"""Named algorithm presets (MADDPG / MATD3 / MAPPO) and a factory that builds the SB3 model.

The two MADDPG-style presets use the paper's hyper-parameters (docs/environment.md#training-protocol): actor with one hidden
layer of 256, critic with one hidden layer of 512, learning rate 1e-3, batch 32, one gradient step every 5 env
steps, gamma 0.95, tau 0.01, Gaussian exploration noise sigma 0.1 and a 1e6 replay buffer. Chosen by measurement
(docs/experiments.md): the actor's last layer starts at zero, so a new team flies what its env flies for action 0;
the actor loss carries the pre-tanh penalty ``0.1 * mean(pre_tanh^2)``, which keeps the actions out of tanh's
saturated ends; 2,000 warm-up steps of random actions fill the buffer before the first update.

What the env makes of the task (an action prior, zero-sum or shaped rewards) is the training env's own config
(:mod:`selfplay.teamview.training`), not the preset's: :func:`make_model` reads it from the env
(:func:`applied_training`), so a model cannot train one task and play another.

* ``maddpg``: SB3 :class:`~stable_baselines3.DDPG` (one critic, no delay, no target smoothing).
* ``matd3``: SB3 :class:`~stable_baselines3.TD3` (twin critics, policy delay 2, target smoothing 0.2 / 0.5).
* ``mappo``: SB3 :class:`~stable_baselines3.PPO` with :class:`~policies.central_value.CentralValuePPOPolicy`
  (decentralized Gaussian actor, centralized value; :class:`OnPolicyPreset`). Its round is one rollout of
  ``n_steps`` steps per arena, about one episode, so a round sees the data a MADDPG round sees, and its
  minibatches make about as many gradient steps.

Example::

    model = make_model("matd3", env, n_agents=4, local_obs_dim=L, seed=0)
    model.learn(10_000)
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from stable_baselines3 import PPO, TD3
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.type_aliases import GymEnv

from stable_baselines3.common.policies import BasePolicy

from policies.central_critic import CentralCriticTD3Policy, drop_removed_options
from policies.central_value import CentralValuePPOPolicy
from policies.fast_update import CentralCriticDDPG, CentralCriticTD3

__all__ = ["ON_POLICY_REMOVED_FIELDS", "PRESETS", "REMOVED_FIELDS", "TRAINING_FIELDS", "AlgoPreset", "OnPolicyPreset",
           "applied_training", "make_action_noise", "make_model", "without_removed_fields"]

# SB3's DDPG / TD3 with the leaner, arithmetic-preserving train (policies.fast_update)
_ALGORITHMS: dict[str, type[TD3]] = {"DDPG": CentralCriticDDPG, "TD3": CentralCriticTD3}

# Keys of ``policy_kwargs`` that make_model sets itself; they cannot come through ``**policy_overrides``.
_RESERVED_POLICY_KWARGS = ("net_arch", "n_critics", "n_agents", "local_obs_dim", "output_init_scale",
                           "preactivation_penalty", "action_prior", "action_prior_scale")

REMOVED_FIELDS: dict[str, Any] = {
    "critic_layer_norm": False, "actor_learning_rate": None, "grad_clip_norm": None, "actor_average_tau": None,
    "action_noise_kind": "normal", "ou_theta": 0.15, "ou_dt": 1e-2, "n_steps": 1, "adam_fused": False,
    "fast_arithmetic": False, "attack_bonus": 0.0, "learning_rate_halflife": None,
}
"""Former :class:`AlgoPreset` fields, each with its default: a recorded preset (a snapshot's description, a run's
``config.json``) that holds one at that value reads as without it; any other value is refused
(:func:`without_removed_fields`)."""
ON_POLICY_REMOVED_FIELDS: dict[str, Any] = {"learning_rate_halflife": None}
"""Former :class:`OnPolicyPreset` fields, each with its default, read as :data:`REMOVED_FIELDS` are."""
TRAINING_FIELDS = ("zero_sum", "potential_shaping", "action_prior", "action_prior_scale")
"""Former :class:`AlgoPreset` fields that are now the training env's settings
(:class:`selfplay.teamview.training.TrainingConfig`): a recorded preset that holds them reads as without them."""


def _check_pos_int(name: str, value: Any) -> None:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _check_nonneg_int(name: str, value: Any) -> None:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 0:
        raise ValueError(f"{name} must be a non-negative int, got {value!r}")


def _check_hidden(name: str, value: Any) -> None:
    if not isinstance(value, tuple) or not all(
        isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= 1 for v in value
    ):
        raise ValueError(f"{name} must be a tuple of positive ints, got {value!r}")


@dataclass(frozen=True)
class AlgoPreset:
    """Hyper-parameters of one centralized-critic off-policy algorithm (validated on creation)."""

    name: str
    """Preset name, e.g. ``"maddpg"``."""
    algorithm: Literal["DDPG", "TD3"]
    """SB3 algorithm class to build: ``"DDPG"`` or ``"TD3"``."""
    actor_hidden: tuple[int, ...] = (256,)
    """Hidden layer sizes of the drone-level actor MLP."""
    critic_hidden: tuple[int, ...] = (512,)
    """Hidden layer sizes of each centralized Q-network."""
    learning_rate: float = 1e-3
    """Adam learning rate of the actor and the critic."""
    batch_size: int = 32
    """Minibatch size of each gradient step."""
    train_freq: int = 5
    """Run a training phase every this many env steps (per vectorized-env step)."""
    gradient_steps: int = 1
    """Gradient steps per training phase."""
    gamma: float = 0.95
    """Discount factor."""
    tau: float = 0.01
    """Polyak coefficient of the target-network soft update."""
    action_noise_sigma: float = 0.1
    """Standard deviation sigma of the Gaussian exploration noise added to every action entry."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions)."""
    learning_starts: int = 2000
    """Env steps of uniform random actions collected before the first gradient step."""
    n_critics: int = 1
    """Number of centralized Q-networks (1 for DDPG-style, 2 for twin critics)."""
    policy_delay: int = 1
    """Critic updates per actor (and target) update."""
    target_policy_noise: float = 0.0
    """Std of the target-policy smoothing noise (0 disables smoothing)."""
    target_noise_clip: float = 0.0
    """Absolute clip of the target-policy smoothing noise."""
    output_init_scale: float | None = 0.0
    """Initial range of the actor's last layer: None = PyTorch's default, 0 = zeros (actions start at 0, the flow field)."""
    preactivation_penalty: float = 0.1
    """Weight c of the actor's pre-tanh penalty c * mean(pre_tanh^2) (the original MADDPG code: 1e-3; see README)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty str, got {self.name!r}")
        if self.algorithm not in _ALGORITHMS:
            raise ValueError(f"algorithm must be one of {sorted(_ALGORITHMS)}, got {self.algorithm!r}")
        _check_hidden("actor_hidden", self.actor_hidden)
        _check_hidden("critic_hidden", self.critic_hidden)
        if not (isinstance(self.learning_rate, numbers.Real) and self.learning_rate > 0):
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate!r}")
        for field_name in ("batch_size", "train_freq", "gradient_steps", "buffer_size", "n_critics", "policy_delay"):
            _check_pos_int(field_name, getattr(self, field_name))
        _check_nonneg_int("learning_starts", self.learning_starts)
        if not (isinstance(self.gamma, numbers.Real) and 0.0 <= self.gamma <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        if not (isinstance(self.tau, numbers.Real) and 0.0 < self.tau <= 1.0):
            raise ValueError(f"tau must be in (0, 1], got {self.tau!r}")
        if self.output_init_scale is not None and not (
                isinstance(self.output_init_scale, numbers.Real) and self.output_init_scale >= 0.0):
            raise ValueError(f"output_init_scale must be None or >= 0, got {self.output_init_scale!r}")
        for field_name in ("action_noise_sigma", "target_policy_noise", "target_noise_clip", "preactivation_penalty"):
            value = getattr(self, field_name)
            if not (isinstance(value, numbers.Real) and value >= 0.0):
                raise ValueError(f"{field_name} must be >= 0, got {value!r}")
        if self.algorithm == "DDPG":
            # SB3's DDPG hard-wires policy_delay=1 and zero target smoothing (noise clipped to 0).
            if self.policy_delay != 1:
                raise ValueError(f"policy_delay must be 1 for algorithm 'DDPG', got {self.policy_delay!r}")
            if self.target_policy_noise != 0.0:
                raise ValueError(
                    f"target_policy_noise must be 0 for algorithm 'DDPG', got {self.target_policy_noise!r}"
                )
            if self.target_noise_clip != 0.0:
                raise ValueError(f"target_noise_clip must be 0 for algorithm 'DDPG', got {self.target_noise_clip!r}")

    @property
    def algo_class(self) -> type[TD3]:
        """The algorithm class: :class:`~policies.fast_update.CentralCriticDDPG` or
        :class:`~policies.fast_update.CentralCriticTD3` (SB3's DDPG / TD3 with the leaner ``train``)."""
        return _ALGORITHMS[self.algorithm]

    def net_arch(self) -> dict[str, list[int]]:
        """``net_arch`` in SB3 convention for :class:`CentralCriticTD3Policy`."""
        return dict(pi=list(self.actor_hidden), qf=list(self.critic_hidden))


@dataclass(frozen=True)
class OnPolicyPreset:
    """Hyper-parameters of the centralized-value PPO learner, MAPPO (validated on creation)."""

    name: str
    """Preset name, e.g. ``"mappo"``."""
    algorithm: Literal["PPO"] = "PPO"
    """SB3 algorithm class to build: ``"PPO"``."""
    actor_hidden: tuple[int, ...] = (256,)
    """Hidden layer sizes of the drone-level actor MLP (the mean of the Gaussian)."""
    critic_hidden: tuple[int, ...] = (512,)
    """Hidden layer sizes of the centralized value MLP."""
    learning_rate: float = 5e-4
    """Adam learning rate of the actor and the value (MAPPO's)."""
    n_steps: int = 300
    """Env steps per arena in a round's rollout (a league round trains on ``episodes_per_round`` times this)."""
    batch_size: int = 50
    """Minibatch size of each gradient step."""
    n_epochs: int = 10
    """Passes over a rollout per update."""
    gamma: float = 0.95
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    clip_range: float = 0.2
    """PPO's probability-ratio clip."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    log_std_init: float = math.log(0.1)
    """Initial log standard deviation of each action entry (0.1: the MADDPG presets' exploration noise)."""
    output_init_scale: float | None = 0.0
    """Initial range of the actor's last layer: None = PyTorch's default, 0 = zeros (the mean starts at action 0)."""
    action_noise_sigma: float = 0.1
    """Std of the Gaussian action noise the league evaluates with by default (the MADDPG presets' value, so every
    learner is judged alike; training explores with the learned standard deviation)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty str, got {self.name!r}")
        if self.algorithm != "PPO":
            raise ValueError(f"algorithm must be 'PPO', got {self.algorithm!r}")
        _check_hidden("actor_hidden", self.actor_hidden)
        _check_hidden("critic_hidden", self.critic_hidden)
        for field_name in ("n_steps", "batch_size", "n_epochs"):
            _check_pos_int(field_name, getattr(self, field_name))
        for field_name in ("learning_rate", "clip_range", "max_grad_norm"):
            value = getattr(self, field_name)
            if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
                    and value > 0):
                raise ValueError(f"{field_name} must be a finite number > 0, got {value!r}")
        for field_name in ("gamma", "gae_lambda"):
            value = getattr(self, field_name)
            if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and 0.0 <= value <= 1.0):
                raise ValueError(f"{field_name} must be in [0, 1], got {value!r}")
        for field_name in ("ent_coef", "vf_coef", "action_noise_sigma"):
            value = getattr(self, field_name)
            if not (isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
                    and value >= 0):
                raise ValueError(f"{field_name} must be a finite number >= 0, got {value!r}")
        if not (isinstance(self.log_std_init, numbers.Real) and not isinstance(self.log_std_init, bool)
                and math.isfinite(self.log_std_init)):
            raise ValueError(f"log_std_init must be a finite number, got {self.log_std_init!r}")
        if self.output_init_scale is not None and not (
                isinstance(self.output_init_scale, numbers.Real) and self.output_init_scale >= 0.0):
            raise ValueError(f"output_init_scale must be None or >= 0, got {self.output_init_scale!r}")

    @property
    def algo_class(self) -> type[PPO]:
        """SB3's :class:`~stable_baselines3.PPO`."""
        return PPO

    def net_arch(self) -> dict[str, list[int]]:
        """``net_arch`` in SB3 convention for :class:`~policies.central_value.CentralValuePPOPolicy`."""
        return dict(pi=list(self.actor_hidden), vf=list(self.critic_hidden))


PRESETS: dict[str, AlgoPreset | OnPolicyPreset] = {
    "maddpg": AlgoPreset(
        name="maddpg",
        algorithm="DDPG",
        n_critics=1,
        policy_delay=1,
        target_policy_noise=0.0,
        target_noise_clip=0.0,
    ),
    "matd3": AlgoPreset(
        name="matd3",
        algorithm="TD3",
        n_critics=2,
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
    ),
    "mappo": OnPolicyPreset(name="mappo"),
}


def _resolve_preset(preset: str | AlgoPreset | OnPolicyPreset) -> AlgoPreset | OnPolicyPreset:
    if isinstance(preset, (AlgoPreset, OnPolicyPreset)):
        return preset
    if isinstance(preset, str):
        try:
            return PRESETS[preset]
        except KeyError:
            raise ValueError(f"unknown preset {preset!r}; known presets: {sorted(PRESETS)}") from None
    raise ValueError(f"preset must be a preset name, an AlgoPreset or an OnPolicyPreset, got {preset!r}")


def without_removed_fields(values: dict[str, Any], where: str = "preset") -> dict[str, Any]:
    """A recorded preset's field values without the :data:`REMOVED_FIELDS` that hold their default.

    :data:`TRAINING_FIELDS` are dropped whatever their value (they live in the training env's config now). A record
    of an :class:`OnPolicyPreset` (``algorithm`` ``PPO``) is checked against :data:`ON_POLICY_REMOVED_FIELDS`.

    :raises ValueError: naming ``where`` and the field when a removed field holds another value (an option
        that was switched on, which this code no longer has).
    """
    if values.get("algorithm") == "PPO":
        return drop_removed_options(values, ON_POLICY_REMOVED_FIELDS, where)
    return drop_removed_options({k: v for k, v in values.items() if k not in TRAINING_FIELDS}, REMOVED_FIELDS, where)


def make_action_noise(spec: AlgoPreset, action_dim: int) -> ActionNoise:
    """The preset's Gaussian exploration noise for a flat action of ``action_dim`` entries."""
    mean = np.zeros(action_dim, dtype=np.float64)
    sigma = np.full(action_dim, spec.action_noise_sigma, dtype=np.float64)
    return NormalActionNoise(mean=mean, sigma=sigma)


def _env_layers(env: Any):
    """Each layer of an env stack, outermost first: SB3 vector-env wrappers, a one-env ``DummyVecEnv``'s env,
    Gymnasium wrappers, down to the base env."""
    seen = 0
    while env is not None and seen < 64:
        yield env
        seen += 1
        if hasattr(env, "venv"):
            env = env.venv
        elif hasattr(env, "envs") and len(getattr(env, "envs", ())) >= 1:
            env = env.envs[0]
        elif hasattr(env, "env"):
            env = env.env
        else:
            return


def applied_training(env: Any) -> dict[str, Any]:
    """What an env stack applies to the learner's task: ``action_prior`` and ``action_prior_scale`` (a prior's
    wrapper, :class:`selfplay.teamview.action_prior.PriorActionEnv`), ``zero_sum``, ``potential_shaping`` and
    ``shaping_gamma`` (the team view's own settings); an env without them applies none."""
    applied: dict[str, Any] = {"action_prior": None, "action_prior_scale": 1.0, "zero_sum": False,
                               "potential_shaping": False, "shaping_gamma": None}
    for layer in _env_layers(env):
        if applied["action_prior"] is None and getattr(layer, "action_prior", None) is not None and \
                not isinstance(layer, BasePolicy):
            applied["action_prior"] = layer.action_prior
            applied["action_prior_scale"] = float(getattr(layer, "action_prior_scale", 1.0))
        if hasattr(layer, "shaping_gamma") and hasattr(layer, "zero_sum"):
            applied["zero_sum"] = bool(layer.zero_sum)
            applied["shaping_gamma"] = layer.shaping_gamma
            applied["potential_shaping"] = layer.shaping_gamma is not None
    return applied


def make_model(
    preset: str | AlgoPreset | OnPolicyPreset,
    env: GymEnv,
    *,
    n_agents: int | None = None,
    local_obs_dim: int | None = None,
    seed: int | None = None,
    device: str = "cpu",
    tensorboard_log: str | None = None,
    overrides: dict[str, Any] | None = None,
    training: Any = None,
    **policy_overrides: Any,
) -> TD3 | PPO:
    """Build an SB3 DDPG/TD3 model with :class:`CentralCriticTD3Policy`, or (an :class:`OnPolicyPreset`) an SB3
    PPO model with :class:`~policies.central_value.CentralValuePPOPolicy`, from a preset.

    :param preset: a name in :data:`PRESETS` (``"maddpg"``, ``"matd3"``, ``"mappo"``), an :class:`AlgoPreset` or
        an :class:`OnPolicyPreset`.
    :param env: the team environment (gymnasium Env or SB3 VecEnv) with the flat layout
        ``[local_0 .. local_{n-1}, global_state]`` observation and ``[-1, 1]^(n*A)`` action.
    :param n_agents: number of drones ``n``; ``None``: the env's :class:`~policies.central_critic.TeamObservationSpace`
        carries it.
    :param local_obs_dim: local observation length ``L`` per drone; ``None``: from the env's space.
    :param seed: seed of the SB3 model (networks, noise, env).
    :param device: torch device.
    :param tensorboard_log: tensorboard log folder, or ``None``.
    :param overrides: keyword overrides; keys that are fields of the preset replace the preset's
        value (e.g. ``{"batch_size": 8, "learning_starts": 10}``), any other key is passed to the
        SB3 algorithm constructor as is (e.g. ``{"verbose": 1}``).
    :param training: the training settings the caller means the env to apply (a
        :class:`selfplay.teamview.training.TrainingConfig` or a mapping of its fields), checked against what the
        env does apply (:func:`applied_training`); ``None``: no check. The policy's action prior always comes from
        the env, so a model cannot train one task and play another.
    :param policy_overrides: ``actor_hidden=(16,)`` / ``critic_hidden=(32,)`` override the preset's
        hidden sizes; anything else goes into ``policy_kwargs`` (e.g. ``share_actor_weights=False``,
        ``critic_uses_local_obs=False``, ``activation_fn=nn.Tanh``).
    :return: the model (a :class:`~stable_baselines3.TD3`, which :class:`~stable_baselines3.DDPG` subclasses, or a
        :class:`~stable_baselines3.PPO`).
    :raises ValueError: on an unknown preset name, a bad preset value, a reserved policy keyword, a
        :data:`REMOVED_FIELDS` field switched on, a ``training`` field the env does not apply (named), or an env
        that shapes with another discount than ``gamma``.
    """
    spec = _resolve_preset(preset)
    field_names = {f.name for f in dataclasses.fields(spec)}

    preset_changes: dict[str, Any] = {}
    algo_extra: dict[str, Any] = {}
    given = dict(overrides or {})
    removed = ON_POLICY_REMOVED_FIELDS if isinstance(spec, OnPolicyPreset) else REMOVED_FIELDS
    given = drop_removed_options({k: v for k, v in given.items() if k not in TRAINING_FIELDS}, removed, "overrides")
    for key, value in given.items():
        (preset_changes if key in field_names else algo_extra)[key] = value
    for key in ("actor_hidden", "critic_hidden"):
        if key in policy_overrides:
            value = policy_overrides.pop(key)
            preset_changes[key] = tuple(value) if isinstance(value, list) else value
    for key in _RESERVED_POLICY_KWARGS:
        if key in policy_overrides:
            raise ValueError(
                f"{key} cannot be passed as a policy override; use the make_model arguments "
                "(n_agents, local_obs_dim) or the preset fields (actor_hidden, critic_hidden, n_critics)"
            )
    if preset_changes:
        spec = dataclasses.replace(spec, **preset_changes)

    applied = applied_training(env)
    if training is not None:
        wanted = training.to_dict() if hasattr(training, "to_dict") else dict(training)
        for key, value in wanted.items():
            if key not in applied:
                raise ValueError(f"training field {key!r} is not a training setting; known: {', '.join(applied)}")
            if applied[key] != value:
                raise ValueError(f"training field {key}={value!r} is not what the env applies ({key}="
                                 f"{applied[key]!r}): build the env with "
                                 "selfplay.teamview.training.make_training_env from the same settings")
    if applied["shaping_gamma"] is not None and applied["shaping_gamma"] != spec.gamma:
        raise ValueError(f"gamma={spec.gamma!r} differs from the discount the env shapes with "
                         f"({applied['shaping_gamma']!r}): the shaped task's optimal policy is the one of its own gamma")
    action_space = env.action_space
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"env.action_space must be a flat 1-D Box, got {action_space!r}")
    action_dim = int(action_space.shape[0])
    if isinstance(spec, OnPolicyPreset):
        return _make_on_policy_model(spec, env, applied, n_agents, local_obs_dim, seed, device, tensorboard_log,
                                     algo_extra, policy_overrides)
    action_noise = make_action_noise(spec, action_dim)

    # the layout only when given: otherwise the env's TeamObservationSpace carries it
    policy_kwargs: dict[str, Any] = {key: value for key, value in (("n_agents", n_agents),
                                                                   ("local_obs_dim", local_obs_dim)) if value is not None}
    policy_kwargs.update(
        net_arch=spec.net_arch(),
        n_critics=spec.n_critics,
        # Adam's multi-tensor path: the same update as the default one, fewer small ops
        optimizer_kwargs={"foreach": True},
    )
    if spec.output_init_scale is not None:
        policy_kwargs["output_init_scale"] = spec.output_init_scale
    if spec.preactivation_penalty:
        policy_kwargs["preactivation_penalty"] = spec.preactivation_penalty
    prior, prior_scale = applied["action_prior"], applied["action_prior_scale"]
    if prior is not None:
        policy_kwargs["action_prior"] = prior
    if prior_scale != 1.0:
        policy_kwargs["action_prior_scale"] = prior_scale
    policy_kwargs.update(policy_overrides)

    algo_kwargs: dict[str, Any] = dict(
        learning_rate=spec.learning_rate,
        buffer_size=spec.buffer_size,
        learning_starts=spec.learning_starts,
        batch_size=spec.batch_size,
        tau=spec.tau,
        gamma=spec.gamma,
        train_freq=(spec.train_freq, "step"),
        gradient_steps=spec.gradient_steps,
        action_noise=action_noise,
        policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log,
        seed=seed,
        device=device,
    )
    if spec.algorithm == "TD3":
        algo_kwargs.update(
            policy_delay=spec.policy_delay,
            target_policy_noise=spec.target_policy_noise,
            target_noise_clip=spec.target_noise_clip,
        )
    algo_kwargs.update(algo_extra)
    return spec.algo_class(CentralCriticTD3Policy, env, **algo_kwargs)


def _make_on_policy_model(spec: OnPolicyPreset, env: GymEnv, applied: dict[str, Any], n_agents: int | None,
                          local_obs_dim: int | None, seed: int | None, device: str, tensorboard_log: str | None,
                          algo_extra: dict[str, Any], policy_overrides: dict[str, Any]) -> PPO:
    """:func:`make_model` for an :class:`OnPolicyPreset`: SB3's PPO with the centralized-value policy."""
    policy_kwargs: dict[str, Any] = {key: value for key, value in (("n_agents", n_agents),
                                                                   ("local_obs_dim", local_obs_dim)) if value is not None}
    policy_kwargs.update(net_arch=spec.net_arch(), log_std_init=spec.log_std_init,
                         output_init_scale=spec.output_init_scale, optimizer_kwargs={"foreach": True})
    if applied["action_prior"] is not None:
        policy_kwargs["action_prior"] = applied["action_prior"]
    if applied["action_prior_scale"] != 1.0:
        policy_kwargs["action_prior_scale"] = applied["action_prior_scale"]
    policy_kwargs.update(policy_overrides)
    algo_kwargs: dict[str, Any] = dict(
        learning_rate=spec.learning_rate, n_steps=spec.n_steps, batch_size=spec.batch_size, n_epochs=spec.n_epochs,
        gamma=spec.gamma, gae_lambda=spec.gae_lambda, clip_range=spec.clip_range, ent_coef=spec.ent_coef,
        vf_coef=spec.vf_coef, max_grad_norm=spec.max_grad_norm, policy_kwargs=policy_kwargs,
        tensorboard_log=tensorboard_log, seed=seed, device=device,
    )
    algo_kwargs.update(algo_extra)
    return PPO(CentralValuePPOPolicy, env, **algo_kwargs)
