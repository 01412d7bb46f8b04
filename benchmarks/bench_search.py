"""The drone game's headroom: the search-based best response against scripted teams and league snapshots.

Usage::

    python3 benchmarks/bench_search.py --against intercept idle [--episodes 30] [--snapshots RUN ...]
        [--snapshot-episodes 6] [--sweep] [--search KEY=VALUE ...]

For each opponent the search team (:mod:`selfplay.teamview.search`, the given settings over its defaults) plays
``--episodes`` games from each seat on held-out seeds (``derive_seed(0, SEARCH_PURPOSE, k)``, used by no training
or evaluation), with the league's evaluation noise 0.1 on both teams; its base team (the same team with no search)
plays the same seeds. Printed per opponent and seat, and both seats together: the search team's win share and the
base's (a tie ½), the margin gain of search over its base, paired by episode (95 % t interval over the episodes),
and the planning time per episode. ``--snapshots RUN ...``: each run's round-100 snapshots of both teams, the search
team flying the other team, ``--snapshot-episodes`` each; the gain's interval is then over the runs (a run's
snapshots averaged first). ``--sweep`` repeats the first opponent over a small grid of settings (candidates,
horizon, iterations), to show whether more search adds strength.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

SEARCH_PURPOSE = 900
"""The seed purpose of this benchmark's episodes."""
NOISE = 0.1
SWEEP = ({"candidates": 8, "horizon": 10, "iterations": 1}, {"candidates": 32, "horizon": 20, "iterations": 2},
         {"candidates": 64, "horizon": 30, "iterations": 3})


def _seeds(episodes: int) -> list[int]:
    from selfplay.teamview.seeding import derive_seed

    return [derive_seed(0, SEARCH_PURPOSE, k) for k in range(episodes)]


def _play(config: Any, opponent: Any, seat: str, seeds: list[int]) -> tuple[list[Any], list[Any], float]:
    """(search games, base games, planning seconds per episode)."""
    from dataclasses import replace

    from selfplay.measure import play_games
    from selfplay.teamview.search import SearchTeam

    base = play_games(SearchTeam(replace(config, candidates=0)), opponent, seeds, seats=[seat], noise=NOISE)
    start = time.process_time()
    search = play_games(SearchTeam(config), opponent, seeds, seats=[seat], noise=NOISE)
    return search, base, (time.process_time() - start) / max(len(seeds), 1)


def _line(label: str, search: list[Any], base: list[Any], seconds: float | None = None) -> str:
    from selfplay.measure import paired_t_interval, score

    gain = paired_t_interval([g.margin for g in search], [g.margin for g in base])
    gain_text = "—" if gain is None else f"{gain[0]:+.1f} [{gain[1]:+.1f}, {gain[2]:+.1f}]"
    share = paired_t_interval([g.outcome for g in search], [g.outcome for g in base])
    share_text = "—" if share is None else f"{100 * share[0]:+.1f} [{100 * share[1]:+.1f}, {100 * share[2]:+.1f}]"
    timing = "" if seconds is None else f", {seconds:.2f} s of CPU an episode"
    return (f"  {label:<34} search {100 * score(search).win_share:5.1f} %, base {100 * score(base).win_share:5.1f} %"
            f" (win share gain {share_text} points); margin gain {gain_text}{timing}")


def against_teams(config: Any, names: list[str], episodes: int) -> list[str]:
    lines = [f"search against scripted teams, {episodes} games a seat, noise {NOISE}: {config}"]
    seeds = _seeds(episodes)
    for name in names:
        both_search, both_base, times = [], [], []
        for seat in ("red", "blue"):
            search, base, seconds = _play(config, name, seat, seeds)
            both_search += search
            both_base += base
            times.append(seconds)
            lines.append(_line(f"vs {name}, flying {seat}", search, base, seconds))
        lines.append(_line(f"vs {name}, both seats", both_search, both_base, float(np.mean(times))))
    return lines + [""]


def against_snapshots(config: Any, runs: list[str], episodes: int) -> list[str]:
    from selfplay.measure import score, t_interval
    from selfplay.teamview.opponents import load_snapshot

    seeds = _seeds(episodes)
    by_mode: dict[str, dict[str, list[float]]] = {}
    for run in runs:
        mode = json.loads((Path(run) / "config.json").read_text())["mode"]
        cell = by_mode.setdefault(mode, {"search": [], "base": [], "gain": []})
        shares, bases, gains = [], [], []
        for team in ("red", "blue"):
            target = load_snapshot(run, team, round=100)
            seat = "blue" if team == "red" else "red"
            search, base, _ = _play(config, target, seat, seeds)
            shares.append(score(search).win_share)
            bases.append(score(base).win_share)
            gains.append(float(np.mean([s.margin - b.margin for s, b in zip(search, base)])))
        cell["search"].append(float(np.mean(shares)))
        cell["base"].append(float(np.mean(bases)))
        cell["gain"].append(float(np.mean(gains)))
    lines = [f"search against round-100 snapshots, {episodes} games a snapshot, intervals over the runs"]
    for mode, cell in by_mode.items():
        def fmt(values: list[float], scale: float = 100.0) -> str:
            interval = t_interval(values)
            if interval is None:
                return f"{scale * values[0]:.1f}"
            return f"{scale * interval[0]:.1f} [{scale * interval[1]:.1f}, {scale * interval[2]:.1f}]"

        lines.append(f"  {mode} ({len(cell['search'])} runs): search wins {fmt(cell['search'])} %, its base "
                     f"{fmt(cell['base'])} %; margin gain {fmt(cell['gain'], 1.0)}")
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--against", nargs="*", default=["intercept", "idle"], help="scripted opponents")
    parser.add_argument("--episodes", type=int, default=30, help="games a seat against each scripted opponent")
    parser.add_argument("--snapshots", nargs="*", default=[], metavar="RUN", help="runs whose round-100 snapshots "
                        "the search team answers")
    parser.add_argument("--snapshot-episodes", type=int, default=6)
    parser.add_argument("--sweep", action="store_true", help="repeat the first opponent over a grid of settings")
    parser.add_argument("--search", action="append", default=[], metavar="KEY=VALUE", help="search settings")
    args = parser.parse_args(argv)
    if args.episodes < 2 or args.snapshot_episodes < 1:
        parser.error("--episodes must be >= 2 and --snapshot-episodes >= 1")
    from selfplay.league.cli import parse_overrides
    from selfplay.measure import pinned_threads
    from selfplay.teamview.search import SearchConfig

    try:
        config = SearchConfig(**parse_overrides(args.search, "--search"))
    except (TypeError, ValueError) as exc:
        parser.error(str(exc))
    lines = []
    with pinned_threads():
        if args.against:
            lines += against_teams(config, args.against, args.episodes)
        if args.snapshots:
            lines += against_snapshots(config, args.snapshots, args.snapshot_episodes)
        if args.sweep and args.against:
            from dataclasses import replace

            for settings in SWEEP:
                lines += against_teams(replace(config, **settings), args.against[:1], args.episodes)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
