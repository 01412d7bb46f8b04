"""Training one team: the env and the model the league builds, and :func:`train_team`, the same from Python.

:func:`make_team_env` and :func:`make_team_model` are the one place a team's training env and model are built:
the league (:class:`selfplay.league.controller.League`), :func:`train_team` and the benchmarks call them, so they
cannot drift apart. :func:`seed_training` seeds the streams a training phase draws from.

Repeated ``learn()`` calls behave like one long run: the timestep counter, the replay buffer, the action noise and
``learning_starts`` (applied once) carry over (``reset_num_timesteps=False``). A league training phase ends
exactly at an episode's last step: :class:`StopAfterEpisodes` stores the final transition itself and stops there
(through :mod:`policies.sb3_adapter`, which holds every use of SB3's private members).

An on-policy preset (``mappo``) trains a round as one PPO rollout of ``episodes_per_round`` x ``n_steps`` steps per
arena and one update on it; the episode in flight at the rollout's end is bootstrapped from the value, and the
next round starts from a fresh reset, as every round does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from policies import sb3_adapter
from policies.presets import OnPolicyPreset, make_model
from selfplay import scenarios
from selfplay.league.config import PURPOSE, LeagueConfig, LeagueError
from selfplay.teamview.seeding import derive_seed
from selfplay.teamview.training import make_training_env

__all__ = ["StopAfterEpisodes", "is_on_policy", "make_team_env", "make_team_model", "policy_is_finite",
           "seed_training", "train_team"]


def make_team_env(config: LeagueConfig, team: str):
    """The training env of ``team`` under ``config``: its scenario, env config, training settings, arenas."""
    return make_training_env(team, config.training(), gamma=config.preset().gamma, scenario=config.scenario,
                             env_config=config.env_config(), n_envs=config.n_envs)


def make_team_model(config: LeagueConfig, team: str, env: Any, tensorboard_log: str | Path | None = None):
    """The SB3 model of ``team`` under ``config``, seeded from the run seed and the team, for ``env``
    (:func:`make_team_env`).

    A truncated episode (``max_steps``) is not terminal: SB3's timeout handling stores it apart, so its last
    transition bootstraps from the next observation (which needs ``optimize_memory_usage=False``; the replay
    buffer is allocated lazily, so only the rows written take memory).
    """
    teams = scenarios.get(config.scenario).teams
    view = env.unwrapped  # the team view under a prior's wrapper (a VecEnv's unwrapped is the TeamVecEnv)
    preset = config.preset()
    if is_on_policy(preset):  # one rollout a round: episodes_per_round times the preset's steps per arena
        overrides: dict[str, Any] = {"verbose": 0, "n_steps": preset.n_steps * config.episodes_per_round}
    else:
        overrides = {"optimize_memory_usage": False, "verbose": 0,
                     "replay_buffer_kwargs": {"handle_timeout_termination": True}}
    return make_model(preset, env, n_agents=view.n_agents, local_obs_dim=view.local_obs_dim,
                      seed=derive_seed(config.seed, PURPOSE["model"], teams.index(team)), device=config.device,
                      tensorboard_log=None if tensorboard_log is None else str(tensorboard_log),
                      training=config.training(), overrides=overrides)


def is_on_policy(preset: Any) -> bool:
    """The preset trains on-policy (MAPPO): a round is one rollout, not a number of episodes."""
    return isinstance(preset, OnPolicyPreset)


def seed_training(model: Any, stream: int) -> None:
    """Seed every stream a training phase draws from (numpy's, torch's and Python's global generators, the
    warm-up action sampler, the env) from ``stream``, and start the phase from a fresh reset: ``set_env`` with
    ``force_reset`` makes the next ``learn()`` reset the env (seeded here) before its first step."""
    set_random_seed(stream)
    model.action_space.seed(stream)  # SB3 samples warm-up actions from it (learning_starts)
    env = model.get_env()
    env.seed(stream)
    model.set_env(env, force_reset=True)


def policy_is_finite(model: Any) -> bool:
    """No NaN or inf in the policy's weights."""
    return all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


class StopAfterEpisodes(BaseCallback):
    """Stops ``learn()`` exactly at the end of the n-th episode, keeping its final transition.

    SB3 checks a callback before storing the step's transition; returning False there would drop the
    terminal transition, so this callback stores it (with SB3's own methods,
    :func:`policies.sb3_adapter.store_stopping_step`) before it stops.
    """

    def __init__(self, n_episodes: int, on_episode_end: Callable[[int], None] | None = None):
        super().__init__()
        self.n_episodes = n_episodes
        self.on_episode_end = on_episode_end
        self.episodes = 0
        self.steps = 0

    def _on_step(self) -> bool:
        self.steps += 1
        dones = self.locals["dones"]
        if not dones.any():
            return True
        self.episodes += int(dones.sum())
        if self.episodes < self.n_episodes:
            if self.on_episode_end is not None:
                self.on_episode_end(self.episodes)
            return True
        model = self.model
        sb3_adapter.store_stopping_step(model, self.locals)
        if model.action_noise is not None:
            model.action_noise.reset()
        return False


def train_team(team: str = "red", opponent: Any = "intercept", steps: int = 50_000, seed: int = 0, *,
               algo: str = "maddpg", preset: dict | None = None, training: dict | None = None,
               env: dict | None = None, obstacle_speed: float = 0.05, n_envs: int = 1,
               scenario: str = scenarios.DEFAULT_SCENARIO, device: str = "cpu",
               tensorboard_log: str | Path | None = None):
    """Train one team against a fixed opponent with the league's defaults; returns the SB3 model.

    The env and the model are the league's (:func:`make_team_env`, :func:`make_team_model`) for the same seed,
    preset and training settings, seeded as the league seeds its first round.

    :param team: the team to train (``"red"`` or ``"blue"`` for the drones; the scenario's team names).
    :param opponent: the frozen opponent: a scripted team name (``"idle"``, ``"intercept"``, ...), a snapshot path,
        a loaded snapshot, an SB3 model, or anything with ``predict``.
    :param steps: env steps to train for.
    :param seed: the one seed the model and training streams derive from.
    :param algo, preset, training, env, obstacle_speed, n_envs, scenario, device: as
        :class:`~selfplay.league.config.LeagueConfig`'s ``algo``, ``preset_overrides``, ``training_overrides``,
        ``env``, ``obstacle_speed``, ``n_envs``, ``scenario``, ``device``.
    :raises ValueError: for bad input, naming it.
    """
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    try:
        config = LeagueConfig(seed=seed, algo=algo, preset_overrides=dict(preset or {}),
                              training_overrides=dict(training or {}), env=dict(env or {}),
                              obstacle_speed=obstacle_speed, n_envs=n_envs, scenario=scenario, device=device)
    except LeagueError as exc:
        raise ValueError(str(exc)) from exc
    teams = scenarios.get(config.scenario).teams
    if team not in teams:
        raise ValueError(f"team must be one of {teams}, got {team!r}")
    train_env = make_team_env(config, team)
    train_env.unwrapped.set_opponent(opponent)
    model = make_team_model(config, team, train_env, tensorboard_log)
    seed_training(model, derive_seed(config.seed, PURPOSE["train"], 1, teams.index(team)))
    if steps:
        model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    return model
