"""Our MADDPG on MPE predator-prey (``mpe2_simple_tag``: 3 adversaries, 1 good agent, 2 obstacles,
continuous actions, 25-step episodes).

Measures, for each seed:

1. the adversaries trained with the ``maddpg`` preset against frozen scripted prey, ``random`` (uniform
   actions) and ``flee`` (runs from the adversaries, weighted by 1/d², and back toward the centre near the
   edge); touches per episode (one adversary's return / 10) on fixed evaluation seeds every
   ``--eval-every`` steps, from the untrained team (step 0) on;
2. the good agent trained against the frozen adversaries of the ``flee`` run: touches per episode along
   its training (lower is better for it);
3. a short semi-static and simultaneous league on ``mpe2_simple_tag`` (rounds, wins, touches).

Prints means with 95 % Student-t intervals over the seeds (``selfplay.measure.t_interval``).

    python3 benchmarks/bench_mpe.py                      # defaults: about 5-10 min on one core
    python3 benchmarks/bench_mpe.py --seeds 0 1 --steps 3000 --eval-every 1500 --league-rounds 4
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies.presets import PRESETS, AlgoPreset, make_model  # noqa: E402
from selfplay import scenarios  # noqa: E402
from selfplay.league import LeagueConfig, LeagueError, run_league  # noqa: E402
from selfplay.league.cli import parse_overrides  # noqa: E402
from selfplay.measure import t_interval  # noqa: E402
from selfplay.teamview.opponents import FrozenPolicy, RandomTeam  # noqa: E402
from selfplay.teamview.team_env import TeamEnv  # noqa: E402

SCENARIO = "mpe2_simple_tag"
EVAL_SEED_BASE = 10_000


class FleeingPrey:
    """The good agent runs from the adversaries (repulsion weighted by 1/d²) and back toward the centre when
    it nears the edge. Its observation (mpe2 simple_tag): own velocity (2), own position (2), the obstacles'
    relative positions (2 x 2), the adversaries' relative positions (3 x 2)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        position, adversaries = obs[2:4], obs[8:14].reshape(3, 2)
        distance2 = np.maximum((adversaries ** 2).sum(axis=1, keepdims=True), 1e-3)
        push = -(adversaries / distance2).sum(axis=0)
        push = push / max(np.linalg.norm(push), 1e-9)
        if np.linalg.norm(position) > 0.8:
            push = push - position / np.linalg.norm(position)
        force = np.clip(push, -1.0, 1.0)
        # mpe2's action [no_action, left, right, down, up] in [0, 1], reached from [-1, 1] by (a + 1) / 2
        box = np.array([0.0, max(-force[0], 0.0), max(force[0], 0.0), max(-force[1], 0.0), max(force[1], 0.0)])
        return (2.0 * box - 1.0).astype(np.float32), state


def touches_per_episode(team: str, player, opponent, episodes: int) -> float:
    """Mean touches per episode over the fixed evaluation seeds, both sides deterministic."""
    env = TeamEnv(team, opponent, scenario=SCENARIO)
    total = 0
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_BASE + episode)
        done = False
        while not done:
            action, _ = player.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        total += env.episode_facts()["touches"]
    return total / episodes


def train_curve(team: str, opponent, seed: int, steps: int, every: int, episodes: int, preset: AlgoPreset):
    """(curve of (step, touches/episode), trained model)."""
    env = TeamEnv(team, opponent, scenario=SCENARIO)
    model = make_model(preset, env, seed=seed, overrides={"verbose": 0})
    env.reset(seed=seed)
    curve = [(0, touches_per_episode(team, FrozenPolicy.from_model(model), opponent, episodes))]
    done = 0
    while done < steps:
        chunk = min(every, steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        curve.append((done, touches_per_episode(team, FrozenPolicy.from_model(model), opponent, episodes)))
    return curve, model


def interval_text(values) -> str:
    values = list(values)
    ci = t_interval(values)
    if ci is None:
        return f"{np.mean(values):.2f} (one seed)"
    return f"{ci[0]:.2f} [{ci[1]:.2f}, {ci[2]:.2f}]"


def run_seed(job: tuple[int, AlgoPreset, int, int, int, int]) -> dict[str, list]:
    """The three curves of one seed (adversaries vs random prey, vs fleeing prey, then the good agent vs
    the fleeing run's frozen adversaries); one process per seed with ``--workers``."""
    seed, preset, steps, every, episodes, threads = job
    th.set_num_threads(threads)
    curves: dict[str, list] = {}
    for prey in ("random", "flee"):
        opponent = RandomTeam(5, seed=seed) if prey == "random" else FleeingPrey()
        curves[prey], model = train_curve("adversary", opponent, seed, steps, every, episodes, preset)
    predators = FrozenPolicy.from_model(model)  # the flee run's trained adversaries
    curves["prey"], _ = train_curve("good", predators, seed, steps, every, episodes, preset)
    return curves


CURVE_TITLES = (("random", "adversaries trained vs random prey"),
                ("flee", "adversaries trained vs fleeing prey"),
                ("prey", "good agent trained vs frozen adversaries (lower = better prey)"))


def write_outputs(out: Path, seeds: list[int], per_seed: list[dict[str, list]], header: str) -> None:
    """curves.csv (one row per curve, seed and point), curves.json and curves.png (means with 95 % t bands)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "curves.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["curve", "seed", "env_steps", "touches_per_episode"])
        for seed, curves in zip(seeds, per_seed):
            for name, _ in CURVE_TITLES:
                for step, touches in curves[name]:
                    writer.writerow([name, seed, step, f"{touches:.6g}"])
    (out / "curves.json").write_text(json.dumps({"header": header, "seeds": seeds, "curves": per_seed}, indent=1))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharex=True)
    for ax, (name, title) in zip(axes, CURVE_TITLES):
        steps = [s for s, _ in per_seed[0][name]]
        values = np.array([[t for _, t in curves[name]] for curves in per_seed])
        means = values.mean(axis=0)
        ax.plot(steps, means, marker="o")
        if len(per_seed) > 1:
            bands = [t_interval(values[:, k]) for k in range(len(steps))]
            ax.fill_between(steps, [b[1] for b in bands], [b[2] for b in bands], alpha=0.25)
        ax.axhline(means[0], color="grey", linestyle="--", label="untrained (step 0)")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel("touches per episode")
        ax.legend(fontsize=8)
    fig.suptitle(textwrap.fill(header, 180), fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=10000, help="training env steps per run (25 per episode)")
    parser.add_argument("--eval-every", type=int, default=2500)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--learning-starts", type=int, default=1000, help="the preset's warm-up steps")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE",
                        help="maddpg preset field override, as the league's --preset (e.g. actor_hidden=[64,64])")
    parser.add_argument("--league-rounds", type=int, default=10)
    parser.add_argument("--league-episodes", type=int, default=1, help="training episodes per round in the league")
    parser.add_argument("--workers", type=int, default=1, help="processes, one seed each")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per process")
    parser.add_argument("--out", default=None, help="folder for curves.csv / curves.json / curves.png")
    args = parser.parse_args(argv)
    for name in ("steps", "eval_every", "eval_episodes", "league_rounds", "league_episodes", "workers", "threads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.learning_starts < 0:
        parser.error(f"--learning-starts must be >= 0, got {args.learning_starts}")
    try:
        # the plain maddpg preset under the flags, not the scenario's defaults (the figures of the docs were made so)
        plain = {k: list(v) if isinstance(v, tuple) else v for k, v in
                 ((k, getattr(PRESETS["maddpg"], k)) for k in scenarios.get(SCENARIO).preset_defaults)}
        overrides = {**plain, "learning_starts": args.learning_starts, **parse_overrides(args.preset, "--preset")}
        preset = LeagueConfig(scenario=SCENARIO, preset_overrides=overrides).preset()  # validated before training
    except LeagueError as exc:
        parser.error(str(exc))
    th.set_num_threads(args.threads)
    start = time.perf_counter()
    header = (f"{SCENARIO}: 3 adversaries vs 1 good agent, 25 steps, continuous; maddpg preset with {overrides}; "
              f"seeds {args.seeds}; {args.eval_episodes} evaluation episodes per point")
    print(header + "; touches per episode, mean [95 % t interval over seeds]")
    jobs = [(seed, preset, args.steps, args.eval_every, args.eval_episodes, args.threads) for seed in args.seeds]
    if args.workers > 1:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
            per_seed = pool.map(run_seed, jobs)
    else:
        per_seed = [run_seed(job) for job in jobs]
    for seed, curves in zip(args.seeds, per_seed):
        for name, title in CURVE_TITLES:
            print(f"  seed {seed}, {title}: " + ", ".join(f"{s}: {t:.2f}" for s, t in curves[name]))
    for name, title in CURVE_TITLES:
        steps = [s for s, _ in per_seed[0][name]]
        cells = [f"{s}: {interval_text(c[name][k][1] for c in per_seed)}" for k, s in enumerate(steps)]
        print(f"{title}: " + "; ".join(cells), flush=True)
    if args.out:
        write_outputs(Path(args.out), args.seeds, per_seed, header)
        print(f"wrote {args.out}/curves.csv, curves.json, curves.png")
    for mode in ("semi-static", "simultaneous"):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            config = LeagueConfig(scenario=SCENARIO, mode=mode, rounds=args.league_rounds, seed=args.seeds[0],
                                  episodes_per_round=args.league_episodes, eval_episodes=1, eval_noise=None,
                                  preset_overrides=overrides, quiet=True)
            rows = run_league(config, Path(tmp) / "run")
            wins = {w: sum(r["winner"] == w for r in rows) for w in ("adversary", "good", "tie")}
            touches = [r["touches"] for r in rows]
            tenth = max(1, len(rows) // 10)
            print(f"league {mode}, {len(rows)} rounds x {args.league_episodes} training episodes, seed "
                  f"{args.seeds[0]}: wins adversary/good/tie {wins['adversary']}/{wins['good']}/{wins['tie']}, "
                  f"touches per evaluation episode first {tenth} rounds {np.mean(touches[:tenth]):.2f}, "
                  f"last {tenth} {np.mean(touches[-tenth:]):.2f}, {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"total {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
