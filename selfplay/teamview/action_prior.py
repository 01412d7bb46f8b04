"""A scripted prior under the learner: the team env flies ``clip(prior(obs) + action, -1, 1)``.

Residual policy learning (Silver et al. 2018, "Residual Policy Learning"; Johannink et al. 2019): the
learner's action is an offset over a hand-written controller, so an actor that starts at action 0 (the
presets' residual initialisation) starts at the controller instead of the bare flow field. The UAV action is
already an offset over the flow field (docs/environment.md#action-and-constraints); a prior adds a second scripted layer between the two.

:class:`PriorActionEnv` wraps a :class:`~selfplay.teamview.team_env.TeamEnv` (same spaces; the reward, the
observation and the opponent are the env's own), :class:`PriorActionVecEnv` a
:class:`~selfplay.teamview.team_vec_env.TeamVecEnv` (one prior memory per arena, forgotten at each arena's
auto-reset, whose observation is a new episode's), and :class:`~selfplay.teamview.opponents.PriorTeam` plays a
policy trained in it with the same prior. The prior is told the joint action the env flew (its memory is the
drones' last offsets), so training and play compute it alike.

The only prior is ``intercept`` (:class:`~selfplay.teamview.opponents.InterceptTeam`). A policy records its prior
(``CentralCriticTD3Policy(action_prior=...)``, read by :func:`policies.presets.make_model` from the env), so its
snapshots and :class:`~selfplay.teamview.opponents.FrozenPolicy` fly it over the same prior; the league's
``--training action_prior=intercept`` trains that way (:mod:`selfplay.teamview.training`).
``action_prior_scale`` (default 1) scales the residual: ``clip(prior + scale * action,
-1, 1)``, a smaller authority over the prior.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from envs.config import UAVConfig
from policies.central_critic import ACTION_PRIORS
from selfplay.teamview.opponents import PriorTeam, make_prior

__all__ = ["ACTION_PRIORS", "PriorActionEnv", "PriorActionVecEnv", "PriorTeam", "make_prior"]


class PriorActionEnv(gym.Wrapper):
    """``env`` with the prior's action added under the learner's (module docstring).

    :param env: a team env whose observation the prior reads (the ``extended`` UAV observation).
    :param prior: a prior name of :data:`ACTION_PRIORS`.
    :param config: the env's scenario (default: ``env.config``).
    :param scale: the residual's factor, ``clip(prior + scale * action, -1, 1)`` (the policy's
        ``action_prior_scale``; default 1).
    """

    def __init__(self, env: gym.Env, prior: str, config: UAVConfig | None = None, scale: float = 1.0):
        super().__init__(env)
        self.prior_name = self.action_prior = prior  # action_prior(_scale): what the env applies, for make_model
        self.action_prior_scale = float(scale)
        self.prior = make_prior(prior, config if config is not None else env.unwrapped.config, scale)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray):
        if self._obs is None:
            raise RuntimeError("reset the env before step")
        total = self.prior.over(self._obs, action)  # float32, as a policy's action
        obs, reward, terminated, truncated, info = self.env.step(total)
        self._obs = obs
        return obs, reward, terminated, truncated, info


class PriorActionVecEnv(VecEnvWrapper):
    """A vectorized team view with the prior's action added under the learner's, arena by arena: the batched
    :class:`PriorActionEnv` (module docstring). The prior reads every arena's last observation, so an arena
    that auto-reset (its observation a new episode's, steps-left fraction 1) starts its prior afresh.

    :param venv: a :class:`~selfplay.teamview.team_vec_env.TeamVecEnv` (or a wrapper of one) with the
        ``extended`` UAV observation.
    :param prior: a prior name of :data:`ACTION_PRIORS`.
    :param config: the env's scenario (default: ``venv.unwrapped.config``).
    :param scale: the residual's factor, as :class:`PriorActionEnv`'s.
    """

    def __init__(self, venv: VecEnv, prior: str, config: UAVConfig | None = None, scale: float = 1.0):
        super().__init__(venv)
        self.prior_name = self.action_prior = prior  # action_prior(_scale): what the env applies, for make_model
        self.action_prior_scale = float(scale)
        self.prior = make_prior(prior, config if config is not None else venv.unwrapped.config, scale)
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("reset the env before step")
        self.venv.step_async(self.prior.over(self._obs, actions))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos
