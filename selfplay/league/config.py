"""The league's configuration: everything that defines a run, validated once, logged as ``config.json``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from envs.config import UAVConfig
from policies.presets import PRESETS, AlgoPreset, OnPolicyPreset
from selfplay import scenarios
from selfplay.scenarios import LEAGUE_DEFAULT_FIELDS
from selfplay.teamview.training import TrainingConfig, training_config

__all__ = ["MODES", "OPPONENT_MODES", "PURPOSE", "LeagueConfig", "LeagueError", "round_fields"]

MODES = ("semi-static", "simultaneous")
OPPONENT_MODES = ("latest", "pool")
UAV_SCENARIO = scenarios.DEFAULT_SCENARIO
RESUMABLE_CHANGES = ("rounds", "quiet", "device", "out")
"""Config keys that may change on ``--resume``: they do not change what the run computes."""
PURPOSE = {"model": 0, "train": 1, "eval": 2, "noise": 3, "opponents": 4}
"""What each derived seed is for: ``derive_seed(seed, PURPOSE[...], ...)``."""


class LeagueError(Exception):
    """A bad request (exit status 2): nothing has been written."""


def round_fields(scenario: scenarios.Scenario) -> tuple[str, ...]:
    """The columns of a scenario's ``rounds.csv``: the round, both team rewards, the outcome, timing and step
    counts, then the scenario's per-episode facts (summed over the evaluation episodes)."""
    first, second = scenario.teams
    return ("round", f"{first}_reward", f"{second}_reward", "winner", "trained", "train_seconds", "eval_seconds",
            "env_steps", "gradient_steps", *scenario.fact_columns)


ROUND_FIELDS = round_fields(scenarios.get(UAV_SCENARIO))


def scenario_preset(algo: str, scenario: str, overrides: dict[str, Any] | None = None) -> AlgoPreset | OnPolicyPreset:
    """The preset ``algo`` for ``scenario``: the named preset, then the scenario's ``preset_defaults`` (the fields
    the preset has), then ``overrides``.

    :raises ValueError: for an override the preset has no field for.
    """
    base = PRESETS[algo]
    fields = {f.name for f in dataclasses.fields(base)}
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown preset field(s) {', '.join(unknown)}; valid: {', '.join(sorted(fields))}")
    defaults = {k: v for k, v in scenarios.get(scenario).preset_defaults.items() if k in fields}
    merged = {k: tuple(v) if isinstance(v, list) else v for k, v in {**defaults, **overrides}.items()}
    return dataclasses.replace(base, **merged)


def _positive_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise LeagueError(f"{name.replace('_', '-')} must be an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class LeagueConfig:
    """Everything that defines a league run (logged as ``config.json``; ``docs/guide.md#the-league``)."""

    mode: str = "semi-static"
    """``semi-static`` (S-MADDPG: only the last loser trains) or ``simultaneous`` (MADDPG: both train)."""
    algo: str = "maddpg"
    """Algorithm preset of :mod:`policies.presets`: ``maddpg`` (DDPG-style), ``matd3`` or ``mappo`` (centralized-value
    PPO: a round is one rollout of ``episodes_per_round`` x ``n_steps`` steps per arena)."""
    seed: int = 1
    """The one seed every random stream is derived from."""
    obstacle_speed: float = 0.05
    """Peak obstacle speed v_max in m/s (the paper's experiments: 0.05 and 0.1; the drones only)."""
    rounds: int = 100
    """Rounds to run (a resumed run may raise it to extend the run)."""
    episodes_per_round: int | None = None
    """Training episodes per training team per round (per arena, with ``n_envs`` arenas); ``None``: the
    scenario's default (``league_defaults``), else 1. Recorded resolved."""
    n_envs: int = 1
    """Arenas a training team collects from at once (the drones only; 1 is the paper's protocol). With B arenas a
    round trains until B x ``episodes_per_round`` episodes have ended in all."""
    eval_episodes: int | None = None
    """Evaluation episodes per round (the scenario decides the winner: by default the higher summed team reward);
    ``None``: the scenario's default (``league_defaults``), else 1. Recorded resolved."""
    eval_noise: float | None = None
    """Std of the Gaussian action noise in evaluation; None = the scenario's default (``league_defaults``), else
    the preset's training noise; 0 = deterministic."""
    env: dict = field(default_factory=dict)
    """Env config overrides (``--env key=value``): :class:`envs.config.UAVConfig` fields for the drones (the
    obstacle speed comes from ``obstacle_speed``), the env's keywords for another scenario."""
    preset_overrides: dict = field(default_factory=dict)
    """:class:`policies.presets.AlgoPreset` field overrides (``--preset key=value``), e.g. smaller nets."""
    training_overrides: dict = field(default_factory=dict)
    """:class:`selfplay.teamview.training.TrainingConfig` overrides (``--training key=value``) over the
    scenario's training defaults, e.g. ``{"action_prior": None, "zero_sum": False}`` for the bare actor."""
    opponents: str = "latest"
    """``latest`` (train against the other team as it stood at the round's start) or ``pool`` (each training
    episode meets it with probability ``latest_ratio``, else one of its last ``window`` snapshots)."""
    window: int = 10
    """``pool``: how many of the other team's last saved snapshots a training episode may meet."""
    latest_ratio: float = 0.5
    """``pool``: probability that a training episode meets the latest opponent."""
    rate_every: int = 25
    """Rate both teams against the fixed anchor panel in round 1 and every this many rounds (0: never;
    :mod:`selfplay.league.rating`); rounds.csv gains ``<team>_rating`` and ``<team>_rating_sigma``."""
    device: str = "cpu"
    """Torch device for both teams' models."""
    quiet: bool = False
    """No progress bar."""
    scenario: str = UAV_SCENARIO
    """The registered scenario (:mod:`selfplay.scenarios`)."""

    def __post_init__(self) -> None:
        try:
            scenario = scenarios.get(self.scenario)
        except ValueError as exc:
            raise LeagueError(f"--scenario: {exc}") from exc
        for name in LEAGUE_DEFAULT_FIELDS:
            if getattr(self, name) is None and (name in scenario.league_defaults or name != "eval_noise"):
                object.__setattr__(self, name, scenario.league_defaults.get(name, 1))
        if self.mode not in MODES:
            raise LeagueError(f"unknown mode {self.mode!r}: use one of {', '.join(MODES)}")
        if self.algo not in PRESETS:
            raise LeagueError(f"unknown algo {self.algo!r}: use one of {', '.join(PRESETS)}")
        for name in ("rounds", "episodes_per_round", "eval_episodes", "n_envs", "window"):
            _positive_int(name, getattr(self, name))
        if not isinstance(self.rate_every, int) or isinstance(self.rate_every, bool) or self.rate_every < 0:
            raise LeagueError(f"rate-every must be an integer >= 0, got {self.rate_every!r}")
        if self.opponents not in OPPONENT_MODES:
            raise LeagueError(f"unknown opponents {self.opponents!r}: use one of {', '.join(OPPONENT_MODES)}")
        if not (isinstance(self.latest_ratio, (int, float)) and not isinstance(self.latest_ratio, bool)
                and 0.0 <= self.latest_ratio <= 1.0):
            raise LeagueError(f"latest-ratio must be a number in [0, 1], got {self.latest_ratio!r}")
        if self.opponents == "pool" and isinstance(PRESETS[self.algo], OnPolicyPreset):
            raise LeagueError(f"--opponents pool draws an opponent per training episode, and a {self.algo} round is "
                              "one rollout of steps, not of episodes: use --opponents latest")
        if self.opponents == "pool" and self.n_envs != 1:
            raise LeagueError("--opponents pool needs --n-envs 1 (one opponent per training episode)")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise LeagueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.eval_noise is not None and not (isinstance(self.eval_noise, (int, float))
                                                and math.isfinite(self.eval_noise) and self.eval_noise >= 0):
            raise LeagueError(f"eval-noise must be a finite number >= 0, got {self.eval_noise!r}")
        for name in ("env", "preset_overrides", "training_overrides"):
            if not isinstance(getattr(self, name), dict):
                raise LeagueError(f"{name} must be a dict, got {getattr(self, name)!r}")
        if "obstacle_max_speed" in self.env:
            raise LeagueError("set the obstacle speed with --obstacle-speed, not --env obstacle_max_speed")
        if not self.is_uav and self.obstacle_speed != LeagueConfig.obstacle_speed:
            raise LeagueError(f"--obstacle-speed applies to the UAV scenario only, not {self.scenario!r}")
        if not self.is_uav and self.n_envs != 1:
            raise LeagueError(f"--n-envs > 1 needs the batched env, which only {UAV_SCENARIO!r} has; "
                              f"use --n-envs 1 with {self.scenario!r}")
        try:
            self.env_config()
        except (ValueError, TypeError) as exc:
            raise LeagueError(f"--env: {exc}") from exc
        try:
            preset = self.preset()
        except (ValueError, TypeError) as exc:
            raise LeagueError(f"--preset: {exc}") from exc
        try:
            training = self.training()
        except (ValueError, TypeError) as exc:
            raise LeagueError(f"--training: {exc}") from exc
        if training.potential_shaping and preset.gamma >= 1.0:
            raise LeagueError(f"--training potential_shaping needs --preset gamma < 1, got gamma={preset.gamma!r}")
        if not self.is_uav:
            try:  # the env config must build the game, and shaping needs the scenario's level
                game = scenario.game(**self.env)
                try:
                    if training.potential_shaping:
                        game.reset(0)
                        game.shaping_level(scenario.teams[0], training.zero_sum)
                finally:
                    game.close()
            except (ValueError, TypeError, NotImplementedError) as exc:
                flag = "--training potential_shaping" if training.potential_shaping and "shaping" in str(exc) \
                    else "--env"
                raise LeagueError(f"{flag}: {exc}") from exc

    @property
    def is_uav(self) -> bool:
        """The run plays the UAV confrontation."""
        return self.scenario == UAV_SCENARIO

    @property
    def round_fields(self) -> tuple[str, ...]:
        """The columns of this run's rounds.csv: the scenario's, then (``pool`` runs) ``<team>_opponents``, the
        snapshot round each training episode of each team met, then (rated runs) ``<team>_rating`` and
        ``<team>_rating_sigma``."""
        scenario = scenarios.get(self.scenario)
        pool = tuple(f"{team}_opponents" for team in scenario.teams) if self.opponents == "pool" else ()
        rating = tuple(f"{team}_{column}" for team in scenario.teams for column in ("rating", "rating_sigma")
                       ) if self.rate_every else ()
        return round_fields(scenario) + pool + rating

    def env_config(self) -> UAVConfig | dict[str, Any]:
        """The validated UAV scenario config; for another scenario its env config as given."""
        if not self.is_uav:
            return dict(self.env)
        return UAVConfig.from_dict(self.env, obstacle_max_speed=self.obstacle_speed)

    def preset(self) -> AlgoPreset | OnPolicyPreset:
        """The validated algorithm preset: the named preset, then the scenario's ``preset_defaults`` (the fields
        this preset has), then ``preset_overrides``."""
        return scenario_preset(self.algo, self.scenario, self.preset_overrides)

    def training(self) -> TrainingConfig:
        """The validated training settings: the scenario's training defaults, then ``training_overrides``
        (:func:`selfplay.teamview.training.training_config`)."""
        return training_config(self.scenario, self.training_overrides)

    @property
    def resolved_eval_noise(self) -> float:
        """The evaluation noise actually used."""
        return self.preset().action_noise_sigma if self.eval_noise is None else float(self.eval_noise)

    @property
    def run_name(self) -> str:
        """A name that says what ran."""
        if not self.is_uav:
            return f"{self.scenario}_{self.mode}_{self.algo}_seed{self.seed}"
        return f"{self.mode}_{self.algo}_v{self.obstacle_speed:g}_seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["eval_noise_used"] = self.resolved_eval_noise
        env = self.env_config()
        out["env_resolved"] = env.to_dict() if isinstance(env, UAVConfig) else env
        preset = dataclasses.asdict(self.preset())
        out["preset_resolved"] = {k: list(v) if isinstance(v, tuple) else v for k, v in preset.items()}
        out["training_resolved"] = self.training().to_dict()
        out["run_name"] = self.run_name
        return out

    def identity(self) -> dict[str, Any]:
        """The part of the config a resume must match."""
        return {k: v for k, v in self.to_dict().items() if k not in RESUMABLE_CHANGES}
