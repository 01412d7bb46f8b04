"""Frozen opponents for the team view: snapshots of SB3 models and scripted teams.

An opponent is anything with SB3's ``predict(obs, deterministic=...) -> (action, state)``, where ``obs``
is the opponent team's own team-view observation (see :mod:`selfplay.teamview.team_env`) and ``action`` its joint
action in [-1, 1]^(n*3). None of them draws from the env's random stream.

Scripted teams (:data:`SCRIPTED_TEAMS`, accepted by name wherever an opponent is):

``idle``
    The zero action for every drone: each flies the pure flow field to its target.
``random``
    Uniform random actions from the team's own generator.
``pursuit``
    Each drone steers toward the nearest live enemy, to keep it inside its detection cone.
``evade``
    Each drone flies the flow field to its target and turns away from any live enemy nearer than
    ``evade_radius`` (default twice the detection range).
``intercept``
    Each drone flies the flow field until a live enemy ahead of it (toward its target) comes nearer than
    ``intercept_radius`` (default 1.5 m), then turns its nose onto that enemy, keeping it inside its own
    detection cone (:class:`InterceptTeam`).

``pursuit`` and ``evade`` are deterministic functions of the observation, written with the env's own action
mapping (:func:`envs.kinematics.flight_directions_cf`): ``a1`` is a yaw offset of at most ``max_yaw_step``
(15°) from the flow field's heading, ``a2`` a pitch offset of at most ``max_pitch`` (30°) from the flow's
pitch, ``a0`` the tangent direction around obstacles (kept at 0, idle's choice). The flow field's own
heading is not observed; away from the cylinders it points at the drone's target, so the rules take the
heading and pitch of the vector to the target (local entries 0-2) as the flow's and set the offsets that
turn the flight toward (``pursuit``) or away from (``evade``) the nearest live enemy's relative position
(entries 12-14), clipped to the authority: ``a1 = clip(wrap(ψ_want − ψ_target) / yaw_step)``,
``a2 = clip((θ_want − θ_target) / max_pitch)``. A drone can therefore never fly more than 15° off the flow
field's heading. Blue drones observe and act in the x-mirrored frame, so one rule serves both teams. They
read the ``extended`` observation (the ``paper`` layout has no enemy position); a destroyed or done drone,
or one with no live enemy left, gets the zero action.

``intercept`` estimates the flow's heading differently, and that is what makes it work near the cylinders
(where the flow bends away from the target): the drone's own velocity (entries 9-11) flew the flow field
plus the offset it commanded one step before, so the flow's heading and pitch are the velocity's minus its
own last offsets. It remembers its last action per drone (and per arena of a batch), and forgets it when a
drone's observation shows a new episode (steps-left fraction exactly 1, entry 28), so it needs no reset
call. It is the one scripted team with a memory; it stays a deterministic function of the episode's
observations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch as th

from envs.config import UAVConfig
from envs.observations import EXTENDED_ALIVE, EXTENDED_DONE, EXTENDED_STEPS_LEFT, obs_dim
from policies.action_scaling import is_unit_box, unit_rescale
from policies.central_critic import check_residual_scale
from selfplay import scenarios
from selfplay.scenarios import BUILT_IN_SCRIPTED, GENERIC_SCRIPTED
from selfplay.teamview.snapshots import (_ZIP_ADVICE, LEGACY_SUFFIX, list_snapshots, load_policy_and_info,
                                         snapshot_path)

SCRIPTED_TEAMS = BUILT_IN_SCRIPTED
"""The built-in scripted teams (a scenario may register its own: :func:`scripted_names`)."""
UAV_SCRIPTED_TEAMS = ("pursuit", "evade", "intercept")
"""The scripted teams that read UAV observations (the others fit any scenario)."""


SEARCH_PLAYER = "search"
"""The name of the drones' search-based best response (:mod:`selfplay.teamview.search`, default settings): a player
by name where a scripted team is taken (``play_match``, ratings, strength-curve anchors), never a default one (it
plans, about a second an episode), and no training opponent (it plans with the live game)."""


def scripted_names(scenario: Any = None, *, search: bool = False) -> tuple[str, ...]:
    """The scripted teams that play ``scenario`` (a name or a :class:`~selfplay.scenarios.Scenario`; default the
    drones): ``idle`` and ``random``, the drone-flying teams for the drones, and the scenario's own; with
    ``search``, also the drones' :data:`SEARCH_PLAYER`."""
    scenario = scenarios.get(scenarios.DEFAULT_SCENARIO if scenario is None else scenario)
    drones = UAV_SCRIPTED_TEAMS if scenario.name == scenarios.DEFAULT_SCENARIO else ()
    planner = (SEARCH_PLAYER,) if search and drones else ()
    return (*GENERIC_SCRIPTED, *drones, *planner, *scenario.scripted_teams)


def flies(name: str, team: str, scenario: Any = None) -> bool:
    """Whether the scripted team ``name`` flies ``team`` of ``scenario`` (``idle``, ``random`` and, for the
    drones, the drone-flying teams fly either team; a scenario's own fly the teams it registered them for)."""
    scenario = scenarios.get(scenarios.DEFAULT_SCENARIO if scenario is None else scenario)
    if name not in scripted_names(scenario, search=True) or team not in scenario.teams:
        return False
    return name not in scenario.scripted_teams or scenario.flies(name, team)


def scripted_name_error(name: str, scenario: Any = None, *, what: str = "scripted team",
                        search: bool = False) -> str | None:
    """Why ``name`` is not a scripted team of ``scenario`` (:func:`scripted_names`, with :data:`SEARCH_PLAYER` if
    ``search``), in one line naming the ones it has; ``None`` when it is one. ``what`` names the role in the
    message (``"anchor"``, ``"reference team"``)."""
    scenario = scenarios.get(scenarios.DEFAULT_SCENARIO if scenario is None else scenario)
    known = scripted_names(scenario, search=search)
    if name in known:
        return None
    if name in (*UAV_SCRIPTED_TEAMS, SEARCH_PLAYER):
        return (f"the {what} {name!r} flies drones ({scenarios.DEFAULT_SCENARIO} only); scenario {scenario.name!r} "
                f"takes {', '.join(known)}")
    return f"unknown {what} {name!r}: scenario {scenario.name!r} has {', '.join(known)}"


def is_scripted_name(spec: Any) -> bool:
    """Whether ``spec`` names a scripted team of some registered scenario (a built-in one or a scenario's own)."""
    if not isinstance(spec, str):
        return False
    return spec in SCRIPTED_TEAMS or spec == SEARCH_PLAYER or any(spec in scenarios.get(name).scripted_teams for name in scenarios.names())
_BLAS_ALIGNMENT = 16
"""Bytes: the alignment of a fresh numpy array (malloc's on x86-64 Linux), which SB3's ``predict`` gives its input by
copying it; MKL's float32 products were seen to round differently at 4-, 8- and 12-byte offsets from it."""


class Opponent(Protocol):
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]: ...


class IdleTeam:
    """Zero action for every drone: each one flies the pure flow field toward its target."""

    def __init__(self, action_dim: int):
        self.action_dim = action_dim

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.zeros(self.action_dim, dtype=np.float32), state


class RandomTeam:
    """Uniform random actions from the team's own generator (never the env's)."""

    def __init__(self, action_dim: int, seed: int | None = None):
        self.action_dim = action_dim
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int | None) -> None:
        """Reseed this team's own generator."""
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32), state


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


class SteeringTeam:
    """Base of the rule-based teams ``pursuit`` and ``evade`` (module docstring): per drone, a yaw and pitch
    offset from the flow field toward a wanted direction, computed from the drone's own local observation.

    :param config: the scenario (its ``n_per_team``, ``obs_mode``, ``max_yaw_step_deg``, ``max_pitch_deg``
        and ``detect_radius``).
    :raises ValueError: for a scenario without the ``extended`` observation.
    """

    name = "steering"

    def __init__(self, config: UAVConfig):
        if config.obs_mode != "extended":
            raise ValueError(f"the {self.name!r} team reads the enemy's position from the 'extended' observation; "
                             f"the scenario has obs_mode={config.obs_mode!r}")
        self.n_agents = config.n_per_team
        self.local_obs_dim = obs_dim(config.obs_mode)
        self.yaw_step = float(np.deg2rad(config.max_yaw_step_deg))
        self.max_pitch = float(np.deg2rad(config.max_pitch_deg))
        self.config = config

    def wanted(self, enemy: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(direction (n, 3), steer (n,) bool)``: where each drone wants to fly, and which drones steer at
        all (the others fly the flow field), from the nearest live enemy's relative position."""
        raise NotImplementedError

    def actions(self, observation: np.ndarray) -> np.ndarray:
        """The ``(..., n, 3)`` actions for ``(..., n * L + S)`` team observations."""
        obs = np.asarray(observation, dtype=np.float64)
        local = obs[..., : self.n_agents * self.local_obs_dim].reshape(obs.shape[:-1] + (self.n_agents, -1))
        target, enemy = local[..., 0:3], local[..., 12:15]
        distance = np.linalg.norm(enemy, axis=-1)
        active = (local[..., EXTENDED_ALIVE] > 0.5) & (local[..., EXTENDED_DONE] < 0.5) & (distance > 0.0)
        direction, steer = self.wanted(enemy, distance)
        steer = steer & active
        flow_heading = np.arctan2(target[..., 1], target[..., 0])
        flow_pitch = np.arctan2(target[..., 2], np.hypot(target[..., 0], target[..., 1]))
        want_heading = np.arctan2(direction[..., 1], direction[..., 0])
        want_pitch = np.arctan2(direction[..., 2], np.hypot(direction[..., 0], direction[..., 1]))
        actions = np.zeros(local.shape[:-1] + (3,))
        actions[..., 1] = np.where(steer, np.clip(_wrap(want_heading - flow_heading) / self.yaw_step, -1.0, 1.0), 0.0)
        actions[..., 2] = np.where(steer, np.clip((want_pitch - flow_pitch) / self.max_pitch, -1.0, 1.0), 0.0)
        return actions

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        actions = self.actions(observation)
        return actions.reshape(actions.shape[:-2] + (-1,)).astype(np.float32), state


class PursuitTeam(SteeringTeam):
    """Each drone steers toward the nearest live enemy (module docstring)."""

    name = "pursuit"

    def wanted(self, enemy, distance):
        return enemy, np.ones(distance.shape, dtype=bool)


class EvadeTeam(SteeringTeam):
    """Each drone flies to its target and turns away from a live enemy nearer than ``evade_radius``
    (default: twice the detection range), module docstring.

    :raises ValueError: for an ``evade_radius`` that is not a positive number.
    """

    name = "evade"

    def __init__(self, config: UAVConfig, evade_radius: float | None = None):
        super().__init__(config)
        radius = 2.0 * config.detect_radius if evade_radius is None else evade_radius
        if not (isinstance(radius, (int, float)) and np.isfinite(radius) and radius > 0):
            raise ValueError(f"evade_radius must be a positive number, got {evade_radius!r}")
        self.evade_radius = float(radius)

    def wanted(self, enemy, distance):
        return -enemy, distance < self.evade_radius


class InterceptTeam(SteeringTeam):
    """Each drone turns onto the nearest live enemy ahead of it within ``intercept_radius`` (module docstring),
    with the flow's heading taken from its own velocity minus its last commanded offset.

    :param intercept_radius: turn only toward enemies nearer than this (m); default 1.5, the radius at which
        this rule beat idle and out-killed it (``benchmarks/bench_intercept.py``, docs/experiments.md).
    :raises ValueError: for an ``intercept_radius`` that is not a positive number.
    """

    name = "intercept"
    DEFAULT_RADIUS = 1.5
    residual_scale = 1.0
    """As a prior (:meth:`over`): the factor on the residual added to this team's action (:func:`make_prior`)."""

    def __init__(self, config: UAVConfig, intercept_radius: float | None = None):
        super().__init__(config)
        radius = self.DEFAULT_RADIUS if intercept_radius is None else intercept_radius
        if not (isinstance(radius, (int, float)) and np.isfinite(radius) and radius > 0):
            raise ValueError(f"intercept_radius must be a positive number, got {intercept_radius!r}")
        self.intercept_radius = float(radius)
        self._last: np.ndarray | None = None  # (..., n, 3): the last action of each drone

    def actions(self, observation: np.ndarray) -> np.ndarray:
        # every step of a run over the prior calls this twice (the trainee's prior, a prior-flying opponent's): the
        # components are read one by one and the angles computed only where a drone steers, with the arithmetic of
        # np.linalg.norm and einsum kept (the same bits, tests/test_intercept_prior.py)
        obs = np.asarray(observation, dtype=np.float64)
        local = obs[..., : self.n_agents * self.local_obs_dim].reshape(obs.shape[:-1] + (self.n_agents, -1))
        shape = local.shape[:-1] + (3,)
        if self._last is None or self._last.shape != shape:
            self._last = np.zeros(shape)
        fresh = local[..., EXTENDED_STEPS_LEFT] == 1.0  # a new episode: no offset remembered
        last = np.where(fresh[..., None], 0.0, self._last) if fresh.any() else self._last
        ex, ey, ez = local[..., 12], local[..., 13], local[..., 14]  # the nearest live enemy, relative
        distance = np.sqrt(ex * ex + ey * ey + ez * ez)
        ahead = ex * local[..., 0] + ey * local[..., 1] > 0.0  # toward the drone's target, in the horizontal plane
        steer = ((local[..., EXTENDED_ALIVE] > 0.5) & (local[..., EXTENDED_DONE] < 0.5) & (distance > 0.0)
                 & (distance < self.intercept_radius) & ahead)
        actions = np.zeros(shape)
        if steer.any():
            vx, vy, vz = local[..., 9], local[..., 10], local[..., 11]
            flow_heading = np.arctan2(vy, vx) - last[..., 1] * self.yaw_step
            flow_pitch = np.arctan2(vz, np.hypot(vx, vy)) - last[..., 2] * self.max_pitch
            want_heading = np.arctan2(ey, ex)
            want_pitch = np.arctan2(ez, np.hypot(ex, ey))
            actions[..., 1] = np.where(steer, np.clip(_wrap(want_heading - flow_heading) / self.yaw_step, -1.0, 1.0),
                                       0.0)
            actions[..., 2] = np.where(steer, np.clip((want_pitch - flow_pitch) / self.max_pitch, -1.0, 1.0), 0.0)
        self._last = actions
        return actions

    def remember(self, actions: np.ndarray) -> None:
        """Take ``actions`` (the joint actions last flown, ``(..., n * 3)``) as the drones' last offsets instead
        of this team's own: for a prior whose output something else adds to (:meth:`over`)."""
        actions = np.array(actions, dtype=np.float64)  # one copy, whatever the input's dtype
        self._last = actions.reshape(actions.shape[:-1] + (self.n_agents, 3))

    def over(self, observation: np.ndarray, residual: np.ndarray) -> np.ndarray:
        """This team as a prior: the joint action flown for a policy's ``residual`` (``(..., n * 3)``),
        ``clip(own action + residual_scale * residual, -1, 1)`` as float32 (a policy's dtype), remembered as the
        last offsets."""
        own = self.actions(observation)
        residual = np.asarray(residual, dtype=np.float64)
        if self.residual_scale != 1.0:
            residual = self.residual_scale * residual
        # np.minimum(np.maximum()) is np.clip's arithmetic without its Python wrappers (NaN stays NaN)
        total = np.minimum(np.maximum(own.reshape(own.shape[:-2] + (-1,)) + residual, -1.0), 1.0).astype(np.float32)
        self.remember(total)
        return total


ACTION_PRIOR_TEAMS = {"intercept": InterceptTeam}
"""The scripted teams a policy can fly a residual over, by the names of
:data:`policies.central_critic.ACTION_PRIORS`."""


def make_prior(name: str, config: UAVConfig, residual_scale: float = 1.0) -> InterceptTeam:
    """A fresh prior (its own memory) by name, for ``config``'s drones and action limits, that flies
    ``clip(prior + residual_scale * residual, -1, 1)`` (the policy's ``action_prior_scale``).

    :raises ValueError: for a name not in :data:`ACTION_PRIOR_TEAMS` or a ``residual_scale`` that is not a finite
        number > 0.
    """
    if name not in ACTION_PRIOR_TEAMS:
        raise ValueError(f"unknown action prior {name!r}: use one of {tuple(ACTION_PRIOR_TEAMS)}")
    check_residual_scale(residual_scale)
    prior = ACTION_PRIOR_TEAMS[name](config)
    prior.residual_scale = float(residual_scale)
    return prior


class PriorTeam:
    """A policy that flies on top of a scripted prior: its action is ``clip(prior + policy, -1, 1)``.

    The policy (anything with ``predict``, e.g. a :class:`FrozenPolicy` of a model trained in
    :class:`selfplay.teamview.action_prior.PriorActionEnv`) learned a residual over the prior; this plays it as
    it was trained. The prior is an :class:`InterceptTeam` (or anything with its :meth:`InterceptTeam.over`),
    told the joint action flown.
    """

    def __init__(self, policy: Any, prior: InterceptTeam):
        self.policy, self.prior = policy, prior

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        residual, state = self.policy.predict(observation, state, episode_start, deterministic=True)
        return self.prior.over(observation, residual), state


class FrozenPolicy:
    """A private copy of an SB3 TD3/DDPG policy's actor (of a PPO policy: the actor of its mean), in eval mode, with
    gradients off: later training of the source model does not change it, and it cannot be trained. Its actions
    equal the source policy's deterministic ``predict`` bit for bit.

    A policy with an ``action_prior`` (a residual over a scripted prior) is flown over a fresh prior of that
    name (``self.prior``), built for ``prior_config`` (default: the scenario of its snapshot or model, else the
    default :class:`~envs.config.UAVConfig` with the policy's drone count): ``predict`` returns the joint action
    flown, ``clip(prior + action_prior_scale * actor, -1, 1)``, as training flew it."""

    def __init__(self, policy: th.nn.Module, snapshot: Any = None, prior_config: UAVConfig | None = None):
        self.snapshot = snapshot
        """The :class:`~selfplay.teamview.snapshots.SnapshotInfo` it was loaded from, or None."""
        with th.random.fork_rng(devices=[]):  # building the copy's layers draws init weights: leave torch's stream
            frozen = policy.make_actor(None)  # a fresh actor: no optimizer state rides along in the copy
        frozen.load_state_dict(policy.actor.state_dict())
        frozen.set_training_mode(False)
        for parameter in frozen.parameters():
            parameter.requires_grad_(False)
        self.actor = frozen
        self.device = policy.device
        self.squash_output = policy.squash_output
        self._low = policy.action_space.low
        self._high = policy.action_space.high
        # SB3's unscale_action and the clip to the bounds are one rounding pair on the unit box, bit for bit
        self._unit_box = bool(policy.squash_output) and is_unit_box(policy.action_space)
        prior = getattr(policy, "action_prior", None)
        if prior is not None and prior_config is None:
            env_config = getattr(snapshot, "env_config", None)
            prior_config = (UAVConfig.from_dict(env_config) if isinstance(env_config, dict)
                            else UAVConfig(n_per_team=policy.n_agents))
        self.prior = None if prior is None else make_prior(prior, prior_config,
                                                           getattr(policy, "action_prior_scale", 1.0))
        """The scripted prior the actor's action is flown over, or None."""

    @classmethod
    def from_model(cls, model, prior_config: UAVConfig | None = None) -> "FrozenPolicy":
        """Freeze a (live) SB3 model's policy (its ``action_prior`` built for ``prior_config``, default the
        model's env's ``config``)."""
        if prior_config is None and getattr(model.policy, "action_prior", None) is not None:
            env = model.get_env()
            config = env.get_attr("config")[0] if env is not None else None
            prior_config = config if isinstance(config, UAVConfig) else None
        # an on-policy (PPO) policy plays its mean through the same actor its snapshot holds
        policy = model.policy.play_policy() if hasattr(model.policy, "play_policy") else model.policy
        return cls(policy, prior_config=prior_config)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", *, trust: bool = False) -> "FrozenPolicy":
        """Load a ``.safetensors`` policy snapshot (no pickle is read; see :mod:`selfplay.teamview.snapshots`).

        :param trust: also load an older SB3 ``.zip``, which unpickles it (only for files you trust).
        :raises ValueError: for a file :func:`~selfplay.teamview.snapshots.load_policy` refuses.
        """
        policy, info = load_policy_and_info(path, device, trust=trust)
        return cls(policy, snapshot=info)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The deterministic action, as SB3's ``policy.predict`` computes it (actor, then ``unscale_action``,
        then clipping to the action space), without its per-call overhead."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ctypes.data % _BLAS_ALIGNMENT:
            # MKL's products round by the input's alignment (its "conditional numerical reproducibility"): a row
            # view of a batch is copied to fresh memory, as SB3's predict copies every observation (np.array)
            obs = obs.copy()
        single = obs.ndim == 1
        with th.inference_mode():
            tensor = th.as_tensor(obs[None] if single else obs, device=self.device)
            # the actor's forward after its features extractor, the identity on this flat float32 batch
            actions = self.actor.actions_from_features(tensor).cpu().numpy()
        if self._unit_box and actions.dtype == self._low.dtype:
            actions = unit_rescale(actions)  # unscale_action and the clip, the same bits (policies.action_scaling)
        else:
            if self.squash_output:  # BasePolicy.unscale_action, same arithmetic
                actions = self._low + (0.5 * (actions + 1.0) * (self._high - self._low))
            actions = np.clip(actions, self._low, self._high)
        actions = actions[0] if single else actions
        if self.prior is not None:
            actions = self.prior.over(obs, actions)
        return actions, state

    def state_dict(self) -> dict[str, th.Tensor]:
        """The frozen actor's parameters (for frozen-ness checks)."""
        return {k: v.detach().clone() for k, v in self.actor.state_dict().items()}


def load_snapshot(run_dir: str | Path, team: str, round: int | str = "latest", device: str = "cpu") -> FrozenPolicy:
    """A run's snapshot as a player: a :class:`FrozenPolicy` with ``predict`` (an opponent for ``TeamEnv``, a side
    in :func:`selfplay.teamview.match.play_match`, or called directly); its ``snapshot`` attribute is the
    :class:`~selfplay.teamview.snapshots.SnapshotInfo`. No pickle is read.

    :param team: one of the run's teams (``"red"`` or ``"blue"`` for the drones).
    :param round: a round number, or ``"latest"`` (the team's highest round).
    :raises ValueError: for an unknown team or round, or a file :func:`~selfplay.teamview.snapshots.load_policy` refuses.
    """
    entries = [e for e in list_snapshots(run_dir) if e.team == team]
    if not entries:
        teams = sorted({e.team for e in list_snapshots(run_dir)})
        raise ValueError(f"{str(run_dir)!r} has no snapshots of team {team!r} (teams: {', '.join(teams) or 'none'})")
    if round == "latest":
        entry = entries[-1]
    else:
        if not isinstance(round, (int, np.integer)) or isinstance(round, bool):
            raise ValueError(f"round must be an integer or 'latest', got {round!r}")
        matching = [e for e in entries if e.round == int(round)]
        legacy = snapshot_path(run_dir, team, int(round)).with_suffix(LEGACY_SUFFIX)
        if not matching and legacy.is_file():
            raise ValueError(f"{str(legacy)!r} is refused: {_ZIP_ADVICE}")
        if not matching:
            raise ValueError(f"{str(run_dir)!r} has no round {round} snapshot of {team} (rounds "
                             f"{entries[0].round}-{entries[-1].round})")
        entry = matching[0]
    return FrozenPolicy.load(entry.path, device=device)


class NoisyTeam:
    """Wraps an opponent and adds clipped Gaussian noise of std ``sigma`` from its own generator."""

    def __init__(self, inner: Opponent, sigma: float, seed: int | None = None):
        if sigma < 0:
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        self.inner = inner
        self.sigma = sigma
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        action, state = self.inner.predict(observation, state, episode_start, deterministic=True)
        if self.sigma > 0:
            action = np.clip(action + self.rng.normal(0.0, self.sigma, np.shape(action)), -1.0, 1.0)
        return np.asarray(action, dtype=np.float32), state


def make_opponent(opponent: Any, action_dim: int, seed: int | None = None,
                  config: UAVConfig | None = None, *, trust: bool = False, scenario: Any = None,
                  team: str | None = None, layout: Any = None) -> Opponent:
    """Resolve an opponent spec: a scripted team name (:data:`SCRIPTED_TEAMS`), a path to a ``.safetensors``
    snapshot, an SB3 model, or anything with ``predict``.

    :param action_dim: the team's joint action length, 3 per drone.
    :param seed: the seed of the ``random`` team's own generator.
    :param config: the scenario the ``pursuit`` and ``evade`` teams read observations of (default
        :class:`~envs.config.UAVConfig` with ``action_dim / 3`` drones a team).
    :param trust: also accept an older ``.zip`` snapshot path, which unpickles it (only for files you trust).
    :param scenario, team, layout: the scenario, the team the opponent flies and its
        :class:`~selfplay.scenarios.TeamLayoutSpec`: a name of the scenario's own scripted teams is built from
        them (``factory(team, layout, seed)``).
    :raises ValueError: for an unknown name (naming the scenario's scripted teams), a snapshot :func:`~selfplay.teamview.snapshots.load_policy`
        refuses (a ``.zip`` without ``trust`` among them), an object without ``predict``, or a scripted team
        that does not fit the scenario.
    """
    if isinstance(opponent, (str, Path)):
        name = str(opponent)
        if name == "idle":
            return IdleTeam(action_dim)
        if name == "random":
            return RandomTeam(action_dim, seed)
        if name == SEARCH_PLAYER:
            raise ValueError("the search team plans with the live game: play it with play_match or "
                             "selfplay.measure.play_games, not as a frozen opponent inside a team view")
        own = scenarios.get(scenario).scripted_teams if scenario is not None else {}
        if name in own:
            if team is None or layout is None:
                raise ValueError(f"the scripted team {name!r} needs the team it flies and its layout")
            factory, teams = own[name]
            if team not in teams:
                raise ValueError(f"the scripted team {name!r} flies {', '.join(teams)}, not {team!r}")
            return factory(team, layout, seed)
        if name in UAV_SCRIPTED_TEAMS:
            if config is None:
                config = UAVConfig(n_per_team=action_dim // 3)
            if 3 * config.n_per_team != action_dim:
                raise ValueError(f"the {name!r} team of {config.n_per_team} drones cannot act with {action_dim} "
                                 "action entries")
            return {"pursuit": PursuitTeam, "evade": EvadeTeam, "intercept": InterceptTeam}[name](config)
        if name.endswith((".safetensors", ".zip")):
            if not Path(name).is_file():
                raise ValueError(f"opponent snapshot {name!r} does not exist")
            return FrozenPolicy.load(name, trust=trust)
        names = scripted_names(scenario) if scenario is not None else SCRIPTED_TEAMS
        where = f" of {scenarios.get(scenario).name}" if scenario is not None else ""
        raise ValueError(f"unknown opponent {name!r}: use a scripted team{where} ({', '.join(names)}), a "
                         ".safetensors snapshot path, or an object with predict()")
    if hasattr(opponent, "policy") and hasattr(opponent, "learn"):  # a live SB3 model: freeze a copy
        return FrozenPolicy.from_model(opponent)
    if not hasattr(opponent, "predict"):
        raise ValueError(f"opponent {opponent!r} has no predict(obs, deterministic=...) method")
    return opponent
