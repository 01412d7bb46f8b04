"""Does training make a team stronger than the flow field? A learning curve against the ``idle`` team.

Usage::

    python benchmarks/bench_learning.py [--algo maddpg] [--steps 50000] [--eval-every 10000]
        [--eval-episodes 100] [--eval-noise 0.1] [--seed 0] [--team red] [--preset KEY=VALUE ...]
        [--training KEY=VALUE ...] [--env KEY=VALUE ...] [--train-opponent-noise 0] [--also-target]
        [--select-episodes M] [--select-every N] [--threads 1] [--out DIR]

The learner is the league's. ``--algo``, ``--preset``, ``--training`` and ``--env`` are the league's flags of the same
names (``docs/guide.md#league-flags``; an ``--env obstacle_max_speed=V`` is the league's ``--obstacle-speed V``): they
make a :class:`~selfplay.league.config.LeagueConfig`, and :func:`~selfplay.league.training.make_team_env` and
:func:`~selfplay.league.training.make_team_model` build the team's training env and model from it, as the league
builds them. So by default the actor learns a residual over the scripted ``intercept`` team at a quarter of the
authority on the zero-sum training reward (the drones' training defaults,
:data:`selfplay.scenarios.uav.UAV_TRAINING_DEFAULTS`), and step 0 (action 0) is the intercept team itself;
``--training action_prior=null --training zero_sum=false`` trains the paper's bare actor over the flow field, whose
step 0 is the flow field (idle). Every evaluation and validation flies the actor as training flew it
(:class:`~selfplay.teamview.opponents.FrozenPolicy` adds the prior the policy records).

Training. The red team (``--team blue``: the blue one) trains against ``idle`` (the pure flow field) for ``--steps``
env steps (``--train-opponent-noise S``: idle plays with Gaussian action noise of std S in training, as the
evaluation's idle does; default 0). The model is seeded from ``--seed`` and the team, and the training streams as
the league seeds its first round (:func:`~selfplay.league.training.seed_training`), so one seed gives one run: the
training of :func:`selfplay.league.train_team` with the same arguments, whatever is evaluated along the way (each
evaluation leaves the global random streams as it found them).

Evaluation. Before training (step 0) and every ``--eval-every`` steps the actor plays ``--eval-episodes`` episodes
against ``idle`` (:func:`selfplay.teamview.match.play_match`, through
:func:`selfplay.analysis.evaluation.evaluate_matchup`) on fixed seeds (10,000 + k, the same at every point and for
every run), in its own seat, both teams with action noise ``--eval-noise`` (σ 0.1, as the league evaluates), and
the script prints, from the trained team's side:

* the margin over idle: the mean own − enemy cumulative team reward (the reported reward, never the training
  reward; ``docs/environment.md#rewards``) with a 95 % Student-t interval;
* the win rate against idle with a 95 % Wilson interval (idle against idle on the same seeds is printed first: a
  coin flip up to the noise);
* kills per episode with a 95 % t interval, and the trained team's kills minus idle's paired by evaluation seed
  (``vs idle``, with its 95 % t interval; each point stores its ``episode_kills``), and losses per episode;
* the share of saturated action entries (``|a| > 0.95``, deterministic actions).

``--also-target``: every point also evaluates the target actor (the Polyak average, τ, of the actor that the
critic's targets use) on the same seeds, printed as ``target`` and stored as ``target_curve``.

Checkpoint selection (``--select-episodes M``, off by default): every ``--select-every`` env steps (default: every
point) the online and the target actor play ``M`` validation episodes against idle on other seeds (20,000 + k,
never the evaluation seeds); the best actor seen so far (highest validation win rate, then margin) is kept, and at
every point it is evaluated on the evaluation seeds, printed as ``selected`` and stored as ``selected_curve`` (each
point names the step and the actor it keeps, and its validation figures). The validation episodes are env steps that
train nothing; the run prints how many.

Files: ``curve.csv``, ``curve.json`` (the run's arguments, the resolved preset, training settings and env config,
the machine, every point) and ``curve.png`` in ``--out`` (default ``runs/bench_learning/<algo>_seed<seed>``);
``benchmarks/summarize_learning.py`` puts several seeds side by side. What the runs measured, and the options
removed since, are in ``docs/experiments.md``. Nothing is asserted: the figures are measured.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import platform
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from envs.config import UAVConfig, parse_env_overrides
from selfplay import scenarios
from selfplay.analysis.evaluation import ActionRecorder, episode_kills, evaluate_matchup, summarize_matches
from selfplay.measure import paired_t_interval
from selfplay.league.checkpoint import machine_facts
from selfplay.league.cli import parse_overrides
from selfplay.league.config import PURPOSE, LeagueConfig, LeagueError
from selfplay.league.training import make_team_env, make_team_model, seed_training
from selfplay.teamview.opponents import FrozenPolicy, IdleTeam, NoisyTeam
from selfplay.teamview.seeding import derive_seed

EVAL_SEED_BASE = 10_000
VALIDATION_SEED_BASE = 20_000
FIELDS = ("steps", "seconds", "margin", "margin_low", "margin_high", "win_rate", "win_rate_low", "win_rate_high",
          "ties", "kills", "losses", "red_reward", "saturated_share")
ACTORS = ("online", "target")
"""The actors a point can play: the one that trains, and its Polyak average the critic's targets use."""


def league_config(algo: str = "maddpg", seed: int = 0, preset: list[str] | None = None,
                  training: list[str] | None = None, env: list[str] | None = None) -> LeagueConfig:
    """The league's configuration of a run: ``--algo``, ``--seed`` and the ``KEY=VALUE`` pairs of ``--preset``,
    ``--training`` and ``--env`` (``obstacle_max_speed`` is the league's ``obstacle_speed``), validated as the
    league validates them.

    :raises ValueError: for a bad pair or value, naming it.
    """
    try:
        env_overrides = parse_env_overrides(env or [])
        speed = env_overrides.pop("obstacle_max_speed", LeagueConfig.obstacle_speed)
        return LeagueConfig(algo=algo, seed=seed, obstacle_speed=speed, env=env_overrides, quiet=True,
                            preset_overrides=parse_overrides(preset or [], "--preset"),
                            training_overrides=parse_overrides(training or [], "--training"))
    except LeagueError as exc:
        raise ValueError(str(exc)) from exc


def build(config: LeagueConfig, team: str, opponent_noise: float = 0.0):
    """(training env, model) of ``team`` under ``config``, built and seeded as the league's first round builds and
    seeds them, with ``idle`` as the opponent (``opponent_noise`` > 0: with Gaussian action noise of that std, from
    its own stream of the run seed)."""
    teams = scenarios.get(config.scenario).teams
    env = make_team_env(config, team)
    view = env.unwrapped
    if opponent_noise > 0:
        noise_seed = derive_seed(config.seed, PURPOSE["noise"], 0, teams.index(team))
        view.set_opponent(NoisyTeam(IdleTeam(view.enemy_action_dim), opponent_noise, seed=noise_seed))
    else:
        view.set_opponent("idle")
    model = make_team_model(config, team, env)
    seed_training(model, derive_seed(config.seed, PURPOSE["train"], 1, teams.index(team)))
    return env, model


@contextlib.contextmanager
def training_streams_kept():
    """Inside, draw freely: on leaving, the global streams training draws from (numpy's, torch's CPU generator and
    Python's) are as they were on entering. Freezing an actor draws from torch's (a fresh actor's initialisation),
    which ``matd3``'s target smoothing noise draws from too: an evaluation in between changes no training."""
    numpy_state, python_state = np.random.get_state(), random.getstate()
    try:
        with torch.random.fork_rng(devices=[]):
            yield
    finally:
        np.random.set_state(numpy_state)
        random.setstate(python_state)


def frozen_actor(model, actor: str = "online") -> FrozenPolicy:
    """A frozen copy of the model's ``online`` actor or of its ``target`` actor, flown as the model flies (over
    the prior its policy records)."""
    if actor not in ACTORS:
        raise ValueError(f"actor must be one of {ACTORS}, got {actor!r}")
    player = FrozenPolicy.from_model(model)
    if actor == "target":
        player.actor.load_state_dict(model.policy.actor_target.state_dict())
    return player


def evaluate(player, config: UAVConfig, episodes: int, noise: float, steps: int, seconds: float,
             team: str = "red", seed_base: int = EVAL_SEED_BASE) -> dict:
    """``player`` flies ``team`` against idle on the fixed seeds ``seed_base + k``; the figures from ``team``'s
    side (``env_steps``: the episodes' length summed)."""
    recorder = ActionRecorder(player)
    idle = IdleTeam(3 * config.n_per_team)
    pair = (recorder, idle) if team == "red" else (idle, recorder)
    rows = evaluate_matchup(*pair, config, [seed_base + k for k in range(episodes)], noise)
    return {"steps": steps, "seconds": seconds, **summarize_matches(rows, recorder, team=team),
            "env_steps": int(sum(row["steps"] for row in rows)), "episode_kills": tuple(episode_kills(rows, team))}


class CheckpointSelection:
    """Keeps the best actor seen so far by its validation figures (win rate, then margin) against idle."""

    def __init__(self, config: UAVConfig, episodes: int, noise: float, team: str) -> None:
        self.config, self.episodes, self.noise, self.team = config, episodes, noise, team
        self.best: FrozenPolicy | None = None
        self.best_key: tuple[float, float] | None = None
        self.best_from: dict = {}
        self.validation_env_steps = 0
        self.offers = 0
        self.changed = False

    def offer(self, model, steps: int, seconds: float) -> None:
        """Validate the model's online and target actors; keep either if it beats the kept one."""
        self.changed = False
        self.offers += 1
        for actor in ACTORS:
            player = frozen_actor(model, actor)
            point = evaluate(player, self.config, self.episodes, self.noise, steps, seconds, self.team,
                             seed_base=VALIDATION_SEED_BASE)
            self.validation_env_steps += point["env_steps"]
            key = (point["win_rate"], point["margin"])
            if self.best_key is None or key > self.best_key:
                self.best, self.best_key, self.changed = player, key, True
                self.best_from = {"kept_step": steps, "kept_actor": actor, "validation_win_rate": point["win_rate"],
                                  "validation_margin": point["margin"]}


def kills_against_idle(point: dict, baseline: dict) -> dict:
    """``point`` with its kills per episode minus idle's, paired by evaluation seed (the same initial state; both
    flew the same seat against idle): ``kills_gain`` and its 95 % t interval ``kills_gain_low`` / ``_high``."""
    gain, low, high = paired_t_interval(point["episode_kills"], baseline["episode_kills"])
    return {**point, "kills_gain": gain, "kills_gain_low": low, "kills_gain_high": high}


def print_point(point: dict, label: str) -> None:
    gain = (f" (vs idle {point['kills_gain']:+.2f} [{point['kills_gain_low']:+.2f}, {point['kills_gain_high']:+.2f}])"
            if "kills_gain" in point else "")
    print(f"{label:>12}  margin {point['margin']:+8.1f} [{point['margin_low']:+7.1f}, {point['margin_high']:+7.1f}]"
          f"  win {100 * point['win_rate']:5.1f} % [{100 * point['win_rate_low']:4.1f}, "
          f"{100 * point['win_rate_high']:4.1f}]  kills {point['kills']:.2f} [{point['kills_low']:.2f}, "
          f"{point['kills_high']:.2f}]{gain}  losses {point['losses']:.2f}"
          f"  saturated {100 * point['saturated_share']:5.1f} %", flush=True)


def plot(points: list[dict], baseline: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [p["steps"] for p in points]
    fig, (ax_margin, ax_win) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax_margin.fill_between(steps, [p["margin_low"] for p in points], [p["margin_high"] for p in points], alpha=0.3)
    ax_margin.plot(steps, [p["margin"] for p in points], marker="o", label="trained vs idle")
    ax_margin.axhline(baseline["margin"], color="grey", linestyle="--", label="idle vs idle")
    ax_margin.set_xlabel("env steps")
    ax_margin.set_ylabel("margin over idle (own − enemy)")
    ax_margin.legend()
    ax_win.fill_between(steps, [100 * p["win_rate_low"] for p in points], [100 * p["win_rate_high"] for p in points],
                        alpha=0.3)
    ax_win.plot(steps, [100 * p["win_rate"] for p in points], marker="o")
    ax_win.axhline(100 * baseline["win_rate"], color="grey", linestyle="--")
    ax_win.axhline(65, color="red", linestyle=":", label="65 % target")
    ax_win.set_xlabel("env steps")
    ax_win.set_ylabel("win rate against idle, %")
    ax_win.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_learning.py", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="maddpg", help="preset of policies.presets (the league's --algo)")
    parser.add_argument("--steps", type=int, default=50_000, help="training env steps")
    parser.add_argument("--eval-every", type=int, default=10_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100, help="evaluation episodes per point")
    parser.add_argument("--eval-noise", type=float, default=0.1, help="evaluation action noise of both teams")
    parser.add_argument("--seed", type=int, default=0, help="the one seed the model and the training derive from")
    parser.add_argument("--team", default="red", help="the team that trains (red or blue); margins from its side")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE",
                        help="algorithm preset override (repeatable; the league's --preset)")
    parser.add_argument("--training", action="append", default=[], metavar="KEY=VALUE",
                        help="training env setting over the scenario's defaults (repeatable; the league's --training), "
                             "e.g. action_prior=null zero_sum=false for the bare actor")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="UAVConfig override (repeatable; the league's --env, obstacle_max_speed included)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", default=None, help="output folder")
    parser.add_argument("--also-target", action="store_true",
                        help="also evaluate the target actor (the Polyak average of the actor) at every point")
    parser.add_argument("--train-opponent-noise", type=float, default=0.0,
                        help="action noise of the idle team in the training episodes (0: the pure flow field; the "
                             "evaluation's idle always plays with --eval-noise)")
    parser.add_argument("--select-episodes", type=int, default=0,
                        help="checkpoint selection: validation episodes per point (0: off)")
    parser.add_argument("--select-every", type=int, default=None,
                        help="env steps between validations of checkpoint selection (default: --eval-every; must "
                             "divide it)")
    args = parser.parse_args(argv)
    try:
        for name in ("steps", "eval_every", "eval_episodes", "threads"):
            if getattr(args, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        if not args.eval_noise >= 0:
            raise ValueError(f"--eval-noise must be >= 0, got {args.eval_noise}")
        if not args.train_opponent_noise >= 0:
            raise ValueError(f"--train-opponent-noise must be >= 0, got {args.train_opponent_noise}")
        if args.select_episodes < 0:
            raise ValueError(f"--select-episodes must be >= 0, got {args.select_episodes}")
        if args.select_every is None:
            args.select_every = args.eval_every
        if args.select_every < 1 or args.eval_every % args.select_every:
            raise ValueError(f"--select-every must be >= 1 and divide --eval-every ({args.eval_every}), "
                             f"got {args.select_every}")
        league = league_config(args.algo, args.seed, args.preset, args.training, args.env)
        teams = scenarios.get(league.scenario).teams
        if args.team not in teams:
            raise ValueError(f"--team must be one of {', '.join(teams)}, got {args.team!r}")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    out = Path(args.out) if args.out else Path("runs") / "bench_learning" / f"{args.algo}_seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)

    preset, training, config = league.preset(), league.training(), league.env_config()
    _, model = build(league, args.team, args.train_opponent_noise)
    print(f"preset {preset}\ntraining {training}\nenv overrides {parse_env_overrides(args.env)}; "
          f"{platform.processor() or platform.machine()}, torch threads {args.threads}", flush=True)

    def point_of(player, steps: int, seconds: float) -> dict:
        return evaluate(player, config, args.eval_episodes, args.eval_noise, steps, seconds, args.team)

    with training_streams_kept():
        baseline = point_of(IdleTeam(3 * config.n_per_team), 0, 0.0)
        print_point(baseline, "idle")
        points = [kills_against_idle(point_of(frozen_actor(model), 0, 0.0), baseline)]
        print_point(points[0], "step 0")
    trained, seconds = 0, 0.0
    extra_actors = ["target"] if args.also_target else []
    extra_points: dict[str, list[dict]] = {actor: [] for actor in extra_actors}
    selection = (CheckpointSelection(config, args.select_episodes, args.eval_noise, args.team)
                 if args.select_episodes else None)
    selected_points: list[dict] = []
    kept_changed = False  # the kept actor changed since its last evaluation
    while trained < args.steps:
        chunk = min(args.eval_every - trained % args.eval_every, args.steps - trained)
        if selection is not None:
            chunk = min(chunk, args.select_every - trained % args.select_every)
        start = time.perf_counter()
        model.learn(chunk, reset_num_timesteps=False, progress_bar=False)
        seconds += time.perf_counter() - start
        trained += chunk
        with training_streams_kept():  # what is validated and evaluated changes no training
            if selection is not None and (trained % args.select_every == 0 or trained == args.steps):
                selection.offer(model, trained, seconds)
                kept_changed = kept_changed or selection.changed
            if trained % args.eval_every and trained != args.steps:
                continue
            points.append(kills_against_idle(point_of(frozen_actor(model), trained, seconds), baseline))
            print_point(points[-1], f"step {trained}")
            for actor in extra_actors:
                extra_points[actor].append(kills_against_idle(point_of(frozen_actor(model, actor), trained, seconds),
                                                              baseline))
                print_point(extra_points[actor][-1], actor)
            if selection is not None:
                if kept_changed or not selected_points:
                    point = kills_against_idle(point_of(selection.best, trained, seconds), baseline)
                else:  # the same kept actor: the same evaluation
                    point = {**selected_points[-1], "steps": trained, "seconds": seconds}
                kept_changed = False
                selected_points.append({**point, **selection.best_from})
                print_point(selected_points[-1], "selected")
                print(f"{'':>12}  kept: the {selection.best_from['kept_actor']} actor of step "
                      f"{selection.best_from['kept_step']} (validation win {100 * selection.best_key[0]:.0f} %)",
                      flush=True)
    print(f"training: {trained} env steps in {seconds:.0f} s ({trained / seconds:.0f} steps/s)")
    if selection is not None:
        print(f"checkpoint selection: {selection.validation_env_steps} validation env steps (no training), "
              f"{args.select_episodes} episodes x {len(ACTORS)} actors x {selection.offers} validations")

    with open(out / "curve.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        for point in points:
            writer.writerow({k: point[k] for k in FIELDS})
    record = {"args": vars(args), "preset": dataclasses.asdict(preset), "training": training.to_dict(),
              "env": config.to_dict(), "machine": machine_facts(), "baseline": baseline, "curve": points}
    for actor in extra_actors:
        record[f"{actor}_curve"] = extra_points[actor]
    if selection is not None:
        record["selected_curve"] = selected_points
        record["validation_env_steps"] = selection.validation_env_steps
    (out / "curve.json").write_text(json.dumps(record, indent=2))
    plot(points, baseline, out / "curve.png",
         f"{args.algo} {' '.join(args.preset)} {' '.join(args.training)} {' '.join(args.env)}")
    print(f"wrote {out}/curve.csv, curve.json, curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
