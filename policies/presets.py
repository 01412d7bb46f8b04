"""Named algorithm presets (MADDPG / MATD3) and a factory that builds the SB3 model.

Both presets use the spec's hyper-parameters: actor with one hidden layer of 256, critic with one
hidden layer of 512, learning rate 1e-3, batch 32, one gradient step every 5 env steps (Table 2),
gamma 0.95, tau 0.01, Gaussian exploration noise sigma 0.1 and a 1e6 replay buffer (SPEC §8 [chosen]).
Chosen with ``benchmarks/bench_learning.py`` (README, "Learning"): the actor's last layer starts at zero,
so a new team flies the pure flow field (action 0); the actor loss carries the pre-tanh penalty
``0.1 * mean(pre_tanh^2)``, which keeps the actions out of tanh's saturated ends; 2,000 warm-up steps of
random actions fill the buffer before the first update; the team view trains on the potential-shaped
team reward (``potential_shaping``: the distance term becomes progress, the optimal policy unchanged).
Zero-sum training (``zero_sum``) is an option, off by default (README, "Learning").

* ``maddpg``: SB3 :class:`~stable_baselines3.DDPG` (one critic, no delay, no target smoothing).
* ``matd3``: SB3 :class:`~stable_baselines3.TD3` (twin critics, policy delay 2, target smoothing 0.2 / 0.5).

Example::

    model = make_model("matd3", env, n_agents=4, local_obs_dim=L, seed=0)
    model.learn(10_000)
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.type_aliases import GymEnv

from envs.rewards import check_attack_bonus
from policies.central_critic import CentralCriticTD3Policy, check_action_prior, drop_removed_options
from policies.fast_update import CentralCriticDDPG, CentralCriticTD3

__all__ = ["PRESETS", "REMOVED_FIELDS", "AlgoPreset", "make_action_noise", "make_model", "without_removed_fields"]

# SB3's DDPG / TD3 with the leaner, arithmetic-preserving train (policies.fast_update)
_ALGORITHMS: dict[str, type[TD3]] = {"DDPG": CentralCriticDDPG, "TD3": CentralCriticTD3}

# Keys of ``policy_kwargs`` that make_model sets itself; they cannot come through ``**policy_overrides``.
_RESERVED_POLICY_KWARGS = ("net_arch", "n_critics", "n_agents", "local_obs_dim", "output_init_scale",
                           "preactivation_penalty", "action_prior", "action_prior_scale")

REMOVED_FIELDS: dict[str, Any] = {
    "critic_layer_norm": False, "actor_learning_rate": None, "grad_clip_norm": None, "actor_average_tau": None,
    "action_noise_kind": "normal", "ou_theta": 0.15, "ou_dt": 1e-2, "n_steps": 1, "adam_fused": False,
    "fast_arithmetic": False,
}
"""Former :class:`AlgoPreset` fields, each with its default: a recorded preset (a snapshot's description, a run's
``config.json``) that holds one at that value reads as without it; any other value is refused
(:func:`without_removed_fields`)."""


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
    zero_sum: bool = False
    """Train on the margin (own team reward minus the enemy's, ``TeamEnv(zero_sum=True)``); the league applies it."""
    attack_bonus: float = 0.0
    """Training reward only: the own drones' hits pay ``(1 + attack_bonus) r_hit`` (``TeamEnv(attack_bonus=...)``;
    the UAVs only; the paper's reward is still what is reported); the league applies it."""
    potential_shaping: bool = True
    """Train on the potential-shaped team reward (``TeamEnv(shaping_gamma=gamma)``); the league applies it."""
    action_prior: str | None = None
    """None, or a scripted prior the actor learns a residual over (``policies.central_critic.ACTION_PRIORS``:
    ``"intercept"``); the team then flies ``clip(prior + actor, -1, 1)`` in training and play (README, "Learning")."""
    action_prior_scale: float = 1.0
    """The residual's authority over the prior: the team flies ``clip(prior + scale * actor, -1, 1)`` (needs
    ``action_prior``; 1: the plain residual)."""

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
        for field_name in ("potential_shaping", "zero_sum"):
            if not isinstance(getattr(self, field_name), bool):
                raise ValueError(f"{field_name} must be a bool, got {getattr(self, field_name)!r}")
        if self.potential_shaping and self.gamma >= 1.0:
            raise ValueError(f"potential_shaping needs gamma < 1, got gamma={self.gamma!r}")
        check_action_prior(self.action_prior, self.action_prior_scale)
        check_attack_bonus(self.attack_bonus)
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


PRESETS: dict[str, AlgoPreset] = {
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
}


def _resolve_preset(preset: str | AlgoPreset) -> AlgoPreset:
    if isinstance(preset, AlgoPreset):
        return preset
    if isinstance(preset, str):
        try:
            return PRESETS[preset]
        except KeyError:
            raise ValueError(f"unknown preset {preset!r}; known presets: {sorted(PRESETS)}") from None
    raise ValueError(f"preset must be a preset name or an AlgoPreset, got {preset!r}")


def without_removed_fields(values: dict[str, Any], where: str = "preset") -> dict[str, Any]:
    """A recorded preset's field values without the :data:`REMOVED_FIELDS` that hold their default.

    :raises ValueError: naming ``where`` and the field when a removed field holds another value (an option
        that was switched on, which this code no longer has).
    """
    return drop_removed_options(values, REMOVED_FIELDS, where)


def make_action_noise(spec: AlgoPreset, action_dim: int) -> ActionNoise:
    """The preset's Gaussian exploration noise for a flat action of ``action_dim`` entries."""
    mean = np.zeros(action_dim, dtype=np.float64)
    sigma = np.full(action_dim, spec.action_noise_sigma, dtype=np.float64)
    return NormalActionNoise(mean=mean, sigma=sigma)


def make_model(
    preset: str | AlgoPreset,
    env: GymEnv,
    *,
    n_agents: int | None = None,
    local_obs_dim: int | None = None,
    seed: int | None = None,
    device: str = "cpu",
    tensorboard_log: str | None = None,
    overrides: dict[str, Any] | None = None,
    **policy_overrides: Any,
) -> TD3:
    """Build an SB3 DDPG/TD3 model with :class:`CentralCriticTD3Policy` from a preset.

    :param preset: a name in :data:`PRESETS` (``"maddpg"``, ``"matd3"``) or an :class:`AlgoPreset`.
    :param env: the team environment (gymnasium Env or SB3 VecEnv) with the flat layout
        ``[local_0 .. local_{n-1}, global_state]`` observation and ``[-1, 1]^(n*A)`` action.
    :param n_agents: number of drones ``n``; ``None``: the env's :class:`~policies.central_critic.TeamObservationSpace`
        carries it.
    :param local_obs_dim: local observation length ``L`` per drone; ``None``: from the env's space.
    :param seed: seed of the SB3 model (networks, noise, env).
    :param device: torch device.
    :param tensorboard_log: tensorboard log folder, or ``None``.
    :param overrides: keyword overrides; keys that are :class:`AlgoPreset` fields replace the preset's
        value (e.g. ``{"batch_size": 8, "learning_starts": 10}``), any other key is passed to the
        SB3 algorithm constructor as is (e.g. ``{"verbose": 1}``).
    :param policy_overrides: ``actor_hidden=(16,)`` / ``critic_hidden=(32,)`` override the preset's
        hidden sizes; anything else goes into ``policy_kwargs`` (e.g. ``share_actor_weights=False``,
        ``critic_uses_local_obs=False``, ``activation_fn=nn.Tanh``).
    :return: the model (a :class:`~stable_baselines3.TD3`; :class:`~stable_baselines3.DDPG` subclasses it).
    :raises ValueError: on an unknown preset name, a bad preset value, a reserved policy keyword or a
        :data:`REMOVED_FIELDS` field switched on.
    """
    spec = _resolve_preset(preset)
    field_names = {f.name for f in dataclasses.fields(AlgoPreset)}

    preset_changes: dict[str, Any] = {}
    algo_extra: dict[str, Any] = {}
    for key, value in without_removed_fields(dict(overrides or {}), "overrides").items():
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

    action_space = env.action_space
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"env.action_space must be a flat 1-D Box, got {action_space!r}")
    action_dim = int(action_space.shape[0])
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
    if spec.action_prior is not None:
        policy_kwargs["action_prior"] = spec.action_prior
    if spec.action_prior_scale != 1.0:
        policy_kwargs["action_prior_scale"] = spec.action_prior_scale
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
