"""A team's training env: the task the learner trains on, built in one place.

The league, :func:`selfplay.train_team` and the benchmarks build a team's training env with
:func:`make_training_env` from a :class:`TrainingConfig`, so what trains and what plays cannot drift apart.
The reported reward never changes: these settings only shape what the learner is paid in training
(``docs/design.md#learner``).

=====================  ===================================================================================
``action_prior``       ``None`` or a scripted prior (``"intercept"``): the team flies
                       ``clip(prior + action_prior_scale * action, -1, 1)``
                       (:class:`~selfplay.teamview.action_prior.PriorActionEnv`); the policy records it, so its
                       snapshots fly it the same way
``action_prior_scale`` the residual's authority over the prior (needs ``action_prior``)
``zero_sum``           train on the margin: own team reward minus the enemy's
``potential_shaping``  train on the potential-shaped reward (``r + γ Φ(s') − Φ(s)``, γ the learner's discount;
                       the optimal policy is unchanged)
=====================  ===================================================================================
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping

from stable_baselines3.common.vec_env import VecMonitor

from envs.config import UAVConfig
from policies.central_critic import ACTION_PRIORS
from selfplay import scenarios
from selfplay.teamview.action_prior import PriorActionEnv, PriorActionVecEnv
from selfplay.teamview.team_env import TeamEnv
from selfplay.teamview.team_vec_env import TeamVecEnv

__all__ = ["TrainingConfig", "make_training_env", "training_config"]


@dataclass(frozen=True)
class TrainingConfig:
    """How a team's training env turns the game into the learner's task (validated on creation)."""

    action_prior: str | None = None
    """``None`` or the scripted prior the actor learns a residual over (``"intercept"``, the drones only)."""
    action_prior_scale: float = 1.0
    """The residual's authority over the prior: the team flies ``clip(prior + scale * action, -1, 1)``."""
    zero_sum: bool = False
    """Train on own team reward minus the enemy's."""
    potential_shaping: bool = True
    """Train on the potential-shaped team reward (needs a discount < 1 and a scenario with a shaping level)."""

    def __post_init__(self) -> None:
        if self.action_prior is not None and self.action_prior not in ACTION_PRIORS:
            raise ValueError(f"action_prior must be None or one of {ACTION_PRIORS}, got {self.action_prior!r}")
        scale = self.action_prior_scale
        if not (isinstance(scale, numbers.Real) and not isinstance(scale, bool) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"action_prior_scale must be a finite number > 0, got {scale!r}")
        if self.action_prior is None and scale != 1.0:
            raise ValueError(f"action_prior_scale={scale!r} needs an action_prior (without one the scale is 1)")
        for name in ("zero_sum", "potential_shaping"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def training_config(scenario: str | scenarios.Scenario = scenarios.DEFAULT_SCENARIO,
                    overrides: Mapping[str, Any] | None = None) -> TrainingConfig:
    """The training settings of a scenario: its defaults (:attr:`~selfplay.scenarios.Scenario.training_defaults`;
    the drones: the residual over ``intercept`` at a quarter of the authority, zero-sum), then ``overrides``. A
    default ``action_prior_scale`` is dropped where the overrides remove the prior; a scenario without a shaping
    level trains unshaped unless the overrides say otherwise.

    :raises ValueError: for an unknown field or a bad value, naming it.
    """
    scenario = scenarios.get(scenario)
    overrides = dict(overrides or {})
    fields = {f.name for f in dataclasses.fields(TrainingConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown training field(s) {', '.join(unknown)}; valid: {', '.join(sorted(fields))}")
    defaults = dict(scenario.training_defaults)
    if overrides.get("action_prior", defaults.get("action_prior")) is None:
        defaults.pop("action_prior_scale", None)  # a residual's scale means nothing without its prior
    if "potential_shaping" not in overrides and not scenario.defines_shaping:
        defaults["potential_shaping"] = False
    settings = TrainingConfig(**{**defaults, **overrides})
    if settings.action_prior is not None and scenario.name != scenarios.DEFAULT_SCENARIO:
        raise ValueError(f"action_prior={settings.action_prior} flies drones: it needs "
                         f"{scenarios.DEFAULT_SCENARIO!r}, not {scenario.name!r}")
    return settings


def make_training_env(team: str, training: TrainingConfig, *, gamma: float,
                      scenario: str | scenarios.Scenario = scenarios.DEFAULT_SCENARIO, env_config: Any = None,
                      n_envs: int = 1, opponent: Any = "idle"):
    """The training env of ``team``: a :class:`~selfplay.teamview.team_env.TeamEnv` (SB3 wraps it in ``Monitor``
    and a one-env vector env) or, with ``n_envs`` > 1 (the drones only), a
    :class:`~selfplay.teamview.team_vec_env.TeamVecEnv` of that many arenas in SB3's ``VecMonitor``; under the
    prior's wrapper where ``training`` has one.

    :param gamma: the learner's discount (the shaping potential's γ).
    :param env_config: a :class:`~envs.config.UAVConfig` (the drones) or the scenario env's keywords.
    :raises ValueError: for shaping with ``gamma`` >= 1, arenas in a scenario without the batched env, or a bad
        env config.
    """
    scenario = scenarios.get(scenario)
    if not isinstance(training, TrainingConfig):
        raise ValueError(f"training must be a TrainingConfig, got {training!r}")
    if training.potential_shaping and not (isinstance(gamma, numbers.Real) and 0.0 <= gamma < 1.0):
        raise ValueError(f"potential_shaping needs a discount gamma in [0, 1), got {gamma!r}")
    shaping = float(gamma) if training.potential_shaping else None
    uav = scenario.name == scenarios.DEFAULT_SCENARIO
    if n_envs != 1:
        if not uav:
            raise ValueError(f"n_envs > 1 needs the batched env, which only {scenarios.DEFAULT_SCENARIO!r} has")
        config = env_config if isinstance(env_config, UAVConfig) else UAVConfig.from_dict(dict(env_config or {}))
        venv = TeamVecEnv(team, opponent, num_envs=n_envs, config=config, shaping_gamma=shaping,
                          zero_sum=training.zero_sum)
        if training.action_prior is not None:
            venv = PriorActionVecEnv(venv, training.action_prior, scale=training.action_prior_scale)
        return VecMonitor(venv)
    if uav:
        config = env_config if isinstance(env_config, UAVConfig) else UAVConfig.from_dict(dict(env_config or {}))
        env = TeamEnv(team, opponent, config=config, shaping_gamma=shaping, zero_sum=training.zero_sum)
    else:
        env = TeamEnv(team, opponent, scenario=scenario, shaping_gamma=shaping, zero_sum=training.zero_sum,
                      **dict(env_config or {}))
    if training.action_prior is None:
        return env
    return PriorActionEnv(env, training.action_prior, scale=training.action_prior_scale)
