"""The learner against a fixed opponent: does a fresh team trained against a scripted team gain over its start?

Usage::

    python3 benchmarks/bench_fixed_opponent.py --opponent idle --steps 50000 --seed 11 --episodes 100
        [--team red] [--preset KEY=VALUE ...] [--training KEY=VALUE ...]

Trains a fresh learner with the league's defaults (:func:`selfplay.train_team`, the given ``--preset`` and
``--training`` changes) flying ``--team`` against the scripted ``--opponent`` for ``--steps`` env steps, and plays
its start (step 0: for the default learner the intercept prior) and its end on ``--episodes`` held-out games
(:func:`selfplay.analysis.exploit.exploit_target`: evaluation seeds no training uses, noise 0.1, a tie ½). Prints
the end's win share with its t interval, the start's, and the margin gain of the end over the start, paired by
episode, and the wall time.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--opponent", default="idle", help="the scripted team trained against")
    parser.add_argument("--team", default="red", choices=("red", "blue"))
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--training", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.episodes < 2:
        parser.error("--steps must be >= 1 and --episodes >= 2")
    from envs.config import UAVConfig
    from selfplay.analysis.exploit import exploit_target
    from selfplay.league.cli import parse_overrides

    preset, training = parse_overrides(args.preset, "--preset"), parse_overrides(args.training, "--training")
    start = time.perf_counter()
    row = exploit_target(args.opponent, args.team, UAVConfig().to_dict(), args.steps, args.episodes, args.seed, 0.1,
                         training=training or None, preset=preset or None)
    seconds = time.perf_counter() - start

    def bounds(low, high, scale=1.0, sign="+"):
        return "—" if low is None else f"[{scale * low:{sign}.1f}, {scale * high:{sign}.1f}]"

    win_bounds = bounds(row["win_rate_low"], row["win_rate_high"], 100, "")
    print(f"{args.team} against {args.opponent}, {args.steps} steps, seed {args.seed}, preset {preset}, training "
          f"{training}: wins {100 * row['win_rate']:.1f} % {win_bounds} "
          f"(start {100 * row['start_win_rate']:.1f} %), margin gain {row['gain']:+.1f} "
          f"{bounds(row['gain_low'], row['gain_high'])}, {args.episodes} games, {seconds:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
