"""Can a team beat the flow field *and* out-kill it? The scripted ``intercept`` team against ``idle``.

Usage::

    python benchmarks/bench_intercept.py [--episodes 100] [--noise 0.1] [--radius 1.5 3.0] [--team red] [--max-steps N]

Plays :class:`selfplay.teamview.opponents.InterceptTeam` (each drone turns its nose onto the nearest live
enemy ahead of it once nearer than the radius, the flow's heading taken from its own velocity minus its last
offset) at each ``--radius`` against ``idle``, and ``idle`` itself, as ``--team`` on the evaluation seeds of
``bench_learning.py`` (10,000 + k), both teams with Gaussian action noise ``--noise``. Per team it prints the
margin over idle (own − enemy team cumulative reward, 95 % t), the win rate (95 % Wilson), kills and losses
per episode, and the margin's gain over idle's own in the same seat paired by seed (95 % t). Nothing is
asserted: the figures are measured.
"""

from __future__ import annotations

import argparse
import sys

from envs.config import UAVConfig
from selfplay.analysis.evaluation import episode_margins, evaluate_matchup, summarize_matches
from selfplay.measure import t_interval
from selfplay.teamview.opponents import IdleTeam, InterceptTeam

EVAL_SEED_BASE = 10_000


def play(team, config: UAVConfig, seeds: list[int], noise: float, seat: str) -> tuple[dict, list[float]]:
    """``team`` flies ``seat`` against idle on ``seeds``: the summary from its side and each episode's margin."""
    idle = IdleTeam(3 * config.n_per_team)
    rows = evaluate_matchup(*((team, idle) if seat == "red" else (idle, team)), config, seeds, noise)
    return summarize_matches(rows, team=seat), episode_margins(rows, seat)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_intercept.py", description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per team")
    parser.add_argument("--noise", type=float, default=0.1, help="evaluation action noise of both teams")
    parser.add_argument("--radius", type=float, nargs="+", default=[InterceptTeam.DEFAULT_RADIUS],
                        help="intercept radii to try, m")
    parser.add_argument("--team", default="red", choices=("red", "blue"), help="the seat the tried teams fly")
    parser.add_argument("--max-steps", type=int, default=None, help="episode cap (default: the scenario's)")
    args = parser.parse_args(argv)
    if args.episodes < 2:
        parser.error(f"--episodes must be >= 2, got {args.episodes}")
    if not args.noise >= 0:
        parser.error(f"--noise must be >= 0, got {args.noise}")
    if any(not r > 0 for r in args.radius):
        parser.error(f"--radius values must be > 0, got {args.radius}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1, got {args.max_steps}")
    config = UAVConfig() if args.max_steps is None else UAVConfig(max_steps=args.max_steps)
    seeds = [EVAL_SEED_BASE + k for k in range(args.episodes)]
    print(f"{args.episodes} episodes as {args.team} against idle, noise {args.noise}")
    teams = [("idle", IdleTeam(3 * config.n_per_team))]
    teams += [(f"intercept {r:g} m", InterceptTeam(config, r)) for r in args.radius]
    idle_margins = None
    for name, team in teams:
        s, margins = play(team, config, seeds, args.noise, args.team)
        line = (f"{name:>16}  margin {s['margin']:+7.1f} [{s['margin_low']:+7.1f}, {s['margin_high']:+7.1f}]  win "
                f"{100 * s['win_rate']:5.1f} % [{100 * s['win_rate_low']:4.1f}, {100 * s['win_rate_high']:4.1f}]  "
                f"kills {s['kills']:.2f}  losses {s['losses']:.2f}")
        if idle_margins is None:
            idle_margins = margins
        else:
            gain, low, high = t_interval([m - i for m, i in zip(margins, idle_margins)])
            line += f"  gain over idle (paired) {gain:+6.1f} [{low:+6.1f}, {high:+6.1f}]"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
