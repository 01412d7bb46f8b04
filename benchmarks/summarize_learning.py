"""Across seeds: the learning curves of several ``bench_learning.py`` runs of one configuration, side by side.

Usage::

    python benchmarks/summarize_learning.py RUN_DIR [RUN_DIR ...] [--label NAME] [--curve actor|target|selected]

Reads each run's ``curve.json`` and prints, per evaluation step, every seed's win rate against idle and
margin over idle, then their mean over the runs with a 95 % Student-t interval across seeds (each run is
one sample: its own 100-episode figures). Runs that stored each episode's kills (``episode_kills``) also get a
line per step with every seed's kills, its kills minus idle's paired by evaluation seed, their mean over the
seeds with a 95 % t interval, and how many seeds are at least idle's and how many significantly below it (the
seed's paired 95 % interval under zero). The runs must share their evaluation steps. ``--curve target``
reads the target actor's points of runs made with ``bench_learning.py --also-target``, ``--curve selected`` the kept
actor's of checkpoint selection (``--select-episodes``). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from selfplay.measure import paired_t_interval, t_interval


def load_curves(runs: list[str], curve: str = "actor") -> list[dict]:
    """The runs' records, with ``curve`` (``"actor"``; the target actor's points for ``"target"``, the kept actor's
    of checkpoint selection for ``"selected"``) as their ``"curve"``."""
    key = "curve" if curve == "actor" else f"{curve}_curve"
    curves = []
    for run in runs:
        path = Path(run) / "curve.json"
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{str(path)!r} is not a bench_learning curve: {exc}") from exc
        if key not in record:
            raise ValueError(f"{str(path)!r} has no {curve} curve (run bench_learning.py with "
                             f"{'--select-episodes' if curve == 'selected' else '--also-' + curve})")
        if curve != "actor":  # the other actors have no step-0 point: the actor's (the same zero start) leads
            record = {**record, "curve": record["curve"][:1] + record[key]}
        curves.append(record)
    steps = [[p["steps"] for p in c["curve"]] for c in curves]
    if any(s != steps[0] for s in steps):
        raise ValueError(f"the runs were evaluated at different steps: {steps}")
    return curves


def kill_gains(curves: list[dict], k: int) -> list[tuple[float, float, float]] | None:
    """Each run's kills per episode at point ``k`` minus idle's on the same evaluation seeds (paired by seed):
    mean with a 95 % t interval per run; None when a run stored no per-episode kills (runs before they were
    recorded)."""
    gains = []
    for curve in curves:
        own, idle = curve["curve"][k].get("episode_kills"), curve["baseline"].get("episode_kills")
        if own is None or idle is None:
            return None
        gains.append(paired_t_interval(own, idle))
    return gains


def _mean(values: list[float], spec: str) -> str:
    """The mean with its 95 % t interval across the runs (no interval for one run)."""
    interval = t_interval(values)
    if interval is None:
        return f"{sum(values) / len(values):{spec}} (one run)"
    mean, low, high = interval
    return f"{mean:{spec}} [{low:{spec}}, {high:{spec}}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/summarize_learning.py",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="bench_learning output folders (one per seed)")
    parser.add_argument("--label", default="", help="name of the configuration in the printout")
    parser.add_argument("--curve", choices=("actor", "target", "selected"), default="actor",
                        help="the actor's points, the target actor's (runs made with --also-target) or the selected "
                             "actor's (--select-episodes)")
    args = parser.parse_args(argv)
    try:
        curves = load_curves(args.runs, args.curve)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seeds = [c["args"]["seed"] for c in curves]
    print(f"{args.label or 'runs'}: seeds {seeds}; idle vs idle win {100 * curves[0]['baseline']['win_rate']:.0f} %, "
          f"margin {curves[0]['baseline']['margin']:+.1f}")
    for k, point in enumerate(curves[0]["curve"]):
        wins = [100 * c["curve"][k]["win_rate"] for c in curves]
        margins = [c["curve"][k]["margin"] for c in curves]
        kills = [c["curve"][k]["kills"] for c in curves]
        losses = [c["curve"][k]["losses"] for c in curves]
        print(f"step {point['steps']:>6}: win % {' '.join(f'{x:3.0f}' for x in wins)}  mean {_mean(wins, '5.1f')}"
              f"   margin mean {_mean(margins, '+6.1f')}"
              f"   kills {sum(kills) / len(kills):.2f} losses {sum(losses) / len(losses):.2f}")
        gains = kill_gains(curves, k)
        if gains is not None and None not in gains:
            print(f"{'':>13} kills {' '.join(f'{x:.2f}' for x in kills)}; vs idle, paired by seed: "
                  f"{' '.join(f'{gain[0]:+.2f}' for gain in gains)}  mean {_mean([g[0] for g in gains], '+.2f')}; "
                  f"{sum(gain[0] >= 0 for gain in gains)} of {len(gains)} at least idle's, "
                  f"{sum(gain[2] < 0 for gain in gains)} significantly below (95 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
