"""Seconds per league round at the paper preset, training and evaluation apart, for both modes.

Usage::

    python benchmarks/bench_league.py [--rounds 6] [--seed 1] [--obstacle-speed 0.05] [--threads 1]
                                      [--modes semi-static simultaneous] [--paths fast sb3]
                                      [--repeats 1] [--learners default bare]

Runs ``--rounds`` rounds of the default league (preset ``maddpg``, full-length episodes, docs/environment.md#training-protocol
defaults) in semi-static and in simultaneous mode, one after the other in this process, into temporary
run directories (files are written as in a real run; the file time is reported apart). Prints per mode
the mean training seconds per round, evaluation seconds per round, their sum against the 1 s target, the
mean env steps per training episode, and the paper's figures for scale (13.1 s per S-MADDPG round and
22.4 s per MADDPG round, Table 4, on the paper's GPU machine). The first rounds only collect (the preset's
2,000 warm-up steps per team, no gradient step); the rounds that train are reported apart (``training
rounds``: seconds per round, min and median, and milliseconds per gradient step). For those rounds it also
prints a floor: the round's evaluation seconds per evaluation step times all the env steps of the round
(training and evaluation), i.e. what the round would take if a training step cost no more than an evaluation
step (which plays the same env, both teams' actors and priors, without the noise, SB3's loop and the replay
buffer) and the gradient steps cost nothing; a floor above the 0.4 s target means the per-step path (env and
actors) must get faster before any change to training can meet it. ``--threads`` sets torch's threads
(default 1, as the league's ``--threads``).

``--breakdown N`` also plays N evaluation episodes of a fresh league (round 0's policies: for the default learner
the intercept prior with an untrained residual) and splits the evaluation step's microseconds into both teams'
``FrozenPolicy.predict`` (the actor's forward pass and the prior), the game's step (``UAVGame.step``: the env's
physics, observations and rewards) and the rest (the team view, the episode loop), each timed by a wrapper
around those calls.

``--paths`` picks the code paths the models take, each measured in turn within one repeat (``--repeats``
times, so the comparison is paired on the same machine load; every path must play the same rounds, which the
script checks): ``fast`` (the default: the leaner ``train`` of ``policies.fast_update``) and ``sb3`` (SB3's own
``TD3.train``: the league's models, built as the league builds them, with ``fast_update = False``, the switch
``policies.fast_update`` reads at every ``train`` call). With several paths the training rounds of all repeats
are summarised per path at the end.

``--learners`` picks the league's learner, also measured in turn: ``default`` (the UAV scenario's training
defaults: the residual over the intercept prior at scale 0.25, zero-sum; every step also computes the prior for
the trained team and for a prior-flying opponent) and ``bare`` (the league's ``--training action_prior=null
--training zero_sum=false``: the paper's bare actor over the flow field, the league's default before the training
defaults).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time

import numpy as np
import torch

from selfplay.league import League, LeagueConfig
from selfplay.measure import pinned_threads
from selfplay.scenarios.uav import UAV_BARE_LEARNER

PAPER_SECONDS = {"semi-static": 13.1, "simultaneous": 22.4}
PATH_FAST_UPDATE = {"fast": True, "sb3": False}
"""The models' ``fast_update`` switch of each ``--paths`` choice (``policies.fast_update``)."""
LEARNERS = {"default": {}, "bare": dict(UAV_BARE_LEARNER)}
"""The league's training overrides (``--training``) of each ``--learners`` choice."""


def use_path(league: League, path: str) -> League:
    """Let the league's models take the code path ``path`` (:data:`PATH_FAST_UPDATE`); returns the league.

    ``fast_update`` is read at every ``train`` call, so switching it on a built model is building it with
    ``fast_update=...``: the league builds its models itself, the one way (``make_team_model``).
    """
    for model in league.models.values():
        model.fast_update = PATH_FAST_UPDATE[path]
    return league


def measure(mode: str, rounds: int, seed: int, speed: float, path: str = "fast",
            learner: str = "default") -> dict[str, float]:
    config = LeagueConfig(mode=mode, rounds=rounds, seed=seed, obstacle_speed=speed, quiet=True,
                          training_overrides=dict(LEARNERS[learner]))
    with tempfile.TemporaryDirectory() as out:
        league = use_path(League(config, out), path)
        eval_steps = _count_steps(league.eval_env)
        rows, file_seconds, round_eval_steps = [], [], []
        for r in range(1, rounds + 1):
            before = eval_steps[0]
            row = league.play_round(r)
            round_eval_steps.append(eval_steps[0] - before)
            start = time.perf_counter()
            league.write_round_files(row)
            file_seconds.append(time.perf_counter() - start)
            rows.append(row)
        league.close()
    training = [(row, steps) for row, steps in zip(rows, round_eval_steps) if row["gradient_steps"] > 0]
    training_rounds = [row for row, _ in training]
    train = [row["train_seconds"] for row in rows]
    evaluation = [row["eval_seconds"] for row in rows]
    episodes = sum(len(row["trained"].split("+")) for row in rows)
    return {
        "train": statistics.mean(train), "eval": statistics.mean(evaluation),
        "files": statistics.mean(file_seconds), "steps_per_episode": sum(r["env_steps"] for r in rows) / episodes,
        "train_per_episode": sum(train) / episodes, "trained_teams": episodes / rounds,
        "training_rounds": [row["train_seconds"] + row["eval_seconds"] for row in training_rounds],
        "ms_per_gradient_step": [1000 * row["train_seconds"] / row["gradient_steps"] for row in training_rounds],
        # the round if every training step cost what an evaluation step did and gradient steps were free
        "floor_rounds": [row["eval_seconds"] / steps * (row["env_steps"] + steps) for row, steps in training],
        "eval_us_per_step": [1e6 * row["eval_seconds"] / steps for row, steps in training],
        "rows": [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in rows],
    }


def _count_steps(env) -> list[int]:
    """Count ``env.step`` calls (the evaluation episodes' steps) in a one-item list, through a wrapper on the
    instance."""
    count = [0]
    step = env.step

    def counted(action):
        count[0] += 1
        return step(action)

    env.step = counted
    return count


def evaluation_breakdown(seed: int, speed: float, episodes: int, learner: str = "default") -> dict[str, float]:
    """Microseconds per evaluation step of a fresh league's evaluation episodes (``League.evaluate``, both teams
    frozen, the paper preset), split into both teams' ``FrozenPolicy.predict`` (actor and prior), the game's step
    (the env's physics, observations and rewards: ``UAVGame.step``) and the rest (the team view and the loop),
    timed by wrappers around those calls."""
    from selfplay.teamview.opponents import FrozenPolicy

    config = LeagueConfig(seed=seed, obstacle_speed=speed, rounds=episodes, quiet=True,
                          training_overrides=dict(LEARNERS[learner]))
    seconds = {"predict": 0.0, "game": 0.0}

    def timed(part, call):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                seconds[part] += time.perf_counter() - start
        return wrapper

    with tempfile.TemporaryDirectory() as out:
        league = League(config, out)
        env = league.eval_env
        steps = _count_steps(env)
        env.game.step = timed("game", env.game.step)
        predict = FrozenPolicy.predict
        FrozenPolicy.predict = timed("predict", predict)
        try:
            league.evaluate(0)  # warm-up, not counted
            steps[0], seconds["predict"], seconds["game"] = 0, 0.0, 0.0
            start = time.perf_counter()
            for episode in range(1, episodes + 1):
                league.evaluate(episode)
            total = time.perf_counter() - start
        finally:
            FrozenPolicy.predict = predict
            league.close()
    per_step = {part: 1e6 * value / steps[0] for part, value in seconds.items()}
    whole = 1e6 * total / steps[0]
    return {"step": whole, **per_step, "rest": whole - per_step["predict"] - per_step["game"],
            "steps": steps[0] / episodes}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--obstacle-speed", type=float, default=0.05)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--modes", nargs="+", default=["semi-static", "simultaneous"],
                        choices=["semi-static", "simultaneous"])
    parser.add_argument("--paths", nargs="+", default=["fast"], choices=list(PATH_FAST_UPDATE),
                        help="code paths, measured in turn in each repeat (module docstring)")
    parser.add_argument("--repeats", type=int, default=1, help="times each path is measured")
    parser.add_argument("--learners", nargs="+", default=["default"], choices=list(LEARNERS),
                        help="the league's learners, measured in turn in each repeat (module docstring)")
    parser.add_argument("--breakdown", type=int, default=0, metavar="EPISODES",
                        help="also time this many evaluation episodes of a fresh league, per step and by part "
                             "(module docstring)")
    args = parser.parse_args(argv)
    if args.breakdown < 0:
        parser.error(f"--breakdown must be >= 0, got {args.breakdown}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    with pinned_threads(args.threads):
        _measure(args)


def _measure(args: argparse.Namespace) -> None:
    print(f"python {platform.python_version()}, torch {torch.__version__} ({torch.get_num_threads()} threads), "
          f"numpy {np.__version__}; {args.rounds} rounds per mode, preset maddpg, seed {args.seed}")
    training: dict[tuple[str, str, str], list[float]] = {}
    # every path and repeat must give these rounds.csv rows (no timings)
    first_rows: dict[tuple[str, str], list[dict]] = {}
    variants = [(learner, path) for learner in args.learners for path in args.paths]
    for repeat in range(1, args.repeats + 1):
        for learner, path in variants:
            if len(variants) > 1 or args.repeats > 1:
                print(f"learner {learner}, path {path}, repeat {repeat}")
            results = {}
            for mode in args.modes:
                results[mode] = m = measure(mode, args.rounds, args.seed, args.obstacle_speed, path, learner)
                report(mode, m)
                training.setdefault((mode, learner, path), []).extend(m["training_rounds"])
                if m["rows"] != first_rows.setdefault((mode, learner), m["rows"]):
                    raise SystemExit(f"the {path} path played other {mode} rounds than the first run: a bug")
            if len(results) == 2:
                semi, simul = results["semi-static"], results["simultaneous"]
                print(f"  training time semi-static / simultaneous = {semi['train'] / simul['train']:.2f} "
                      f"(paper, Table 4 mean: {13.1 / 22.4:.2f})")
    if args.breakdown:
        for learner in args.learners:
            b = evaluation_breakdown(args.seed, args.obstacle_speed, args.breakdown, learner)
            print(f"evaluation step, learner {learner} ({args.breakdown} episodes of {b['steps']:.0f} steps): "
                  f"{b['step']:.0f} us = both teams' predict {b['predict']:.0f} us ({b['predict'] / b['step']:.0%}) "
                  f"+ the game's step {b['game']:.0f} us ({b['game'] / b['step']:.0%}) + the rest {b['rest']:.0f} us "
                  f"({b['rest'] / b['step']:.0%})")
    if len(variants) > 1 or args.repeats > 1:
        print("training rounds (train + eval), all repeats:")
        for (mode, learner, path), seconds in training.items():
            if seconds:
                print(f"  {mode:13s} {learner:8s} {path:15s} {len(seconds):3d} rounds: {min(seconds):.3f} s min, "
                      f"{statistics.median(seconds):.3f} s median")


def report(mode: str, m: dict) -> None:
    total = m["train"] + m["eval"]
    print(f"  {mode:13s} train {m['train']:.3f} s/round ({m['trained_teams']:.2f} teams/round, "
          f"{m['train_per_episode']:.3f} s per {m['steps_per_episode']:.0f}-step episode), "
          f"eval {m['eval']:.3f} s/round, round {total:.3f} s "
          f"({'meets' if total < 1.0 else 'misses'} the 1 s target), files {m['files']:.3f} s; "
          f"paper {PAPER_SECONDS[mode]} s/round = {PAPER_SECONDS[mode] / total:.1f}x ours")
    if m["training_rounds"]:
        rounds_s, step_ms = m["training_rounds"], m["ms_per_gradient_step"]
        print(f"    {len(rounds_s)} training rounds: {min(rounds_s):.3f} s min, {statistics.median(rounds_s):.3f} s "
              f"median per round (train + eval; target 0.4 s); {min(step_ms):.1f} ms min, "
              f"{statistics.median(step_ms):.1f} ms median of training seconds per gradient step")
        floor, per_step = m["floor_rounds"], m["eval_us_per_step"]
        print(f"    floor at the evaluation step's cost ({statistics.median(per_step):.0f} us median per evaluation "
              f"step; training steps at that cost, gradient steps free): {min(floor):.3f} s min, "
              f"{statistics.median(floor):.3f} s median per training round")


if __name__ == "__main__":
    main()
