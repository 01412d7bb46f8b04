"""A scripted prior under the learner: the team env flies ``clip(prior(obs) + action, -1, 1)``.

Residual policy learning (Silver et al. 2018, "Residual Policy Learning"; Johannink et al. 2019): the
learner's action is an offset over a hand-written controller, so an actor that starts at action 0 (the
presets' residual initialisation) starts at the controller instead of the bare flow field. The UAV action is
already an offset over the flow field (SPEC §4); a prior adds a second scripted layer between the two.

:class:`PriorActionEnv` wraps a :class:`~selfplay.teamview.team_env.TeamEnv` (same spaces; the reward, the
observation and the opponent are the env's own), and :class:`~selfplay.teamview.opponents.PriorTeam` plays a
policy trained in it with the same prior. The prior is told the joint action the env flew (its memory is the
drones' last offsets), so training and play compute it alike.

The only prior is ``intercept`` (:class:`~selfplay.teamview.opponents.InterceptTeam`); ``benchmarks/bench_learning.py
--action-prior intercept`` uses it (README, "Learning").
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs.config import UAVConfig
from selfplay.teamview.opponents import InterceptTeam, PriorTeam

ACTION_PRIORS = ("intercept",)
"""The scripted priors a learner can fly over."""


def make_prior(name: str, config: UAVConfig) -> InterceptTeam:
    """A fresh prior (its own memory) by name.

    :raises ValueError: for a name not in :data:`ACTION_PRIORS`.
    """
    if name not in ACTION_PRIORS:
        raise ValueError(f"unknown action prior {name!r}: use one of {ACTION_PRIORS}")
    return InterceptTeam(config)


class PriorActionEnv(gym.Wrapper):
    """``env`` with the prior's action added under the learner's (module docstring).

    :param env: a team env whose observation the prior reads (the ``extended`` UAV observation).
    :param prior: a prior name of :data:`ACTION_PRIORS`.
    :param config: the env's scenario (default: ``env.config``).
    """

    def __init__(self, env: gym.Env, prior: str, config: UAVConfig | None = None):
        super().__init__(env)
        self.prior_name = prior
        self.prior = make_prior(prior, config if config is not None else env.unwrapped.config)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def flown(self, action: np.ndarray) -> np.ndarray:
        """The joint action (float32, as a policy's) the env flies for the learner's ``action`` now."""
        if self._obs is None:
            raise RuntimeError("reset the env before step")
        prior = self.prior.actions(self._obs).reshape(-1)
        return np.clip(prior + np.asarray(action, dtype=np.float64), -1.0, 1.0).astype(np.float32)

    def step(self, action: np.ndarray):
        total = self.flown(action)
        self.prior.remember(total)
        obs, reward, terminated, truncated, info = self.env.step(total)
        self._obs = obs
        return obs, reward, terminated, truncated, info


def prior_player(policy: Any, prior: str | None, config: UAVConfig) -> Any:
    """``policy`` as it flies over ``prior`` (a fresh :class:`~selfplay.teamview.opponents.PriorTeam`), or
    ``policy`` itself for ``prior=None``."""
    return policy if prior is None else PriorTeam(policy, make_prior(prior, config))
