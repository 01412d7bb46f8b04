"""What the live ratings cost a league run: the anchor panel and each rated round, against the run's own seconds.

Usage::

    python benchmarks/bench_rating_cost.py RUN [RUN ...] [--repeats 3] [--rate-every 25]

For the first run directory, times building its anchor panel (:func:`selfplay.league.rating.make_panel`: the round
robin among the anchors, once a run) and rating both teams' snapshots of the run's last round against it
(:func:`selfplay.league.rating.rate`, what a rated round adds), ``--repeats`` times (the median is used). A run of R
rounds is rated in round 1 and every ``--rate-every``-th round. For every run given, the rating seconds that implies
are set against its training and evaluation seconds (``rounds.csv``'s ``train_seconds`` + ``eval_seconds``, which
leave the ratings out): the share of the run's time the ratings take. Timings depend on the machine and its load:
run it on the machine that ran the runs, idle. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Sequence


def run_seconds(run: Path) -> tuple[int, float]:
    """(rounds, training + evaluation seconds) of a run."""
    with open(run / "rounds.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    return len(rows), sum(float(r["train_seconds"]) + float(r["eval_seconds"]) for r in rows)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="league run directories")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rate-every", type=int, default=25)
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.rate_every < 1:
        parser.error("--repeats and --rate-every must be >= 1")
    import torch

    from envs.config import UAVConfig
    from selfplay.league.rating import make_panel, rate, rated_round
    from selfplay.teamview.opponents import load_snapshot

    torch.set_num_threads(1)
    first = Path(args.runs[0])
    config = json.loads((first / "config.json").read_text())
    env = UAVConfig.from_dict(config["env_resolved"])
    noise = float(config["eval_noise_used"])
    players = {team: load_snapshot(first, team) for team in ("red", "blue")}
    panel_times, rate_times = [], []
    for _ in range(args.repeats):
        start = time.perf_counter()
        panel = make_panel(config["scenario"], env, noise)
        panel_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        for team, player in players.items():
            rate(player, team, panel)
        rate_times.append(time.perf_counter() - start)
    panel_s, round_s = statistics.median(panel_times), statistics.median(rate_times)
    print(f"anchor panel {panel_s:.2f} s [{min(panel_times):.2f}, {max(panel_times):.2f}] once a run; "
          f"a rated round (both teams) {round_s:.2f} s [{min(rate_times):.2f}, {max(rate_times):.2f}]")
    shares = []
    for run in map(Path, args.runs):
        rounds, seconds = run_seconds(run)
        rated = sum(rated_round(r, args.rate_every) for r in range(1, rounds + 1))
        cost = panel_s + rated * round_s
        shares.append(cost / (seconds + cost))
        print(f"  {run.name}: {rounds} rounds, {seconds:.0f} s of training and evaluation, {rated} rated rounds "
              f"{cost:.1f} s: {100 * shares[-1]:.1f} % of the run")
    print(f"ratings' share of a run: median {100 * statistics.median(shares):.1f} % "
          f"[{100 * min(shares):.1f}, {100 * max(shares):.1f}] over {len(shares)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
