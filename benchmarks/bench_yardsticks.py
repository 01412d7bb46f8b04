"""The scripted yardstick teams against idle: margin (95 % t interval) and win rate (95 % Wilson interval)
over fixed seeds 10,000 + k, both teams with evaluation noise, each team tried as red and as blue.

    python3 benchmarks/bench_yardsticks.py [--episodes 20] [--noise 0.1]
"""

from __future__ import annotations

import argparse

from envs.config import UAVConfig
from selfplay.analysis.evaluation import evaluate_matchup, summarize_matches
from selfplay.teamview.opponents import SCRIPTED_TEAMS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--noise", type=float, default=0.1)
    args = parser.parse_args()
    config = UAVConfig()
    seeds = [10_000 + k for k in range(args.episodes)]
    for name in SCRIPTED_TEAMS:
        rows = (evaluate_matchup(name, "idle", config, seeds, args.noise)
                + evaluate_matchup("idle", name, config, seeds, args.noise))
        half = len(seeds)
        red = summarize_matches(rows[:half], team="red")
        blue = summarize_matches(rows[half:], team="blue")
        for side, s in (("red", red), ("blue", blue)):
            print(f"{name:>8} as {side:<4} vs idle: margin {s['margin']:+7.1f} [{s['margin_low']:+.1f}, "
                  f"{s['margin_high']:+.1f}]  win {100 * s['win_rate']:3.0f} % [{100 * s['win_rate_low']:.0f}, "
                  f"{100 * s['win_rate_high']:.0f}]  kills {s['kills']:.2f} losses {s['losses']:.2f}", flush=True)


if __name__ == "__main__":
    main()
