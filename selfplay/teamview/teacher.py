"""Search as the learner's teacher (expert iteration): behaviour cloning of a planner's actions on visited states.

``--training teacher=search`` (:class:`~selfplay.teamview.training.TrainingConfig`): while a team trains, every
``teacher_every`` steps of each training episode (default: the search's ``replan_every``; step 0 of an episode
included) a :class:`~selfplay.teamview.search.SearchTeam` with the default :class:`SearchConfig` (base
``intercept``) plans from the live training game against the frozen opponent the team trains against, and the
first action of its plan is stored with the observation as a label (:class:`TeacherEnv`, a wrapper right over the
:class:`~selfplay.teamview.team_env.TeamEnv`, under the prior's wrapper). At each actor update the actor's gradient
gains that of ``teacher_weight * mean((actor(obs) - target)^2)`` on a minibatch of the labels
(:class:`ActorTeacher`, a pre-step hook on the actor's optimizer through torch's public
``Optimizer.register_step_pre_hook``: it runs whatever ``train`` steps the optimizer, SB3's or
:mod:`policies.fast_update`'s, and the logged actor loss stays the critic's ``-Q``, as with the pre-activation
penalty). The pre-activation penalty is not applied to the labelled states.

**The target, in the actor's space.** The actor outputs a residual ``r`` in [-1, 1] (tanh; the action space is the
unit box, so SB3's unscaling is the identity), and the team flies ``a = clip(p + s r, -1, 1)`` with ``p`` the
prior's action at that state (its memory: the joint action flown last step) and ``s`` the ``action_prior_scale``.
The search's action ``a*`` is inverted as ``r* = clip((a* - p) / s, -1, 1)``: where ``a*`` is inside (-1, 1) that
flies ``a*`` exactly (if ``|r*| <= 1``); where ``a*`` sits on a bound (the clip made it), it is the
smallest-magnitude residual that still reaches the bound; where ``|(a* - p) / s| > 1`` (the residual's authority
cannot reach ``a*``) it is the reachable residual nearest to it. Without a prior ``r* = a*``.

**Randomness and resume.** The planner draws only from its own generators (``SearchConfig.seed`` and the step
count, never the env's hit stream): the league seeds it, and the minibatch sampler of the labels, from the run
seed, the round and the team (:meth:`TeacherEnv.start_round`). The labels are the current round's only (cleared
at each round's start), so a checkpoint at a round's end needs nothing of the teacher, and a resumed run equals a
straight one. Before :meth:`TeacherEnv.start_round` nothing is labelled.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from selfplay.teamview.opponents import make_prior
from selfplay.teamview.search import SearchConfig, SearchTeam

__all__ = ["TEACHERS", "ActorTeacher", "TeacherEnv", "TeacherLabels", "find_teacher", "residual_target"]

TEACHERS = ("search",)
"""The teachers a training run can have (``None``: none)."""

TEACHER_SEARCH = SearchConfig()
"""The teacher's search settings (the defaults: base ``intercept``); its seed is replaced at each round."""

TEACHER_BATCH = 64
"""Labelled states per actor update (all of them while fewer are stored)."""


def residual_target(action: np.ndarray, prior_action: np.ndarray | None, scale: float) -> np.ndarray:
    """The residual the actor should output so that the team flies ``action`` over ``prior_action`` at
    ``scale`` (module docstring): ``clip((action - prior) / scale, -1, 1)``, or ``clip(action, -1, 1)`` without a
    prior; float32."""
    action = np.asarray(action, dtype=np.float64)
    if prior_action is None:
        return np.clip(action, -1.0, 1.0).astype(np.float32)
    residual = (action - np.asarray(prior_action, dtype=np.float64).reshape(action.shape)) / float(scale)
    return np.clip(residual, -1.0, 1.0).astype(np.float32)


class TeacherLabels:
    """The labelled states of the current round: (observation, residual target) pairs."""

    def __init__(self) -> None:
        self.observations: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.observations)

    def add(self, observation: np.ndarray, target: np.ndarray) -> None:
        self.observations.append(np.array(observation, dtype=np.float32))
        self.targets.append(np.array(target, dtype=np.float32))

    def clear(self) -> None:
        self.observations.clear()
        self.targets.clear()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(observations, targets) stacked."""
        return np.stack(self.observations), np.stack(self.targets)

    def sample(self, size: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``size`` pairs drawn uniformly with replacement from ``rng`` (all of them, in order, while there are no
        more than ``size``)."""
        observations, targets = self.arrays()
        if len(observations) <= size:
            return observations, targets
        rows = rng.integers(0, len(observations), size=size)
        return observations[rows], targets[rows]


class TeacherEnv(gym.Wrapper):
    """A team env whose visited states a search team labels (module docstring); steps and observations pass
    through unchanged.

    :param env: the :class:`~selfplay.teamview.team_env.TeamEnv` of the drones (the search reads its game).
    :param teacher: ``"search"``.
    :param weight: ``teacher_weight``, the behaviour-cloning loss's factor (read by :class:`ActorTeacher`).
    :param every: ``teacher_every``, label one state every that many steps of an episode (``None``: the search's
        ``replan_every``).
    :param prior: the action prior the learner flies over (``None``: none), and its ``scale``.
    :param search: the search's settings (default :data:`TEACHER_SEARCH`); its seed is replaced at each round.
    """

    def __init__(self, env: gym.Env, teacher: str = "search", weight: float = 1.0, every: int | None = None,
                 prior: str | None = None, scale: float = 1.0, search: SearchConfig | None = None):
        super().__init__(env)
        if teacher not in TEACHERS:
            raise ValueError(f"teacher must be None or one of {TEACHERS}, got {teacher!r}")
        self.teacher = teacher
        self.teacher_weight = float(weight)
        self.teacher_every = every
        self.search_config = search if search is not None else TEACHER_SEARCH
        self.every = int(every) if every is not None else self.search_config.replan_every
        self.prior_name, self.prior_scale = prior, float(scale)
        self.labels = TeacherLabels()
        self.search: SearchTeam | None = None
        self.sampler: np.random.Generator | None = None
        self.label_seconds = 0.0
        self._step = 0
        self._last_flown: np.ndarray | None = None

    def start_round(self, search_seed: int, sampler_seed: int) -> None:
        """Forget the labels and start a fresh planner seeded ``search_seed`` (and the labels' minibatch sampler,
        ``sampler_seed``): the league calls it at each training phase's start, before the env's reset."""
        self.labels.clear()
        self.search = SearchTeam(dataclasses.replace(self.search_config, seed=int(search_seed)))
        self.sampler = np.random.default_rng(int(sampler_seed))

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._step, self._last_flown = 0, None
        self._label(obs)
        return obs, info

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._last_flown = np.array(action, dtype=np.float64)  # the joint action the team flew (under the prior)
        self._step += 1
        if not (terminated or truncated):
            self._label(obs)
        return obs, reward, terminated, truncated, info

    def label_of(self, observation: np.ndarray) -> np.ndarray:
        """The target residual at the live state whose observation is ``observation`` (module docstring); the time
        spent adds to ``label_seconds``."""
        start = time.perf_counter()
        team_env = self.env.unwrapped
        action = self.search.label(team_env, observation, last_action=self._last_flown)
        prior_action = None
        if self.prior_name is not None:
            prior = make_prior(self.prior_name, team_env.config, self.prior_scale)  # its own memory: the last flown
            if self._last_flown is not None:
                prior.remember(self._last_flown)
            prior_action = prior.actions(observation).reshape(-1)
        self.label_seconds += time.perf_counter() - start
        return residual_target(action, prior_action, self.prior_scale)

    def _label(self, observation: np.ndarray) -> None:
        if self.search is None or self._step % self.every:
            return
        self.labels.add(observation, self.label_of(observation))


def find_teacher(env: Any) -> TeacherEnv | None:
    """The :class:`TeacherEnv` in an env stack (SB3 vector env, Gymnasium wrappers), or ``None``."""
    seen = 0
    while env is not None and seen < 64:
        if isinstance(env, TeacherEnv):
            return env
        seen += 1
        if hasattr(env, "venv"):
            env = env.venv
        elif hasattr(env, "envs") and len(getattr(env, "envs", ())) >= 1:
            env = env.envs[0]
        elif hasattr(env, "env"):
            env = env.env
        else:
            return None
    return None


class ActorTeacher:
    """Adds the behaviour-cloning gradient of the teacher's labels to each actor update of ``model`` while open
    (module docstring)::

        with ActorTeacher(model, teacher_env):
            model.learn(...)

    ``losses`` keeps each update's behaviour-cloning loss (``teacher_weight * mean(...)``, before the step).

    :raises ValueError: for a model without a decentralized actor or an action space other than the unit box.
    """

    def __init__(self, model: Any, teacher: TeacherEnv, batch_size: int = TEACHER_BATCH) -> None:
        actor = getattr(model.policy, "actor", None)
        optimizer = getattr(actor, "optimizer", None)
        if not isinstance(optimizer, th.optim.Optimizer) or not hasattr(actor, "local_observations"):
            raise ValueError("teacher=search needs a TD3/DDPG model with the centralized-critic policy's actor")
        space = model.policy.action_space
        if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
            raise ValueError(f"teacher=search needs the unit-box action space, got {space!r}")
        self.model, self.teacher, self.batch_size = model, teacher, int(batch_size)
        self.actor, self.optimizer = actor, optimizer
        self.losses: list[float] = []
        self._handle: Any = None

    def loss(self, observations: np.ndarray, targets: np.ndarray) -> th.Tensor:
        """``teacher_weight * mean((actor(obs) - target)^2)`` (with the actor's graph; no pre-activation penalty)."""
        from policies.central_critic import run_layers

        device = self.model.policy.device
        obs = th.as_tensor(observations, device=device)
        local = self.actor.local_observations(obs)
        actions = run_layers(self.actor.mu, local).reshape(obs.shape[0], -1)
        target = th.as_tensor(targets, device=device)
        return self.teacher.teacher_weight * ((actions - target) ** 2).mean()

    def _add_gradient(self, optimizer: th.optim.Optimizer, args: Any, kwargs: Any) -> None:
        if optimizer is not self.optimizer or not len(self.teacher.labels) or self.teacher.sampler is None:
            return
        observations, targets = self.teacher.labels.sample(self.batch_size, self.teacher.sampler)
        params = [p for p in self.actor.parameters() if p.requires_grad]
        with th.enable_grad():
            loss = self.loss(observations, targets)
            grads = th.autograd.grad(loss, params, allow_unused=True)
        self.losses.append(float(loss.detach()))
        for param, grad in zip(params, grads):
            if grad is None:
                continue
            if param.grad is None:
                param.grad = grad.detach().clone()
            else:
                param.grad = param.grad + grad  # a new tensor: the actor loss's gradient is not changed in place
        return None

    def __enter__(self) -> "ActorTeacher":
        if self._handle is None:
            self._handle = self.optimizer.register_step_pre_hook(self._add_gradient)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._handle is not None:
            self._handle.remove()
            self._handle = None
