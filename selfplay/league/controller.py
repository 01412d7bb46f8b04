"""The league: semi-static (S-MADDPG, Algorithm 1) and simultaneous (MADDPG, Algorithm 2) self-play.

``python -m selfplay.league --rounds 100`` runs the paper's experiment with the defaults of SPEC §8.

A round (SPEC §8):

1. *Training.* Semi-static: round 1 trains both teams, later rounds only the loser of the last evaluation
   (a tie trains both: there is no winner to keep). Simultaneous: both teams every round. A team trains
   for ``episodes_per_round`` episodes of its own :class:`selfplay.teamview.team_env.TeamEnv`, against a frozen copy
   of the other team's policy as it stood at the start of the round. (So a simultaneous round plays two
   training episodes, one per team; a semi-static round one, after round 1.) With ``n_envs`` = B > 1 the
   team collects from B arenas at once (:class:`selfplay.teamview.team_vec_env.TeamVecEnv`) and trains until
   B x ``episodes_per_round`` episodes have ended in all; the episodes still in flight then are cut there.
2. *Evaluation.* Both current policies play ``eval_episodes`` episodes with Gaussian action noise
   ``eval_noise`` (default: the training noise, as the paper judges on an episode played with
   exploration noise; 0 = deterministic). The team with the higher cumulative team reward wins; equal
   rewards are a tie.

Opponent sampling (``opponents``): ``latest`` (the default, SPEC §8) trains against the other team as it
stood at the round's start. ``pool`` is Unity ML-Agents' ghost-trainer sampling: each training episode meets
that latest opponent with probability ``latest_ratio``, otherwise one of the other team's last ``window``
saved snapshots (rounds r − window .. r − 1 in round r, drawn uniformly; round r − 1's snapshot is the latest
policy, so the window includes it, as ML-Agents' does). The draws come from
``derive_seed(seed, 4, round, team)``; rounds.csv gains ``red_opponents`` / ``blue_opponents``, the round of the
snapshot each training episode of that team met, space-separated (0: the untrained initial policy of round
1). ``pool`` needs ``n_envs`` = 1 (one opponent per episode).

Gating (``gate_episodes`` = G > 0; default 0, off): after a team trains in a round, its new actor and its
round-start actor play G episodes each against the opponent it trained against, on the same seeds and noise
(``derive_seed(seed, 5, round, team, episode)``); a new actor with a lower mean margin is reverted to the
round-start weights (all its actors, in place; critic, buffer and optimizer keep their updates). With
``gate_criterion`` = ``wins`` the new actor must win at least as many gate episodes instead (equal counts: the
margin decides); with ``confident`` its per-episode margin gain over the round-start actor, paired by seed, must
be positive at one-sided 95 % (a Student-t test), so the gate reverts what the gate episodes cannot tell from
noise; with ``fights`` (drone scenario only) it must pass the ``wins`` rule and destroy at least as many enemies
per gate episode as the round-start actor and as the pure flow field (the ``idle`` team flying its drones on the
same seeds and noise, G more episodes a gate), so training cannot buy wins by shedding fights; with
``confident_fights`` (drone scenario only) it must pass the ``confident`` test and destroy at least as many enemies
per gate episode as the round-start actor on the same seeds. rounds.csv gains ``<team>_gate`` and
``<team>_gate_gain``.

Repeated ``learn()`` calls behave like one long run: the timestep counter, the replay buffer, the
action noise and ``learning_starts`` (applied once) carry over (``reset_num_timesteps=False``; see SB3
issue #957). A training episode ends exactly at its last step: :class:`StopAfterEpisodes` stores the final
transition itself and stops the rollout there.

Reproducibility: one seed derives every stream. Model initialisation, each round's training-env reset,
the global numpy / torch / random state used by SB3 (action noise, replay sampling, target smoothing),
and each evaluation episode's hits and noise come from ``derive_seed(seed, ...)`` with the round and the
team in the key, so a run resumed at round k replays rounds k+1... exactly, and the checkpoint needs no
random-generator state.

Run directory (``--out``): ``config.json``, ``rounds.csv``, ``summary.json`` (SPEC §9, whole run and last
40 %), ``snapshots/{red,blue}/round_XXX.safetensors`` (one folder per team of the scenario) (actor weights + a JSON description: plays the policy and
rebuilds the SB3 model, no pickle; :mod:`selfplay.teamview.snapshots`), ``checkpoint/`` (one rolling resume
point: both full models with optimizers in SB3's own pickled ``.zip``, their replay buffers, ``state.json``;
a run's own files, never to be resumed from someone else's copy), ``tensorboard/``. Every file is written to a temporary name and renamed.
The checkpoint is a folder per round; ``checkpoint/LATEST`` names the complete one and is switched by an
atomic rename, so a run killed at any moment (SIGKILL included) resumes from its last completed round.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
import torch as th
from scipy import stats as scipy_stats
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor

from envs.config import UAVConfig, parse_env_overrides
from policies.presets import PRESETS, AlgoPreset, make_model, without_removed_fields
from selfplay import scenarios
from selfplay.league.metrics import summarize
from selfplay.teamview.opponents import (
    ACTOR_MODULES,
    FROZEN_ACTORS,
    SCRIPTED_TEAMS,
    UAV_SCRIPTED_TEAMS,
    FrozenPolicy,
    NoisyTeam,
    copy_actor_weights,
    make_opponent,
    restore_actor_weights,
)
from selfplay.teamview.snapshots import (
    atomic_write,
    filled_rows,
    load_replay_buffer,
    save_replay_buffer,
    save_snapshot,
    snapshot_path,
)
from selfplay.teamview.action_prior import PriorActionEnv, PriorActionVecEnv
from selfplay.teamview.team_env import TEAMS, TeamEnv
from selfplay.teamview.team_vec_env import TeamVecEnv

MODES = ("semi-static", "simultaneous")
UAV_SCENARIO = scenarios.DEFAULT_SCENARIO


def round_fields(scenario: scenarios.Scenario) -> tuple[str, ...]:
    """The columns of a scenario's ``rounds.csv``: the round, both team rewards, the outcome, timing and step
    counts, then the scenario's per-episode facts (summed over the evaluation episodes)."""
    first, second = scenario.teams
    return ("round", f"{first}_reward", f"{second}_reward", "winner", "trained", "train_seconds", "eval_seconds",
            "env_steps", "gradient_steps", *scenario.fact_columns)


ROUND_FIELDS = round_fields(scenarios.get(UAV_SCENARIO))
# config keys that may change on --resume (they do not change what the run computes)
RESUMABLE_CHANGES = ("rounds", "quiet", "device", "out")
# keys added after runs were written, with the value such a run had (its config.json lacks them)
ADDED_KEYS = {"n_envs": 1, "scenario": UAV_SCENARIO, "opponents": "latest", "window": 10, "latest_ratio": 0.5,
              "snapshot_actor": "online", "gate_episodes": 0, "gate_opponent": "latest",
              "gate_criterion": "margin"}
# AlgoPreset fields added after runs were written, with the value such runs had
ADDED_PRESET_FIELDS = {"action_prior": None, "action_prior_scale": 1.0, "attack_bonus": 0.0}
_PURPOSE = {"model": 0, "train": 1, "eval": 2, "noise": 3, "opponents": 4, "gate": 5, "gate_opponent": 6}
OPPONENT_MODES = ("latest", "pool")
GATE_OPPONENTS = ("latest", *SCRIPTED_TEAMS)
GATE_CRITERIA = ("margin", "wins", "confident", "fights", "confident_fights")
KILL_CRITERIA = ("fights", "confident_fights")  # the criteria that count kills (drones only)
GATE_CONFIDENCE = 0.95  # the one-sided level of the ``confident`` gate's paired test
MIN_GATE_EPISODES = {"margin": 1, "wins": 1, "confident": 2, "fights": 1,
                     "confident_fights": 2}  # a paired test needs two pairs
BUFFER_FOLDER = "buffers"  # inside checkpoint/: the replay buffers' incremental files


def _episode_rewards(env: TeamEnv, other: str, player: Any, opponent: Any, seed: int):
    """Play one episode of ``env`` (reset with ``seed``), ``player`` for its team against ``opponent`` (team
    ``other``); yield each step's (own team reward, other team reward), the env's plain reward."""
    env.set_opponent(opponent)
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action, _ = player.predict(obs)
        obs, reward, terminated, truncated, _ = env.step(action)
        yield reward, env.last_team_rewards[other]
        done = terminated or truncated


class GatePlay(NamedTuple):
    """What one actor did in a gate's episodes."""

    margin: float
    """The mean own − enemy team cumulative reward over the episodes."""
    wins: int
    """The episodes won: a higher cumulative team reward than the enemy's."""
    episode_margins: tuple[float, ...]
    """Each episode's own − enemy team cumulative reward, in seed order."""
    kills: float = math.nan
    """The mean enemies destroyed by the actor's team per episode (NaN where the scenario counts no kills)."""


def paired_lower_bound(new: Sequence[float], old: Sequence[float], confidence: float = GATE_CONFIDENCE) -> float:
    """The one-sided Student-t lower confidence bound of the mean of ``new[k] - old[k]`` (paired episodes: the
    same seeds); the mean itself when every difference is the same.

    :raises ValueError: for fewer than two pairs or sequences of different lengths.
    """
    if len(new) != len(old) or len(new) < 2:
        raise ValueError(f"a paired bound needs two equal sequences of >= 2 values, got {len(new)} and {len(old)}")
    differences = np.asarray(new, dtype=np.float64) - np.asarray(old, dtype=np.float64)
    spread = float(differences.std(ddof=1))
    quantile = float(scipy_stats.t.ppf(confidence, differences.size - 1))
    return float(differences.mean()) - quantile * spread / math.sqrt(differences.size)


def gate_decision(criterion: str, new: GatePlay, old: GatePlay, flow: GatePlay | None = None) -> tuple[bool, float]:
    """Whether a gate keeps the freshly trained actor (``new``) over the round-start one (``old``), and the gain
    it records (README, "The league").

    ``margin``: keep if the new actor's mean margin is at least the old one's; the gain is the margin
    difference. ``wins``: keep if it won more gate episodes, or as many with a margin at least as high; the gain
    is the difference of the episodes won. ``confident``: keep only if the paired per-episode margin gain is
    positive with one-sided confidence :data:`GATE_CONFIDENCE` (:func:`paired_lower_bound` > 0: high-confidence
    policy improvement, so a change the gate episodes cannot tell from noise is reverted); the gain is the margin
    difference. ``fights``: keep if the ``wins`` rule keeps it and its kills per episode are at least the old
    actor's and those of ``flow``, the flow field's play (the ``idle`` team) on the same seeds: a floor that
    does not drift with the kept actor's measurement; the gain is the difference of the episodes won.
    ``confident_fights``: keep if the ``confident`` test keeps it and its kills per episode are at least the old
    actor's on the same seeds (a margin gain that does not cost fights); the gain is the margin difference.

    :raises ValueError: for an unknown criterion, ``fights`` without ``flow``, or a kill criterion without kill
        counts.
    """
    margin_gain = new.margin - old.margin
    if criterion in ("wins", "fights"):
        gain = float(new.wins - old.wins)
        wins_keep = gain > 0.0 or (gain == 0.0 and margin_gain >= 0.0)
        if criterion == "wins":
            return wins_keep, gain
        if flow is None:
            raise ValueError("gate criterion 'fights' needs the flow field's play on the same seeds (flow=...)")
        if any(math.isnan(play.kills) for play in (new, old, flow)):
            raise ValueError("gate criterion 'fights' needs the kills of every play (a scenario that counts kills)")
        return wins_keep and new.kills >= max(old.kills, flow.kills), gain
    if criterion == "margin":
        return margin_gain >= 0.0, margin_gain
    if criterion in ("confident", "confident_fights"):
        confident = paired_lower_bound(new.episode_margins, old.episode_margins) > 0.0
        if criterion == "confident":
            return confident, margin_gain
        if math.isnan(new.kills) or math.isnan(old.kills):
            raise ValueError("gate criterion 'confident_fights' needs the kills of both plays (a scenario that "
                             "counts kills)")
        return confident and new.kills >= old.kills, margin_gain
    raise ValueError(f"gate criterion must be one of {GATE_CRITERIA}, got {criterion!r}")


class LeagueError(Exception):
    """A bad request (exit status 2): nothing has been written."""


class DivergenceError(RuntimeError):
    """Training produced NaN or inf; the last good round's files stay intact."""


def derive_seed(seed: int, *path: int) -> int:
    """A 32-bit seed derived from the run seed and a path of integers (SeedSequence)."""
    return int(np.random.SeedSequence([int(seed), *[int(p) for p in path]]).generate_state(1)[0])


def draw_opponent_rounds(seed: int, round_index: int, team: str | int, episodes: int, window: int,
                         latest_ratio: float) -> list[int]:
    """The round of the other team's snapshot each of a team's ``episodes`` training episodes in round
    ``round_index`` meets under ``pool`` sampling (module docstring): ``round_index - 1`` (the latest; 0 in
    round 1) with probability ``latest_ratio``, else one of rounds ``max(1, round_index - window) ..
    round_index - 1`` uniformly. ``team`` is the team's index in its scenario's teams (a UAV team may be named)."""
    team_index = TEAMS.index(team) if isinstance(team, str) else int(team)
    rng = np.random.default_rng(derive_seed(seed, _PURPOSE["opponents"], round_index, team_index))
    latest = round_index - 1
    pool = list(range(max(1, round_index - window), round_index))
    draws = []
    for _ in range(episodes):
        use_latest = rng.random() < latest_ratio
        pick = int(rng.integers(len(pool))) if pool else 0
        draws.append(latest if use_latest or not pool else pool[pick])
    return draws


# ---------------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class LeagueConfig:
    """Everything that defines a league run (logged as ``config.json``)."""

    mode: str = "semi-static"
    """``semi-static`` (S-MADDPG: only the last loser trains) or ``simultaneous`` (MADDPG: both train)."""
    algo: str = "maddpg"
    """Algorithm preset of :mod:`policies.presets`: ``maddpg`` (DDPG-style) or ``matd3``."""
    seed: int = 1
    """The one seed every random stream is derived from."""
    obstacle_speed: float = 0.05
    """Peak obstacle speed v_max in m/s (the paper's experiments: 0.05 and 0.1)."""
    rounds: int = 100
    """Rounds to run (a resumed run may raise it to extend the run)."""
    episodes_per_round: int = 1
    """Training episodes per training team per round (per arena, with ``n_envs`` arenas)."""
    n_envs: int = 1
    """Arenas a training team collects from at once (:class:`selfplay.teamview.team_vec_env.TeamVecEnv`);
    1 is the paper's protocol (one :class:`TeamEnv`). With B arenas a round ends once B x
    ``episodes_per_round`` episodes have ended in all (README, "The league")."""
    eval_episodes: int = 1
    """Evaluation episodes per round; the winner has the higher summed team reward."""
    eval_noise: float | None = None
    """Std of the Gaussian action noise in evaluation; None = the preset's training noise; 0 = deterministic."""
    env: dict = field(default_factory=dict)
    """UAVConfig overrides (``--env key=value``); obstacle_max_speed comes from ``obstacle_speed``."""
    preset_overrides: dict = field(default_factory=dict)
    """AlgoPreset field overrides (``--preset key=value``), e.g. smaller nets for tests."""
    opponents: str = "latest"
    """``latest`` (train against the other team as it stood at the round's start) or ``pool`` (module
    docstring)."""
    window: int = 10
    """``pool``: how many of the other team's last saved snapshots a training episode may meet."""
    latest_ratio: float = 0.5
    """``pool``: probability that a training episode meets the latest opponent."""
    snapshot_actor: str = "online"
    """Which actor a team plays outside its own training: ``online`` (the actor that trains) or ``target``
    (its Polyak average, the critic's target actor). It is the frozen opponent the other team trains against,
    the player of the evaluation and what the round's snapshot stores."""
    gate_episodes: int = 0
    """0 (default, the paper's protocol) or G > 0: after a team trains in a round, its new actor and the actor it
    started the round with each play G gate episodes against the opponent it trained against, or against
    ``gate_opponent`` (the same seeds and noise); if the new one's mean margin is below the old one's, the
    team's actors go back to their round-start weights (critic, replay buffer and optimizer keep what they learned). rounds.csv gains
    ``<team>_gate`` (kept / reverted) and ``<team>_gate_gain`` (new minus old mean margin)."""
    gate_opponent: str = "latest"
    """Whom the gate episodes are played against: ``latest`` (the opponent the team trained against) or a
    scripted yardstick team of :data:`~selfplay.teamview.opponents.SCRIPTED_TEAMS` (e.g. ``idle``, the pure flow
    field): then a team keeps a round's training only if it does not play the yardstick worse. Needs
    ``gate_episodes`` > 0."""
    gate_criterion: str = "margin"
    """What the gate compares: ``margin`` (the mean own − enemy team reward over the gate episodes; ``gate_gain``
    is new minus old) or ``wins`` (the gate episodes won, a higher team reward than the enemy's, as the
    evaluation judges: the new actor is kept if it wins more, or as many with a margin no lower; ``gate_gain``
    is new minus old wins) or ``confident`` (high-confidence improvement: kept only if the per-episode margin
    gain, paired by seed, is positive at one-sided 95 % by a Student-t test; ``gate_gain`` is new minus old mean
    margin; needs ``gate_episodes`` >= 2). Needs ``gate_episodes`` > 0."""
    device: str = "cpu"
    """Torch device for both teams' models."""
    quiet: bool = False
    """No progress bar."""
    scenario: str = UAV_SCENARIO
    """The registered scenario (:mod:`selfplay.scenarios`); ``obstacle_speed`` applies to the UAVs only."""

    def __post_init__(self) -> None:
        try:
            scenarios.get(self.scenario)
        except ValueError as exc:
            raise LeagueError(f"--scenario: {exc}") from exc
        if self.mode not in MODES:
            raise LeagueError(f"unknown mode {self.mode!r}: use one of {', '.join(MODES)}")
        if self.algo not in PRESETS:
            raise LeagueError(f"unknown algo {self.algo!r}: use one of {', '.join(PRESETS)}")
        for name in ("rounds", "episodes_per_round", "eval_episodes", "n_envs", "window"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise LeagueError(f"{name.replace('_', '-')} must be an integer >= 1, got {value!r}")
        if self.opponents not in OPPONENT_MODES:
            raise LeagueError(f"unknown opponents {self.opponents!r}: use one of {', '.join(OPPONENT_MODES)}")
        if not (isinstance(self.latest_ratio, (int, float)) and not isinstance(self.latest_ratio, bool)
                and 0.0 <= self.latest_ratio <= 1.0):
            raise LeagueError(f"latest-ratio must be a number in [0, 1], got {self.latest_ratio!r}")
        if self.snapshot_actor not in FROZEN_ACTORS:
            raise LeagueError(f"unknown snapshot-actor {self.snapshot_actor!r}: use one of {', '.join(FROZEN_ACTORS)}")
        if not isinstance(self.gate_episodes, int) or isinstance(self.gate_episodes, bool) or self.gate_episodes < 0:
            raise LeagueError(f"gate-episodes must be an integer >= 0, got {self.gate_episodes!r}")
        if self.gate_opponent not in GATE_OPPONENTS:
            raise LeagueError(f"unknown gate-opponent {self.gate_opponent!r}: use one of {', '.join(GATE_OPPONENTS)}")
        if self.gate_opponent != "latest" and self.gate_episodes == 0:
            raise LeagueError(f"--gate-opponent {self.gate_opponent} needs gate episodes: add --gate-episodes G (G > 0)")
        if self.gate_criterion not in GATE_CRITERIA:
            raise LeagueError(f"unknown gate-criterion {self.gate_criterion!r}: use one of {', '.join(GATE_CRITERIA)}")
        if self.gate_criterion != "margin" and self.gate_episodes == 0:
            raise LeagueError(f"--gate-criterion {self.gate_criterion} needs gate episodes: add --gate-episodes G "
                              "(G > 0)")
        if 0 < self.gate_episodes < MIN_GATE_EPISODES[self.gate_criterion]:
            raise LeagueError(f"--gate-criterion {self.gate_criterion} needs --gate-episodes >= "
                              f"{MIN_GATE_EPISODES[self.gate_criterion]} (a paired test), got {self.gate_episodes}")
        if self.opponents == "pool" and self.n_envs != 1:
            raise LeagueError("--opponents pool needs --n-envs 1 (one opponent per training episode)")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise LeagueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.eval_noise is not None and not (math.isfinite(self.eval_noise) and self.eval_noise >= 0):
            raise LeagueError(f"eval-noise must be a finite number >= 0, got {self.eval_noise!r}")
        if "obstacle_max_speed" in self.env:
            raise LeagueError("set the obstacle speed with --obstacle-speed, not --env obstacle_max_speed")
        try:
            self.env_config()
        except ValueError as exc:
            raise LeagueError(f"--env: {exc}") from exc
        try:
            preset = self.preset()
        except (ValueError, TypeError) as exc:
            raise LeagueError(f"--preset: {exc}") from exc
        if not self.is_uav and self.gate_criterion in KILL_CRITERIA:
            raise LeagueError(f"--gate-criterion {self.gate_criterion} counts kills: it needs {UAV_SCENARIO!r}, not "
                              f"{self.scenario!r}")
        if not self.is_uav and self.gate_opponent in UAV_SCRIPTED_TEAMS:
            raise LeagueError(f"--gate-opponent {self.gate_opponent} flies drones: it needs {UAV_SCENARIO!r}, not "
                              f"{self.scenario!r}")
        if not self.is_uav and self.n_envs != 1:
            raise LeagueError(f"--n-envs > 1 needs the batched env, which only {UAV_SCENARIO!r} has; "
                              f"use --n-envs 1 with {self.scenario!r}")
        if preset.action_prior is not None and not self.is_uav:
            raise LeagueError(f"--preset action_prior={preset.action_prior} flies drones: it needs {UAV_SCENARIO!r}, "
                              f"not {self.scenario!r}")
        if preset.attack_bonus and not self.is_uav:
            raise LeagueError(f"--preset attack_bonus={preset.attack_bonus} pays the drones' hits: it needs "
                              f"{UAV_SCENARIO!r}, not {self.scenario!r}")
        if not self.is_uav and self.obstacle_speed != LeagueConfig.obstacle_speed:
            raise LeagueError(f"--obstacle-speed applies to the UAV scenario only, not {self.scenario!r}")
        if not self.is_uav:
            try:  # the env config must build the game, and shaping needs the scenario's level
                game = scenarios.get(self.scenario).game(**self.env)
                try:
                    if preset.potential_shaping:
                        game.reset(0)
                        game.shaping_level(game.scenario.teams[0], preset.zero_sum)
                finally:
                    game.close()
            except (ValueError, TypeError) as exc:
                flag = "--preset potential_shaping" if preset.potential_shaping and "shaping" in str(exc) else "--env"
                raise LeagueError(f"{flag}: {exc}") from exc

    @property
    def is_uav(self) -> bool:
        """The run plays the UAV confrontation."""
        return self.scenario == UAV_SCENARIO

    @property
    def round_fields(self) -> tuple[str, ...]:
        """The columns of this run's rounds.csv: the scenario's, then (``pool`` runs) the opponent snapshot
        round each training episode of each team met, ``<team>_opponents``; and (gated runs) ``<team>_gate``,
        ``<team>_gate_gain``."""
        scenario = scenarios.get(self.scenario)
        pool = tuple(f"{team}_opponents" for team in scenario.teams) if self.opponents == "pool" else ()
        gate = tuple(f"{team}_{column}" for team in scenario.teams for column in ("gate", "gate_gain")
                     ) if self.gate_episodes else ()
        return round_fields(scenario) + pool + gate

    def env_config(self) -> UAVConfig | dict[str, Any]:
        """The validated UAV scenario config; for another scenario its env config as given."""
        if not self.is_uav:
            return dict(self.env)
        return UAVConfig.from_dict(self.env, obstacle_max_speed=self.obstacle_speed)

    def preset(self) -> AlgoPreset:
        """The validated algorithm preset: the named preset, then the scenario's training defaults
        (:attr:`selfplay.scenarios.Scenario.preset_defaults`; the UAVs: the residual over the intercept prior,
        zero-sum; a default ``action_prior_scale`` is dropped where the overrides remove the prior), then the
        overrides. A scenario whose game defines no shaping level
        (:attr:`selfplay.scenarios.Scenario.defines_shaping`) trains unshaped unless the overrides set
        ``potential_shaping``."""
        fields = {f.name for f in dataclasses.fields(AlgoPreset)}
        unknown = sorted(set(self.preset_overrides) - fields)
        if unknown:
            raise ValueError(f"unknown preset field(s) {', '.join(unknown)}; valid: {', '.join(sorted(fields))}")
        scenario = scenarios.get(self.scenario)
        overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in self.preset_overrides.items()}
        defaults = dict(scenario.preset_defaults)
        if overrides.get("action_prior", defaults.get("action_prior")) is None:
            defaults.pop("action_prior_scale", None)  # a residual's scale means nothing without its prior
        changes = {**defaults, **overrides}
        if "potential_shaping" not in changes and not scenario.defines_shaping:
            changes["potential_shaping"] = False  # the presets shape by default; this scenario has no potential
        return dataclasses.replace(PRESETS[self.algo], **changes)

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
        out["run_name"] = self.run_name
        return out

    def identity(self) -> dict[str, Any]:
        """The part of the config a resume must match."""
        return {k: v for k, v in self.to_dict().items() if k not in RESUMABLE_CHANGES}


def package_versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import supersuit

    return {"python": platform.python_version(), "numpy": np.__version__, "torch": th.__version__,
            "gymnasium": gymnasium.__version__, "pettingzoo": pettingzoo.__version__,
            "stable_baselines3": stable_baselines3.__version__, "supersuit": supersuit.__version__}


def machine_facts() -> dict[str, str]:
    """The CPU the run computes on: the last bits of a run depend on it (numpy's and torch's kernels dispatch
    by CPU; README, "Choices"). ``cpu`` is ``/proc/cpuinfo``'s model name where there is one, else
    ``platform.processor()``; ``simd`` the highest of torch's CPU capability levels."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"machine": platform.machine(), "cpu": cpu, "simd": th.backends.cpu.get_cpu_capability()}


def code_version() -> dict[str, Any] | None:
    """``{"commit", "dirty"}`` of the git checkout this code runs from (dirty: tracked files changed since
    the commit); ``None`` when it is not a git work tree or git is missing."""
    root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30)

    try:
        commit = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    if commit.returncode or status.returncode:
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}


# ---------------------------------------------------------------------------------------------- training
class StopAfterEpisodes(BaseCallback):
    """Stops ``learn()`` exactly at the end of the n-th episode, keeping its final transition.

    SB3 checks a callback before storing the step's transition; returning False there would drop the
    terminal transition, so this callback stores it (with SB3's own method) before it stops.
    """

    def __init__(self, n_episodes: int, on_episode_end: Callable[[int], None] | None = None):
        super().__init__()
        self.n_episodes = n_episodes
        self.on_episode_end = on_episode_end
        self.episodes = 0
        self.steps = 0
        self.last_infos: list[dict] = []

    def _on_step(self) -> bool:
        self.steps += 1
        dones = self.locals["dones"]
        if not dones.any():
            return True
        self.episodes += int(dones.sum())
        self.last_infos = list(self.locals["infos"])
        if self.episodes < self.n_episodes:
            if self.on_episode_end is not None:
                self.on_episode_end(self.episodes)
            return True
        model, loc = self.model, self.locals
        model._update_info_buffer(loc["infos"], dones)
        model._store_transition(model.replay_buffer, loc["buffer_actions"], loc["new_obs"], loc["rewards"],
                                dones, loc["infos"])
        model._episode_num += int(dones.sum())
        if model.action_noise is not None:
            model.action_noise.reset()
        return False


def policy_is_finite(model) -> bool:
    """No NaN or inf in the policy's weights."""
    return all(bool(th.isfinite(p).all()) for p in model.policy.parameters())


class League:
    """Runs a league into a run directory. Use :func:`run_league` or the command line."""

    def __init__(self, config: LeagueConfig, out: Path):
        self.config = config
        self.out = Path(out)
        self.env_config = config.env_config()
        self.scenario = scenarios.get(config.scenario)
        self.teams = self.scenario.teams
        self.fields = config.round_fields
        self.preset = config.preset()
        # training envs shape the reward as the preset says; the evaluation env always pays the plain reward
        shaping = self.preset.gamma if self.preset.potential_shaping else None
        self.train_envs = {team: self._make_train_env(team, shaping) for team in self.teams}
        self.eval_env = self._team_env(self.teams[0])  # reseeded per evaluation episode
        # the second team's gate episodes (config.gate_episodes); the first team's reuse eval_env
        self.gate_env = self._team_env(self.teams[1]) if config.gate_episodes else None
        self.models = {team: self._make_model(team) for team in self.teams}
        self.rows: list[dict[str, Any]] = []
        self.last_winner: str | None = None
        self._league_writer = None  # TensorBoard writer of the league scalars, opened at the first round
        self._snapshot_cache: dict[tuple[str, int], FrozenPolicy] = {}
        # per team, the checkpoint's replay buffer files in order: {"file", "start", "end"} (write_checkpoint)
        self._buffer_files: dict[str, list[dict[str, Any]]] = {team: [] for team in self.teams}

    def _make_train_env(self, team: str, shaping: float | None):
        """One TeamEnv (SB3 wraps it in Monitor and DummyVecEnv) or, with n_envs > 1 (the UAVs only), a
        TeamVecEnv of that many arenas in SB3's VecMonitor (the same episode records for the logs); under a
        prior's wrapper where the preset has one."""
        if self.config.n_envs == 1:
            env = self._team_env(team, shaping_gamma=shaping, zero_sum=self.preset.zero_sum,
                                 attack_bonus=self.preset.attack_bonus)
            # a residual over a scripted prior: the env flies clip(prior + action) (README, "Learning")
            return env if self.preset.action_prior is None else PriorActionEnv(env, self.preset.action_prior,
                                                                                scale=self.preset.action_prior_scale)
        venv = TeamVecEnv(team, "idle", num_envs=self.config.n_envs, config=self.env_config,
                          shaping_gamma=shaping, zero_sum=self.preset.zero_sum, attack_bonus=self.preset.attack_bonus)
        if self.preset.action_prior is not None:
            venv = PriorActionVecEnv(venv, self.preset.action_prior, scale=self.preset.action_prior_scale)
        return VecMonitor(venv)

    def _team_env(self, team: str, **options: Any) -> TeamEnv:
        if isinstance(self.env_config, UAVConfig):
            return TeamEnv(team, "idle", config=self.env_config, **options)
        return TeamEnv(team, "idle", scenario=self.scenario, **options, **self.env_config)

    def _make_model(self, team: str):
        # A truncated episode (max_steps, or drones stalled until it) is not terminal: SB3's timeout handling
        # stores it apart, so its last transition's target bootstraps from the next observation. SB3 allows
        # that only with next observations stored apart (optimize_memory_usage=False); the 1e6-row buffer is
        # allocated lazily (np.zeros), so only the rows written take memory.
        # each team's model is sized by its own env (teams may differ in agents and observation length)
        env = self.train_envs[team]
        view = env.unwrapped  # the team view under a prior's wrapper (a VecEnv's unwrapped is the TeamVecEnv)
        return make_model(self.preset, env, n_agents=view.n_agents, local_obs_dim=view.local_obs_dim,
                          seed=derive_seed(self.config.seed, _PURPOSE["model"], self.teams.index(team)),
                          device=self.config.device, tensorboard_log=str(self.out / "tensorboard"),
                          overrides={"optimize_memory_usage": False, "verbose": 0,
                                     "replay_buffer_kwargs": {"handle_timeout_termination": True}})

    # ------------------------------------------------------------------ one round
    def trainers(self, round_index: int) -> tuple[str, ...]:
        """Teams that train in this round (SPEC §8)."""
        if self.config.mode == "simultaneous" or round_index == 1 or self.last_winner in (None, "tie"):
            return self.teams
        return (self.teams[1 - self.teams.index(self.last_winner)],)

    def opponent_schedule(self, team: str, round_index: int, latest: FrozenPolicy) -> tuple[list[Any], list[int]]:
        """(opponent of each training episode, the snapshot round it is) under ``pool`` sampling."""
        cfg = self.config
        enemy = self.teams[1 - self.teams.index(team)]
        rounds = draw_opponent_rounds(cfg.seed, round_index, self.teams.index(team), cfg.episodes_per_round, cfg.window,
                                      cfg.latest_ratio)
        opponents = []
        for r in rounds:
            if r == round_index - 1:
                opponents.append(latest)
                continue
            key = (enemy, r)
            if key not in self._snapshot_cache:
                self._snapshot_cache[key] = FrozenPolicy.load(snapshot_path(self.out, enemy, r))
            opponents.append(self._snapshot_cache[key])
        return opponents, rounds

    def train_team(self, team: str, round_index: int, opponent: FrozenPolicy | Sequence[Any]) -> tuple[int, int]:
        """Train one team for ``episodes_per_round`` episodes against ``opponent``, the other team's policy
        frozen at the start of the round (so in a round where both train, the second trainer never meets
        the first one's freshly trained weights), or against a list of opponents, one per episode."""
        model = self.models[team]
        env = self.train_envs[team]
        schedule = list(opponent) if isinstance(opponent, (list, tuple)) else None
        env.unwrapped.set_opponent(schedule[0] if schedule else opponent)
        stream = derive_seed(self.config.seed, _PURPOSE["train"], round_index, self.teams.index(team))
        set_random_seed(stream)
        model.action_space.seed(stream)  # SB3 samples warm-up actions from it (learning_starts)
        model.env.seed(stream)
        model._last_obs = model.env.reset()
        model._last_episode_starts = np.ones((model.env.num_envs,), dtype=bool)
        updates_before = model._n_updates
        # with B arenas: B x episodes_per_round episodes in all, whichever arenas end them (README, "The league")
        # the next episode's opponent is set after the auto-reset, before its first step
        switch = (lambda ended: env.unwrapped.set_opponent(schedule[ended])) if schedule else None
        callback = StopAfterEpisodes(self.config.episodes_per_round * self.config.n_envs, on_episode_end=switch)
        message = (f"training diverged: the {team} team's policy holds NaN or inf in round {round_index}; "
                   f"the files of round {round_index - 1} are intact and resumable")
        try:
            model.learn(total_timesteps=10 ** 9, callback=callback, reset_num_timesteps=False, tb_log_name=team,
                        progress_bar=False)
        except ValueError as exc:  # the env rejects the NaN actions of a diverged policy
            if policy_is_finite(model):
                raise
            raise DivergenceError(message) from exc
        if not policy_is_finite(model):
            raise DivergenceError(message)
        return callback.steps * self.config.n_envs, model._n_updates - updates_before  # arena steps

    def evaluate(self, round_index: int) -> dict[str, Any]:
        """Both current policies play ``eval_episodes`` episodes with evaluation noise."""
        cfg = self.config
        sigma = cfg.resolved_eval_noise
        first, second = self.teams
        totals = {first: 0.0, second: 0.0}
        facts = dict.fromkeys(self.scenario.fact_columns, 0)
        first_player = FrozenPolicy.from_model(self.models[first], actor=cfg.snapshot_actor)
        second_player = FrozenPolicy.from_model(self.models[second], actor=cfg.snapshot_actor)
        env = self.eval_env
        for episode in range(cfg.eval_episodes):
            key = (round_index, episode)
            player = NoisyTeam(first_player, sigma, seed=derive_seed(cfg.seed, _PURPOSE["noise"], *key, 0))
            opponent = NoisyTeam(second_player, sigma, seed=derive_seed(cfg.seed, _PURPOSE["noise"], *key, 1))
            for reward, other_reward in _episode_rewards(env, second, player, opponent,
                                                         derive_seed(cfg.seed, _PURPOSE["eval"], *key)):
                totals[first] += reward
                totals[second] += other_reward
            for column, value in env.episode_facts().items():
                facts[column] += value
        if not all(math.isfinite(v) for v in totals.values()):
            raise DivergenceError(f"evaluation of round {round_index} produced a non-finite reward")
        winner = "tie" if totals[first] == totals[second] else max(totals, key=totals.get)
        return {f"{first}_reward": totals[first], f"{second}_reward": totals[second], "winner": winner, **facts}

    def _gate_env(self, team: str) -> TeamEnv:
        """The plain-reward env the gate plays ``team``'s seat in (the evaluation env for the first team)."""
        return self.eval_env if team == self.teams[0] else self.gate_env

    def _gate_play(self, team: str, player: FrozenPolicy, opponent: Any, round_index: int) -> GatePlay:
        """The gate episodes of ``player`` flying ``team`` against ``opponent``: paper reward, evaluation noise,
        the same seeds for every player of this round and team."""
        cfg = self.config
        sigma = cfg.resolved_eval_noise
        env = self._gate_env(team)
        other = self.teams[1 - self.teams.index(team)]
        total = 0.0
        wins = 0
        kills = 0.0
        kill_column = f"{team}_kills"
        episode_margins = []
        for episode in range(cfg.gate_episodes):
            key = (round_index, self.teams.index(team), episode)
            own = enemy = 0.0
            for reward, other_reward in _episode_rewards(
                    env, other, NoisyTeam(player, sigma, seed=derive_seed(cfg.seed, _PURPOSE["gate"], *key, 0)),
                    NoisyTeam(opponent, sigma, seed=derive_seed(cfg.seed, _PURPOSE["gate"], *key, 1)),
                    derive_seed(cfg.seed, _PURPOSE["gate"], *key)):
                total += reward - other_reward
                own += reward
                enemy += other_reward
            wins += own > enemy
            episode_margins.append(own - enemy)
            kills += env.episode_facts().get(kill_column, math.nan)
        return GatePlay(total / cfg.gate_episodes, wins, tuple(episode_margins), kills / cfg.gate_episodes)

    def _gate_opponent(self, team: str, round_index: int, trained_against: FrozenPolicy) -> Any:
        """The gate's opponent: the one the team trained against, or the scripted yardstick
        (``gate_opponent``), built afresh each round so its own draws (``random``) replay on resume."""
        name = self.config.gate_opponent
        if name == "latest":
            return trained_against
        env = self._gate_env(team)
        seed = derive_seed(self.config.seed, _PURPOSE["gate_opponent"], round_index, self.teams.index(team))
        return make_opponent(name, env.enemy_action_dim, seed=seed, config=env.config)

    def gate(self, team: str, round_index: int, at_start: dict[str, dict[str, th.Tensor]],
             opponent: Any) -> dict[str, Any]:
        """Keep the team's freshly trained actors only if they play the opponent at least as well as the
        round-start ones did (``gate_episodes``, ``gate_criterion``); otherwise load the round-start weights back in
        place."""
        policy = self.models[team].policy
        new = FrozenPolicy.from_model(self.models[team], actor=self.config.snapshot_actor)
        old = FrozenPolicy.from_model(self.models[team], actor="online")  # the round-start weights, loaded below
        old.actor.load_state_dict(at_start[ACTOR_MODULES[self.config.snapshot_actor]])
        new_play = self._gate_play(team, new, opponent, round_index)
        old_play = self._gate_play(team, old, opponent, round_index)
        if not math.isfinite(new_play.margin - old_play.margin):
            raise DivergenceError(f"the gate of round {round_index} produced a non-finite reward")
        flow_play = None
        if self.config.gate_criterion == "fights":  # the floor: the flow field's kills on the same seeds
            env = self._gate_env(team)
            flow_play = self._gate_play(team, make_opponent("idle", env.action_space.shape[0]), opponent,
                                        round_index)
        keep, gain = gate_decision(self.config.gate_criterion, new_play, old_play, flow_play)
        if not keep:
            restore_actor_weights(policy, at_start)
        return {"gate": "kept" if keep else "reverted", "gate_gain": gain}

    def play_round(self, round_index: int) -> dict[str, Any]:
        trainers = self.trainers(round_index)
        start = time.perf_counter()
        # every trainer's opponent is the other team as it stood at the round's start (SPEC §8)
        frozen_at_start = {team: FrozenPolicy.from_model(self.models[self.teams[1 - self.teams.index(team)]],
                                                         actor=self.config.snapshot_actor)
                           for team in trainers}
        env_steps = gradient_steps = 0
        met = {team: "" for team in self.teams}
        gates = {team: {"gate": "", "gate_gain": ""} for team in self.teams}
        for team in trainers:
            opponent: Any = frozen_at_start[team]
            if self.config.opponents == "pool":
                opponent, rounds = self.opponent_schedule(team, round_index, frozen_at_start[team])
                met[team] = " ".join(str(r) for r in rounds)
            at_start = copy_actor_weights(self.models[team].policy) if self.config.gate_episodes else None
            steps, updates = self.train_team(team, round_index, opponent)
            env_steps += steps
            gradient_steps += updates
            if at_start is not None:
                gates[team] = self.gate(team, round_index, at_start, self._gate_opponent(team, round_index,
                                                                                         frozen_at_start[team]))
        train_seconds = time.perf_counter() - start
        start = time.perf_counter()
        result = self.evaluate(round_index)
        eval_seconds = time.perf_counter() - start
        first, second = self.teams
        row = {"round": round_index, f"{first}_reward": result[f"{first}_reward"],
               f"{second}_reward": result[f"{second}_reward"], "winner": result["winner"],
               "trained": "+".join(trainers), "train_seconds": train_seconds, "eval_seconds": eval_seconds,
               "env_steps": env_steps, "gradient_steps": gradient_steps,
               **{k: result[k] for k in self.scenario.fact_columns}}
        if self.config.opponents == "pool":
            row.update({f"{team}_opponents": met[team] for team in self.teams})
        if self.config.gate_episodes:
            row.update({f"{team}_{column}": value for team in self.teams for column, value in gates[team].items()})
        self.last_winner = result["winner"]
        return row

    # ------------------------------------------------------------------ files
    def write_round_files(self, row: dict[str, Any]) -> None:
        """Snapshots, then the checkpoint (the commit point), then rounds.csv and summary.json."""
        r = row["round"]
        for team in self.teams:
            save_snapshot(self.models[team], snapshot_path(self.out, team, r), parts=("actor",), preset=self.preset,
                          env_config=self.env_config, scenario=self.config.scenario, team=team, round_index=r,
                          actor_source=self.config.snapshot_actor)
        self.rows.append(row)
        self.write_checkpoint(r)
        write_rounds_csv(self.out / "rounds.csv", self.rows, self.fields)
        summary = summarize(self.rows)
        atomic_write(self.out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2)))
        self.log_tensorboard(row)

    def write_checkpoint(self, round_index: int) -> None:
        """The resume point: both models (with optimizers) and the run's state in ``checkpoint/round_XXX/``,
        the replay buffers in ``checkpoint/buffers/``; ``LATEST`` names the folder, and moving it commits.

        The buffers are written incrementally: each checkpoint adds one file of the rows a team collected
        since the last one (``<team>_round_XXX.npz``), and the state lists the files that rebuild each buffer,
        in order. Rewriting the whole buffer every round made checkpoints cost as much as the training by
        round 100. A buffer that has wrapped round is written whole. Files no state refers to are removed
        only after ``LATEST`` has moved, so a crash at any point leaves the previous round resumable.
        """
        root = self.out / "checkpoint"
        folder = root / f"round_{round_index:03d}"
        buffers = root / BUFFER_FOLDER
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        for team in self.teams:
            model = self.models[team]
            atomic_write(folder / f"{team}.zip", lambda tmp, m=model: m.save(tmp, exclude=["replay_buffer"]))
            self._buffer_files[team] = self._append_buffer_file(team, round_index, buffers)
        state = {"round": round_index, "last_winner": self.last_winner, "rows": self.rows,
                 "num_timesteps": {t: self.models[t].num_timesteps for t in self.teams},
                 "buffers": self._buffer_files}
        atomic_write(folder / "state.json", lambda tmp: Path(tmp).write_text(json.dumps(state)))
        atomic_write(root / "LATEST", lambda tmp: Path(tmp).write_text(folder.name))
        for old in root.glob("round_*"):
            if old.name != folder.name:
                shutil.rmtree(old, ignore_errors=True)
        kept = {entry["file"] for files in self._buffer_files.values() for entry in files}
        for old in buffers.glob("*.npz"):
            if old.name not in kept:
                old.unlink(missing_ok=True)

    def _append_buffer_file(self, team: str, round_index: int, folder: Path) -> list[dict[str, Any]]:
        """The files that rebuild ``team``'s replay buffer after writing the rows not yet on disk."""
        buffer = self.models[team].replay_buffer
        files = list(self._buffer_files[team])
        written = files[-1]["end"] if files else 0
        filled = filled_rows(buffer)
        if buffer.full or filled < written:  # wrapped round: older rows were overwritten in place
            files, written = [], 0
        if files and filled == written:
            return files
        name = f"{team}_round_{round_index:03d}.npz"
        end = save_replay_buffer(buffer, folder / name, start=written)
        return files + [{"file": name, "start": written, "end": end}]

    def restore(self) -> int:
        """Load the last completed round's checkpoint; returns that round (0 if none)."""
        root = self.out / "checkpoint"
        latest = root / "LATEST"
        if not latest.is_file():
            return 0
        folder = root / latest.read_text().strip()
        state = json.loads((folder / "state.json").read_text())
        algo = type(self.models[self.teams[0]])
        for team in self.teams:
            model = algo.load(folder / f"{team}.zip", env=self.train_envs[team], device=self.config.device)
            if "buffers" in state:
                files = state["buffers"][team]
                expected = 0
                for entry in files:
                    path = root / BUFFER_FOLDER / entry["file"]
                    rows = load_replay_buffer(model.replay_buffer, path)
                    if rows != (expected, entry["end"]):
                        raise LeagueError(f"checkpoint buffer file {str(path)!r} holds rows {rows[0]}-{rows[1]}, "
                                          f"the checkpoint expects {expected}-{entry['end']}")
                    expected = entry["end"]
            else:  # a checkpoint written before the incremental buffers: one file of the whole buffer
                load_replay_buffer(model.replay_buffer, folder / f"{team}_buffer.npz")
                files = []  # the next checkpoint writes the whole buffer into the new layout
            self._buffer_files[team] = files
            model.tensorboard_log = str(self.out / "tensorboard")
            self.models[team] = model
        self.rows = state["rows"]
        self.last_winner = state["last_winner"]
        return int(state["round"])

    def log_tensorboard(self, row: dict[str, Any]) -> None:
        logger = self._league_writer
        if logger is None:
            from torch.utils.tensorboard import SummaryWriter

            logger = self._league_writer = SummaryWriter(str(self.out / "tensorboard" / "league"))
        r = row["round"]
        first, second = self.teams
        logger.add_scalar(f"league/{first}_reward", row[f"{first}_reward"], r)
        logger.add_scalar(f"league/{second}_reward", row[f"{second}_reward"], r)
        logger.add_scalar("league/reward_difference", abs(row[f"{first}_reward"] - row[f"{second}_reward"]), r)
        logger.add_scalar(f"league/{first}_won", float(row["winner"] == first), r)
        logger.add_scalar("league/train_seconds", row["train_seconds"], r)
        logger.flush()

    def close(self) -> None:
        if self._league_writer is not None:
            self._league_writer.close()


def write_rounds_csv(path: Path, rows: list[dict[str, Any]], fields: Sequence[str] = ROUND_FIELDS) -> None:
    """Write ``rows`` with the columns ``fields`` (:attr:`LeagueConfig.round_fields`), floats as ``repr``."""
    def write(tmp: str) -> None:
        with open(tmp, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(fields))
            writer.writeheader()
            for row in rows:
                writer.writerow({k: (repr(row[k]) if isinstance(row[k], float) else row[k]) for k in fields})

    atomic_write(path, write)


# ---------------------------------------------------------------------------------------------- run
def prepare_run_dir(config: LeagueConfig, out: Path, resume: bool) -> None:
    """Check ``out`` against the request before anything is written (LeagueError = bad input)."""
    config_path = out / "config.json"
    if out.exists() and not out.is_dir():
        raise LeagueError(f"--out {str(out)!r} exists and is not a directory")
    if config_path.is_file():
        try:
            stored = json.loads(config_path.read_text())
        except (OSError, ValueError) as exc:
            raise LeagueError(f"--out {str(out)!r} holds an unreadable config.json: {exc}") from exc
        if not resume:
            raise LeagueError(f"--out {str(out)!r} already holds a run ({stored.get('run_name', '?')}); "
                              "pass --resume to continue it or choose another --out")
        # a key added after a run was written takes the value such runs had (a run written before the scenario
        # layer played the UAVs; one written before n_envs had one arena)
        if isinstance(stored.get("preset_resolved"), dict):
            try:  # a removed field at its default reads as absent; one switched on cannot resume
                stored["preset_resolved"] = {**ADDED_PRESET_FIELDS,
                                             **without_removed_fields(stored["preset_resolved"], "--resume")}
            except ValueError as exc:
                raise LeagueError(str(exc)) from exc
        identity = config.identity()
        mismatched = sorted(k for k, v in identity.items() if stored.get(k, ADDED_KEYS.get(k)) != v)
        if mismatched:
            detail = ""
            if "preset_resolved" in mismatched and isinstance(stored.get("preset_resolved"), dict):
                fields = sorted(k for k, v in identity["preset_resolved"].items()
                                if stored["preset_resolved"].get(k) != v)
                detail = f" (preset fields: {', '.join(fields)}"
                if set(fields) & set(scenarios.get(config.scenario).preset_defaults):
                    detail += ("; a run written before the scenario's training defaults resumes with them overridden, "
                               "e.g. --preset action_prior=null --preset zero_sum=false")
                detail += ")"
            raise LeagueError(f"--resume: the config differs from the run in {str(out)!r} in: "
                              f"{', '.join(mismatched)}{detail}")
    elif resume:
        raise LeagueError(f"--resume: no run to resume in {str(out)!r} (no config.json)")
    elif out.is_dir() and any(out.iterdir()):
        raise LeagueError(f"--out {str(out)!r} is not empty and holds no run; choose an empty or new directory")


def run_league(config: LeagueConfig, out: str | Path, resume: bool = False,
               progress: Callable[[dict], None] | None = None) -> list[dict[str, Any]]:
    """Run (or resume) a league into ``out``; returns the rows of rounds.csv.

    :raises LeagueError: for a bad request, before anything is written.
    :raises DivergenceError: if training diverges (the last good round stays resumable).
    """
    out = Path(out)
    prepare_run_dir(config, out, resume)
    out.mkdir(parents=True, exist_ok=True)
    record = config.to_dict()
    record["package_versions"] = package_versions()
    record["torch_threads"] = th.get_num_threads()  # results are bit-exact for the same thread count
    record["machine"] = machine_facts()  # ... and the same CPU kind
    record["code_version"] = code_version()
    record["command"] = " ".join(sys.argv)
    atomic_write(out / "config.json", lambda tmp: Path(tmp).write_text(json.dumps(record, indent=2)))
    league = League(config, out)
    try:
        done = league.restore() if resume else 0
        if resume:
            write_rounds_csv(out / "rounds.csv", league.rows, league.fields)  # drop any row past the checkpoint
        for round_index in range(done + 1, config.rounds + 1):
            row = league.play_round(round_index)
            league.write_round_files(row)
            if progress is not None:
                progress(row)
    finally:
        league.close()
    return league.rows


# ---------------------------------------------------------------------------------------------- CLI
def _parse_overrides(pairs: list[str], flag: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise LeagueError(f"{flag} expects key=value, got {pair!r}")
        key, raw = (s.strip() for s in pair.split("=", 1))
        try:
            value: Any = json.loads(raw)
        except ValueError:
            value = raw
        out[key] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m selfplay.league",
        description="Semi-static (S-MADDPG) or simultaneous (MADDPG) self-play of two teams (SPEC §8): the UAV "
                    "confrontation by default, or any registered scenario (--scenario).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scenario", default=UAV_SCENARIO,
                        help=f"registered scenario: {', '.join(scenarios.names())}")
    parser.add_argument("--rounds", type=int, default=100, help="rounds to run")
    parser.add_argument("--mode", default="semi-static", help="semi-static (only the loser trains) or simultaneous")
    parser.add_argument("--algo", default="maddpg", help="algorithm preset: maddpg (DDPG-style) or matd3")
    parser.add_argument("--seed", type=int, default=1, help="the one seed every random stream derives from")
    parser.add_argument("--obstacle-speed", type=float, default=0.05,
                        help="peak obstacle speed v_max, m/s (UAV scenario only)")
    parser.add_argument("--episodes-per-round", type=int, default=1, help="training episodes per training team")
    parser.add_argument("--n-envs", type=int, default=1,
                        help="arenas each training team collects from at once (1: the paper's protocol); a round "
                             "then trains until n-envs x episodes-per-round episodes have ended")
    parser.add_argument("--eval-episodes", type=int, default=1, help="evaluation episodes per round")
    parser.add_argument("--eval-noise", type=float, default=None,
                        help="std of the evaluation action noise (default: the training noise; 0: deterministic)")
    parser.add_argument("--out", default=None, help="run directory (default: runs/<mode>_<algo>_v<speed>_seed<seed>)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last round")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="env config (repeatable): a field of envs.config.UAVConfig for the UAVs, "
                             "the env's keyword for another scenario (e.g. max_cycles=25)")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE",
                        help="algorithm preset override (repeatable), a field of policies.presets.AlgoPreset, over the "
                             "scenario's training defaults (the UAVs: action_prior=intercept, action_prior_scale=0.25, "
                             "zero_sum=true; action_prior=null zero_sum=false for the bare actor)")
    parser.add_argument("--opponents", default="latest",
                        help="latest: train against the other team as it stood at the round's start; pool: each "
                             "training episode meets it with probability --latest-ratio, else one of its last "
                             "--window snapshots")
    parser.add_argument("--window", type=int, default=10, help="pool: how many of the last snapshots may be met")
    parser.add_argument("--latest-ratio", type=float, default=0.5,
                        help="pool: probability that a training episode meets the latest opponent")
    parser.add_argument("--snapshot-actor", default="online",
                        help="the actor a team plays as opponent, in the evaluation and in its snapshots: online "
                             "(the actor that trains) or target (its Polyak average)")
    parser.add_argument("--gate-episodes", type=int, default=0,
                        help="0: off (the paper's protocol); G: a team keeps what it learned in a round only if its "
                             "new actor plays the opponent at least as well as its round-start actor over G episodes")
    parser.add_argument("--gate-opponent", default="latest",
                        help="whom the gate episodes play: latest (the opponent the team trained against) or a "
                             f"scripted yardstick ({', '.join(SCRIPTED_TEAMS)}); needs --gate-episodes")
    parser.add_argument("--gate-criterion", default="margin",
                        help="what the gate compares: margin (the mean own - enemy team reward) or wins (the gate "
                             "episodes won; equal counts: the margin decides) or confident (the per-episode margin gain, paired by "
                             "seed, positive at one-sided 95 %%; needs --gate-episodes >= 2) or fights (the wins rule "
                             "and at least as many kills per episode; drones only) or confident_fights (the confident "
                             "test and at least the round-start actor's kills per episode; drones only); needs "
                             "--gate-episodes")
    parser.add_argument("--device", default="cpu", help="torch device")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads of this process (recorded in config.json as torch_threads; not part of "
                             "the run identity). The presets' small networks run fastest on one; more threads "
                             "contend with the env and any other process on the machine")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def config_from_args(args: argparse.Namespace) -> LeagueConfig:
    try:
        # the UAVs' keys are typed by UAVConfig; another scenario's values are parsed as JSON (else text)
        env = parse_env_overrides(args.env) if args.scenario == UAV_SCENARIO else _parse_overrides(args.env, "--env")
    except ValueError as exc:
        raise LeagueError(str(exc)) from exc
    return LeagueConfig(mode=args.mode, algo=args.algo, seed=args.seed, obstacle_speed=args.obstacle_speed,
                        rounds=args.rounds, episodes_per_round=args.episodes_per_round, n_envs=args.n_envs,
                        eval_episodes=args.eval_episodes, eval_noise=args.eval_noise, env=env,
                        preset_overrides=_parse_overrides(args.preset, "--preset"), opponents=args.opponents,
                        window=args.window, latest_ratio=args.latest_ratio, snapshot_actor=args.snapshot_actor,
                        gate_episodes=args.gate_episodes, gate_opponent=args.gate_opponent,
                        gate_criterion=args.gate_criterion, device=args.device, quiet=args.quiet,
                        scenario=args.scenario)


class _Progress:
    """tqdm bar with round, winner, rewards and ETA; silent when not a terminal or with --quiet."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="round", dynamic_ncols=True)

    def __call__(self, row: dict) -> None:
        if self.bar is not None:
            first, second = (k for k in row if k.endswith("_reward"))
            self.bar.set_postfix_str(f"round {row['round']} winner {row['winner']} "
                                     f"{first[:-7]} {row[first]:.1f} {second[:-7]} {row[second]:.1f}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error(f"--threads must be a positive int, got {args.threads}")
    threads_before = th.get_num_threads()
    th.set_num_threads(args.threads)
    try:
        return _run_main(args)
    finally:
        th.set_num_threads(threads_before)


def _run_main(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
        out = Path(args.out) if args.out else Path("runs") / config.run_name
        prepare_run_dir(config, out, args.resume)
    except LeagueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    initial = 0
    if args.resume and (out / "checkpoint" / "LATEST").is_file():
        initial = len(json.loads((out / "checkpoint" / (out / "checkpoint" / "LATEST").read_text().strip()
                                  / "state.json").read_text())["rows"])
    progress = _Progress(config.rounds, initial, enabled=not config.quiet and sys.stderr.isatty())
    try:
        rows = run_league(config, out, resume=args.resume, progress=progress)
    except LeagueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        progress.close()
    if not config.quiet:
        last = rows[-1] if rows else None
        if last:
            print(f"{config.run_name}: {len(rows)} rounds in {out}; last winner {last['winner']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
