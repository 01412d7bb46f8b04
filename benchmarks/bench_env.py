"""Steps per second of the UAV confrontation env against mpe2's simple_tag, under random actions.

Usage::

    python benchmarks/bench_env.py [--steps 40000] [--seed 0] [--repeats 3] [--mpe-max-cycles 300]
                                   [--chunk-seconds 0.25]

Measures, in one run and with the same loop for each env (one ``rng.uniform`` call per step over the
stacked ``(live agents, action dim)`` shape, split into the action dict; step; reset when no agent is
left):

* ``ours``  -- ``uav_confrontation_v0.parallel_env()`` (4v4, ``obs_mode="extended"``);
* ``paper`` -- the same env with ``obs_mode="paper"``;
* ``mpe2``  -- ``simple_tag_v4.parallel_env(num_good=4, num_adversaries=4, num_obstacles=3,
  continuous_actions=True, max_cycles=...)``.

After a short warm-up, which also estimates each env's speed, every repeat gives the envs turns in
rotation: in each turn an env runs its own number of steps, sized to take about ``--chunk-seconds``
(timed with ``time.perf_counter``), and the rounds go on until ``ours`` has run about ``--steps`` steps. So
every env runs for about the same time, interleaved finely, and a slow spell of a shared machine hits them
alike rather than whichever happened to be running. Each repeat gives one rate per env and one ratio
ours / mpe2; the medians over ``--repeats`` are reported against the 5x target.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from envs import uav_confrontation_v0  # noqa: E402

TARGET_RATIO = 5.0
WARMUP_STEPS = 500


def make_ours(obs_mode: str = "extended"):
    return uav_confrontation_v0.parallel_env(obs_mode=obs_mode)


def make_mpe(max_cycles: int):
    from mpe2 import simple_tag_v4

    return simple_tag_v4.parallel_env(num_good=4, num_adversaries=4, num_obstacles=3,
                                      continuous_actions=True, max_cycles=max_cycles)


def action_bounds(env):
    """(low, high, dim) shared by every agent's Box action space (asserted homogeneous)."""
    spaces = [env.action_space(a) for a in env.possible_agents]
    first = spaces[0]
    for space in spaces[1:]:
        if space.shape != first.shape or not (np.array_equal(space.low, first.low)
                                              and np.array_equal(space.high, first.high)):
            raise ValueError("the benchmark loop needs one action space shared by every agent")
    return first.low.astype(np.float64), first.high.astype(np.float64), first.shape[0]


def run_steps(env, n_steps: int, rng: np.random.Generator, seed: int) -> tuple[float, int]:
    """Step ``env`` ``n_steps`` times with random actions; return (seconds, episodes reset)."""
    low, high, dim = action_bounds(env)
    if not env.agents:
        env.reset(seed=seed)
    resets = 0
    uniform = rng.uniform
    start = time.perf_counter()
    for _ in range(n_steps):
        agents = env.agents
        actions = uniform(low, high, (len(agents), dim)).astype(np.float32)
        env.step(dict(zip(agents, actions)))
        if not env.agents:
            env.reset()
            resets += 1
    return time.perf_counter() - start, resets


def measure_round_robin(benches: dict, rngs: dict, rounds: int, chunk_steps: dict, seed: int) -> dict:
    """``rounds`` rounds in which each env in turn runs ``chunk_steps[name]`` steps; per env returns
    ``(steps, seconds, resets)``."""
    seconds = dict.fromkeys(benches, 0.0)
    resets = dict.fromkeys(benches, 0)
    for _ in range(rounds):
        for name, env in benches.items():
            elapsed, n_resets = run_steps(env, chunk_steps[name], rngs[name], seed)
            seconds[name] += elapsed
            resets[name] += n_resets
    return {name: (rounds * chunk_steps[name], seconds[name], resets[name]) for name in benches}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=40000,
                        help="about how many steps 'ours' runs per repeat (the others run for as long)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="repeats; the medians are reported")
    parser.add_argument("--mpe-max-cycles", type=int, default=300,
                        help="simple_tag max_cycles (episode length; ours runs ~300-330 steps under random actions)")
    parser.add_argument("--chunk-seconds", type=float, default=0.25,
                        help="about how long each env runs before the next one takes its turn")
    args = parser.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    if not args.chunk_seconds > 0.0:
        parser.error("--chunk-seconds must be positive")

    benches = {
        "ours": make_ours("extended"),
        "paper": make_ours("paper"),
        "mpe2": make_mpe(args.mpe_max_cycles),
    }
    rngs = {name: np.random.default_rng(args.seed + k) for k, name in enumerate(benches)}
    chunk_steps = {}
    for name, env in benches.items():
        env.reset(seed=args.seed)
        seconds, _ = run_steps(env, WARMUP_STEPS, rngs[name], args.seed)
        chunk_steps[name] = max(1, int(args.chunk_seconds * WARMUP_STEPS / seconds))
    rounds = max(1, round(args.steps / chunk_steps["ours"]))

    rates: dict[str, list[float]] = {name: [] for name in benches}
    resets: dict[str, int] = dict.fromkeys(benches, 0)
    for _ in range(args.repeats):
        for name, (steps, seconds, n_resets) in measure_round_robin(benches, rngs, rounds, chunk_steps,
                                                                    args.seed).items():
            rates[name].append(steps / seconds)
            resets[name] += n_resets
    median = {name: statistics.median(r) for name, r in rates.items()}
    ratios = [ours / mpe for ours, mpe in zip(rates["ours"], rates["mpe2"])]
    ratios_paper = [ours / mpe for ours, mpe in zip(rates["paper"], rates["mpe2"])]

    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
          f"{args.repeats} repeats of {rounds} rounds, turns of ~{args.chunk_seconds:g} s "
          f"({', '.join(f'{name} {steps} steps' for name, steps in chunk_steps.items())}), seed {args.seed}")
    labels = {
        "ours": "uav_confrontation_v0 4v4 (obs_mode=extended)",
        "paper": "uav_confrontation_v0 4v4 (obs_mode=paper)",
        "mpe2": f"mpe2 simple_tag_v4 4v4, 3 obstacles, continuous, max_cycles={args.mpe_max_cycles}",
    }
    for name in benches:
        runs = ", ".join(f"{r:,.0f}" for r in rates[name])
        print(f"  {labels[name]:<72} {median[name]:>10,.0f} steps/s  (repeats: {runs}; resets: {resets[name]})")
    ratio = statistics.median(ratios)
    verdict = "meets" if ratio >= TARGET_RATIO else "below"
    print(f"  ratio ours/mpe2 = {ratio:.2f}x, median of repeats {', '.join(f'{r:.2f}' for r in ratios)} "
          f"({verdict} the {TARGET_RATIO:.0f}x target); paper/mpe2 = {statistics.median(ratios_paper):.2f}x")
    for env in benches.values():
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
