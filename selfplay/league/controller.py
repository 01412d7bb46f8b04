"""The league: semi-static (S-MADDPG) and simultaneous (MADDPG) self-play (``docs/environment.md#training-protocol``).

A round:

1. *Training.* Semi-static: round 1 trains both teams, later rounds only the loser of the last evaluation
   (a tie trains both: there is no winner to keep). Simultaneous: both teams every round. A team trains
   for ``episodes_per_round`` episodes of its own training env (:func:`selfplay.league.training.make_team_env`)
   against a frozen copy of the other team's policy as it stood at the start of the round. With ``n_envs`` = B > 1
   the team collects from B arenas at once and trains until B x ``episodes_per_round`` episodes have ended in all;
   the episodes still in flight then are cut there.
2. *Evaluation.* Both current policies play ``eval_episodes`` episodes
   (:func:`selfplay.teamview.match.play_episode`) with Gaussian action noise ``eval_noise`` (default: the training
   noise; 0 = deterministic). The scenario decides who won (:func:`selfplay.measure.games.round_winner`): by
   default the team with the higher cumulative team reward (equal rewards are a tie); a scenario with an outcome
   of its own counts each episode's winner.

3. *Rating* (``rate_every`` > 0, default every 25 rounds and round 1): both teams play a fixed panel of scripted
   anchors on fixed seeds and get an OpenSkill rating on one scale across rounds and runs
   (:mod:`selfplay.league.rating`).

Opponent sampling (``opponents``): ``latest`` (the default) trains against the other team as it stood at the
round's start. ``pool`` is Unity ML-Agents' ghost-trainer sampling: each training episode meets that latest
opponent with probability ``latest_ratio``, otherwise one of the other team's last ``window`` saved snapshots
(rounds r − window .. r − 1 in round r, drawn uniformly; round r − 1's snapshot is the latest policy, so the
window includes it). rounds.csv then gains ``<team>_opponents``, the round of the snapshot each training episode
of that team met (0: the untrained initial policy of round 1).

Reproducibility: one seed derives every stream (:func:`selfplay.teamview.seeding.derive_seed`, with the purpose,
the round and the team in the key): model initialisation, each round's training streams, each evaluation episode's
hits and noise, the pool's draws. So a run resumed at round k replays rounds k+1... exactly, and the checkpoint
needs no random-generator state.

Run directory: ``config.json``, ``rounds.csv``, ``summary.json`` (the metrics, whole run and last 40 %),
``snapshots/<team>/round_XXX.safetensors`` (:mod:`selfplay.teamview.snapshots`), ``checkpoint/``
(:mod:`selfplay.league.checkpoint`), ``tensorboard/``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch as th

from policies.sb3_adapter import GradientStepCounter
from selfplay import scenarios
from selfplay.league.checkpoint import (Checkpoint, code_version, machine_facts, package_versions, prepare_run_dir,
                                        write_rounds_csv)
from selfplay.league.config import PURPOSE, LeagueConfig, LeagueError
from selfplay.league.metrics import summarize
from selfplay.league.rating import make_panel, rate, rated_round
from selfplay.measure.games import round_winner
from selfplay.league.training import (StopAfterEpisodes, is_on_policy, make_team_env, make_team_model,
                                      policy_is_finite, seed_training)
from selfplay.teamview.match import play_episode, team_env
from selfplay.teamview.opponents import FrozenPolicy, NoisyTeam
from selfplay.teamview.seeding import derive_seed
from selfplay.teamview.snapshots import atomic_write, save_snapshot, snapshot_path

__all__ = ["DivergenceError", "League", "draw_opponent_rounds", "run_league"]


class DivergenceError(RuntimeError):
    """Training produced NaN or inf; the last good round's files stay intact."""


def draw_opponent_rounds(seed: int, round_index: int, team_index: int, episodes: int, window: int,
                         latest_ratio: float) -> list[int]:
    """The round of the other team's snapshot each of a team's ``episodes`` training episodes in round
    ``round_index`` meets under ``pool`` sampling (module docstring): ``round_index - 1`` (the latest; 0 in
    round 1) with probability ``latest_ratio``, else one of rounds ``max(1, round_index - window) ..
    round_index - 1`` uniformly. ``team_index`` is the team's index in its scenario's teams."""
    rng = np.random.default_rng(derive_seed(seed, PURPOSE["opponents"], round_index, int(team_index)))
    latest = round_index - 1
    pool = list(range(max(1, round_index - window), round_index))
    draws = []
    for _ in range(episodes):
        use_latest = rng.random() < latest_ratio
        pick = int(rng.integers(len(pool))) if pool else 0
        draws.append(latest if use_latest or not pool else pool[pick])
    return draws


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
        self.train_envs = {team: make_team_env(config, team) for team in self.teams}
        self.eval_env = team_env(self.teams[0], self.scenario, self.env_config)  # reseeded per episode
        self.models = {team: make_team_model(config, team, self.train_envs[team], self.out / "tensorboard")
                       for team in self.teams}
        self.rows: list[dict[str, Any]] = []
        self.last_winner: str | None = None
        self.checkpoint = Checkpoint(self.out, self.teams)
        self._league_writer = None  # TensorBoard writer of the league scalars, opened at the first round
        self._snapshot_cache: dict[tuple[str, int], FrozenPolicy] = {}
        self._panel = None  # the rating panel, rated at the first rated round

    # ------------------------------------------------------------------ one round
    def trainers(self, round_index: int) -> tuple[str, ...]:
        """Teams that train in this round."""
        if self.config.mode == "simultaneous" or round_index == 1 or self.last_winner in (None, "tie"):
            return self.teams
        return (self.teams[1 - self.teams.index(self.last_winner)],)

    def opponent_schedule(self, team: str, round_index: int, latest: FrozenPolicy) -> tuple[list[Any], list[int]]:
        """(opponent of each training episode, the snapshot round it is) under ``pool`` sampling."""
        cfg = self.config
        enemy = self.teams[1 - self.teams.index(team)]
        rounds = draw_opponent_rounds(cfg.seed, round_index, self.teams.index(team), cfg.episodes_per_round,
                                      cfg.window, cfg.latest_ratio)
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

    def train_team(self, team: str, round_index: int, opponent: Any) -> tuple[int, int]:
        """Train one team for ``episodes_per_round`` episodes (an on-policy preset: one rollout) against
        ``opponent``, the other team's policy frozen at the start of the round (so in a round where both train, the
        second trainer never meets the first one's freshly trained weights), or against a list of opponents, one per
        episode.

        :returns: (arena steps, gradient steps: the optimizer steps counted while it trained,
            :class:`~policies.sb3_adapter.GradientStepCounter`).
        """
        model = self.models[team]
        env = self.train_envs[team]
        schedule = list(opponent) if isinstance(opponent, (list, tuple)) else None
        env.unwrapped.set_opponent(schedule[0] if schedule else opponent)
        seed_training(model, derive_seed(self.config.seed, PURPOSE["train"], round_index, self.teams.index(team)))
        # the next episode's opponent is set after the auto-reset, before its first step
        switch = (lambda ended: env.unwrapped.set_opponent(schedule[ended])) if schedule else None
        on_policy = is_on_policy(self.preset)
        callback = None if on_policy else StopAfterEpisodes(self.config.episodes_per_round * self.config.n_envs,
                                                              on_episode_end=switch)
        message = (f"training diverged: the {team} team's policy holds NaN or inf in round {round_index}; "
                   f"the files of round {round_index - 1} are intact and resumable")
        rollout = model.n_steps * model.n_envs if on_policy else 0
        try:
            with GradientStepCounter(model) as counter:
                if on_policy:  # one rollout and one update (selfplay.league.training)
                    model.learn(total_timesteps=rollout, reset_num_timesteps=False, tb_log_name=team,
                                progress_bar=False)
                else:
                    model.learn(total_timesteps=10 ** 9, callback=callback, reset_num_timesteps=False,
                                tb_log_name=team, progress_bar=False)
        except ValueError as exc:  # the env rejects the NaN actions of a diverged policy
            if policy_is_finite(model):
                raise
            raise DivergenceError(message) from exc
        if not policy_is_finite(model):
            raise DivergenceError(message)
        return (rollout if on_policy else callback.steps * self.config.n_envs), counter.steps

    def evaluate(self, round_index: int) -> dict[str, Any]:
        """Both current policies play ``eval_episodes`` episodes with evaluation noise."""
        cfg = self.config
        sigma = cfg.resolved_eval_noise
        first, second = self.teams
        totals = {first: 0.0, second: 0.0}
        facts = dict.fromkeys(self.scenario.fact_columns, 0)
        first_player = FrozenPolicy.from_model(self.models[first])
        second_player = FrozenPolicy.from_model(self.models[second])
        results = []
        for episode in range(cfg.eval_episodes):
            key = (round_index, episode)
            player = NoisyTeam(first_player, sigma, seed=derive_seed(cfg.seed, PURPOSE["noise"], *key, 0))
            opponent = NoisyTeam(second_player, sigma, seed=derive_seed(cfg.seed, PURPOSE["noise"], *key, 1))
            result = play_episode(self.eval_env, player, opponent, derive_seed(cfg.seed, PURPOSE["eval"], *key),
                                  noise=sigma)
            results.append(result)
            totals[first] += result.rewards[first]
            totals[second] += result.rewards[second]
            for column, value in result.facts.items():
                facts[column] += value
        if not all(math.isfinite(v) for v in totals.values()):
            raise DivergenceError(f"evaluation of round {round_index} produced a non-finite reward")
        winner = round_winner(self.scenario, results)
        return {f"{first}_reward": totals[first], f"{second}_reward": totals[second], "winner": winner, **facts}

    def play_round(self, round_index: int) -> dict[str, Any]:
        trainers = self.trainers(round_index)
        start = time.perf_counter()
        # every trainer's opponent is the other team as it stood at the round's start
        frozen_at_start = {team: FrozenPolicy.from_model(self.models[self.teams[1 - self.teams.index(team)]])
                           for team in trainers}
        env_steps = gradient_steps = 0
        met = {team: "" for team in self.teams}
        for team in trainers:
            opponent: Any = frozen_at_start[team]
            if self.config.opponents == "pool":
                opponent, rounds = self.opponent_schedule(team, round_index, frozen_at_start[team])
                met[team] = " ".join(str(r) for r in rounds)
            steps, updates = self.train_team(team, round_index, opponent)
            env_steps += steps
            gradient_steps += updates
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
        if self.config.rate_every:
            row.update(self.ratings(round_index))
        self.last_winner = result["winner"]
        return row

    def ratings(self, round_index: int) -> dict[str, Any]:
        """Both teams' ratings against the anchor panel in a rated round (:mod:`selfplay.league.rating`);
        empty cells in another."""
        if not rated_round(round_index, self.config.rate_every):
            return {f"{team}_{column}": "" for team in self.teams for column in ("rating", "rating_sigma")}
        if self._panel is None:
            self._panel = make_panel(self.scenario, self.env_config, self.config.resolved_eval_noise)
        out = {}
        for team in self.teams:
            mu, sigma = rate(FrozenPolicy.from_model(self.models[team]), team, self._panel)
            out.update({f"{team}_rating": mu, f"{team}_rating_sigma": sigma})
        return out

    # ------------------------------------------------------------------ files
    def write_round_files(self, row: dict[str, Any]) -> None:
        """Snapshots, then the checkpoint (the commit point), then rounds.csv and summary.json."""
        r = row["round"]
        for team in self.teams:
            save_snapshot(self.models[team], snapshot_path(self.out, team, r), parts=("actor",), preset=self.preset,
                          env_config=self.env_config, scenario=self.config.scenario, team=team, round_index=r)
        self.rows.append(row)
        self.checkpoint.write(r, self.models, {"last_winner": self.last_winner, "rows": self.rows})
        write_rounds_csv(self.out / "rounds.csv", self.rows, self.fields)
        summary = summarize(self.rows)
        atomic_write(self.out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=2)))
        self.log_tensorboard(row)

    def restore(self) -> int:
        """Load the last completed round's checkpoint; returns that round (0 if none)."""
        restored = self.checkpoint.restore(type(self.models[self.teams[0]]), self.train_envs, self.config.device)
        if restored is None:
            return 0
        models, state = restored
        for team, model in models.items():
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
        for team in self.teams:
            if row.get(f"{team}_rating", "") != "":
                logger.add_scalar(f"league/{team}_rating", row[f"{team}_rating"], r)
        logger.flush()

    def close(self) -> None:
        if self._league_writer is not None:
            self._league_writer.close()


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
