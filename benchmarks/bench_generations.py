"""Generations on one game: cross-generation matrices, the game's own figures, per-seed rises and the modes.

Usage::

    python3 benchmarks/bench_generations.py RUNS_DIR --out DIR [--curves CURVES/episodes.csv]
        [--matrix-episodes 20] [--figure-episodes 50] [--h2h-episodes 10] [--workers 2]

``RUNS_DIR`` holds league runs of one scenario (``RUNS_DIR/<mode>_seed<S>/``, both modes, the same seeds), with
the snapshots of rounds 1, 10, 25, 50 and 100 of both teams (and of the rounds the equal-gradient-step comparison
needs; see below). Everything is played by the measurement core (:mod:`selfplay.measure`), each snapshot flying
the team it trained as, a win 1, a tie ½, the scenario's outcome (a catch in predator-prey; the side nearer the
goal at the end in physical deception); intervals are 95 % t intervals over the runs (seeds) unless stated.

Printed, per mode:

* **Cross-generation matrix** (Czarnecki et al. 2020), every listed round of the first team (rows) against every
  listed round of the second (columns), ``--matrix-episodes`` games a cell
  (:func:`selfplay.analysis.generations.cross_generation_matrix`, written to ``DIR/matrices/<run>/``): the mean
  over the runs of the first team's win share, and the two paired checks of transitive progress, run by run:
  ``W[100, 50] − W[50, 50]`` (later first-team generations beat the same opponents more) and
  ``W[50, 50] − W[50, 100]`` (later second-team generations are beaten less by the same first team).
* **The game's figures** on held-out seeds (``--figure-episodes`` games each): predator-prey touches an episode
  (MADDPG's count: adversary-good contacts summed over the steps) of round-100 adversaries against round-100 prey
  of the same run, against the scripted ``fleer``, and of the scripted ``chaser`` against round-100 prey (and
  against the fleer, the scripted reference); physical deception: the good agents' success (their win share: a
  good agent ends nearer the goal than the adversary) of round-100 good agents against the round-100 adversary,
  against the scripted ``guesser``, and of the scripted ``splitter`` against both.
* **Rises per seed** (``--curves``: the ``episodes.csv`` of ``selfplay curves RUNS --rounds 1 10 25 50 100``):
  for each run and team, the win share against the panel at rounds 50 and 100 minus rounds 1 and 50, paired by
  (anchor, episode), with a t interval over those games; how many seeds rise with the interval above zero.

Then the modes: the head to head at round 100 (:mod:`selfplay.analysis.head_to_head`, ``--h2h-episodes`` games a
pairing and seat, a bootstrap over both modes' runs) and at equal gradient steps: each semi-static run's round-100
snapshot of a team against the same seed's simultaneous snapshot of the other team from the round where that team
had spent about as many gradient steps (``gradient_steps`` of ``rounds.csv``, a simultaneous round's split evenly
between its two teams), the semi-static side's win share with a t interval over the seeds.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROUNDS = (1, 10, 25, 50, 100)
FIGURE_PURPOSE = 800
"""The seed purpose of the game figures' held-out episodes."""
MODES = ("semi-static", "simultaneous")


def _runs(runs_dir: Path) -> dict[str, dict[int, Path]]:
    """{mode: {seed: run folder}} of the league runs under ``runs_dir``."""
    out: dict[str, dict[int, Path]] = defaultdict(dict)
    for config_path in sorted(runs_dir.glob("*/config.json")):
        config = json.loads(config_path.read_text())
        out[config["mode"]][int(config["seed"])] = config_path.parent
    return out


def _scenario(runs: dict[str, dict[int, Path]]) -> str:
    names = {json.loads((run / "config.json").read_text()).get("scenario") for by in runs.values() for run in by.values()}
    if len(names) != 1:
        raise SystemExit(f"error: the runs play {len(names)} scenarios ({', '.join(map(str, names))}); give one")
    return names.pop()


def _interval(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    from selfplay.measure import t_interval

    interval = t_interval(values)
    if interval is None:
        return f"{scale * float(np.mean(values)):.{digits}f} (one run)" if values else "—"
    mean, low, high = (scale * v for v in interval)
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _signed(values: list[float], scale: float = 100.0) -> str:
    from selfplay.measure import t_interval

    interval = t_interval(values)
    if interval is None:
        return "—"
    mean, low, high = (scale * v for v in interval)
    verdict = "above zero" if low > 0 else ("below zero" if high < 0 else "open")
    return f"{mean:+.1f} [{low:+.1f}, {high:+.1f}] ({verdict})"


def matrices(runs: dict[str, dict[int, Path]], out: Path, episodes: int) -> list[str]:
    from selfplay.analysis.generations import cross_generation_matrix, write_matrix

    lines = ["Cross-generation matrix: the first team's win share, mean over the runs (rows: its rounds; columns: "
             "the second team's rounds)"]
    for mode in MODES:
        results = []
        for seed, run in sorted(runs.get(mode, {}).items()):
            result = cross_generation_matrix(run, rounds=list(ROUNDS), episodes=episodes)
            write_matrix(result, out / "matrices" / run.name)
            results.append(result)
        if not results:
            continue
        first, second = results[0]["teams"]
        index = {r: k for k, r in enumerate(results[0]["rounds"])}
        mean = np.mean([r["win_share"] for r in results], axis=0)
        lines.append(f"  {mode} ({len(results)} runs, {episodes} games a cell; {first} rows, {second} columns):")
        lines.append("    " + " " * 8 + "".join(f"{r:>8d}" for r in results[0]["rounds"]))
        for r, row in zip(results[0]["rounds"], mean):
            lines.append(f"    {r:>8d}" + "".join(f"{100 * v:7.1f}%" for v in row))
        for fact in results[0]["facts"]:
            fact_mean = np.mean([r["facts"][fact] for r in results], axis=0)
            lines.append(f"    {fact} (mean a game):")
            for r, row in zip(results[0]["rounds"], fact_mean):
                lines.append(f"    {r:>8d}" + "".join(f"{v:8.2f}" for v in row))
        later_first = [res["win_share"][index[100], index[50]] - res["win_share"][index[50], index[50]]
                       for res in results]
        later_second = [res["win_share"][index[50], index[50]] - res["win_share"][index[50], index[100]]
                        for res in results]
        lines.append(f"    round-100 {first} against round-50 {second}, minus round-50 {first}: "
                     f"{_signed(later_first)} points")
        lines.append(f"    round-50 {first} against round-50 {second}, minus against round-100 {second}: "
                     f"{_signed(later_second)} points")
    return lines + [""]


def _games(player: Any, opponent: Any, seat: str, episodes: int, scenario: str, noise: float) -> list[Any]:
    from selfplay.measure import play_games
    from selfplay.teamview.seeding import derive_seed

    seeds = [derive_seed(0, FIGURE_PURPOSE, k) for k in range(episodes)]
    return play_games(player, opponent, seeds, seats=[seat], noise=noise, scenario=scenario)


def game_figures(runs: dict[str, dict[int, Path]], scenario: str, episodes: int) -> list[str]:
    from selfplay.teamview.opponents import load_snapshot

    tag = scenario == "mpe2_simple_tag"
    lines = [f"The game's figures, round-100 snapshots, {episodes} held-out games each (mean [95 % t over the runs])"]
    if tag:
        lines[0] += ": touches an episode"
    else:
        lines[0] += ": the good agents' success (win share)"
    for mode in MODES:
        cells: dict[str, list[float]] = defaultdict(list)
        for seed, run in sorted(runs.get(mode, {}).items()):
            noise = float(json.loads((run / "config.json").read_text()).get("eval_noise_used", 0.1))
            adversary, good = load_snapshot(run, "adversary", round=100), load_snapshot(run, "good", round=100)
            if tag:
                pairs = {"round-100 adversaries vs round-100 prey": (adversary, good),
                         "round-100 adversaries vs fleer": (adversary, "fleer"),
                         "chaser vs round-100 prey": ("chaser", good), "chaser vs fleer": ("chaser", "fleer")}
                for label, (a, g) in pairs.items():
                    games = _games(a, g, "adversary", episodes, scenario, noise)
                    cells[label].append(float(np.mean([x.facts["touches"] for x in games])))
            else:
                pairs = {"round-100 good vs round-100 adversary": (good, adversary),
                         "round-100 good vs guesser": (good, "guesser"),
                         "splitter vs round-100 adversary": ("splitter", adversary),
                         "splitter vs guesser": ("splitter", "guesser")}
                for label, (g, a) in pairs.items():
                    games = _games(g, a, "good", episodes, scenario, noise)
                    cells[label].append(float(np.mean([x.outcome for x in games])))
        if cells:
            lines.append(f"  {mode}:")
            for label, values in cells.items():
                lines.append(f"    {label:<42} {_interval(values, 1.0 if tag else 100.0, 2 if tag else 1)}"
                             + ("" if tag else " %"))
    return lines + [""]


def rises(curves: Path) -> list[str]:
    from selfplay.analysis.curves import read_episodes
    from selfplay.measure import paired_t_interval

    rows = read_episodes(curves)
    by: dict[tuple[str, str, str, int], dict[tuple[str, int], float]] = defaultdict(dict)
    for row in rows:
        by[(row["mode"], row["key"], row["team"], row["round"])][(row["anchor"], row["episode"])] = row["outcome"]
    lines = ["Rises per seed against the panel (win share, paired by anchor and episode; t interval over the games)"]
    for mode in MODES:
        keys = sorted({(k, t) for (m, k, t, _r) in by if m == mode})
        for team in sorted({t for _k, t in keys}):
            for a, b in ((1, 50), (50, 100)):
                verdicts = []
                for key, _t in (k for k in keys if k[1] == team):
                    before, after = by.get((mode, key, team, a)), by.get((mode, key, team, b))
                    if not before or not after:
                        continue
                    common = sorted(set(before) & set(after))
                    interval = paired_t_interval([after[c] for c in common], [before[c] for c in common])
                    verdicts.append(interval)
                risen = sum(1 for v in verdicts if v is not None and v[1] > 0)
                means = " ".join(f"{100 * v[0]:+.0f}" for v in verdicts if v is not None)
                lines.append(f"  {mode}, {team}, round {a} -> {b}: {risen} of {len(verdicts)} seeds rise, intervals "
                             f"above zero (per seed, points: {means})")
    return lines + [""]


def _team_steps(run: Path, teams: tuple[str, str]) -> dict[str, list[int]]:
    """Each team's cumulative gradient steps after each round (a round that trained both splits its steps)."""
    totals = {team: 0 for team in teams}
    out: dict[str, list[int]] = {team: [] for team in teams}
    with open(run / "rounds.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            trained = row["trained"].split("+")
            for team in trained:
                totals[team] += int(row["gradient_steps"]) // len(trained)
            for team in teams:
                out[team].append(totals[team])
    return out


def equal_steps_rounds(runs: dict[str, dict[int, Path]], scenario: str) -> dict[tuple[int, str], int]:
    """{(seed, team): the simultaneous round whose team spent about as many gradient steps as the semi-static
    run's team by round 100}."""
    from selfplay import scenarios

    teams = scenarios.get(scenario).teams
    out = {}
    for seed, semi in runs.get("semi-static", {}).items():
        simul = runs.get("simultaneous", {}).get(seed)
        if simul is None:
            continue
        semi_steps, simul_steps = _team_steps(semi, teams), _team_steps(simul, teams)
        for team in teams:
            target = semi_steps[team][99]
            out[(seed, team)] = 1 + int(np.argmin([abs(s - target) for s in simul_steps[team][:100]]))
    return out


def modes(runs: dict[str, dict[int, Path]], scenario: str, out: Path, episodes: int) -> list[str]:
    from selfplay import scenarios
    from selfplay.analysis.head_to_head import play_head_to_head, summarize
    from selfplay.analysis.report import find_runs
    from selfplay.measure import play_games
    from selfplay.teamview.opponents import load_snapshot
    from selfplay.teamview.seeding import derive_seed

    lines = ["The modes: semi-static against simultaneous"]
    all_runs = find_runs(next(iter(runs["semi-static"].values())).parent)[0]
    (h2h,) = summarize(play_head_to_head(all_runs, out, episodes=episodes, round_index=100))
    seats = "; ".join(f"flying {seat} {100 * m:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
                      for seat, (m, lo, hi) in h2h.seat_shares.items())
    lines.append(f"  round 100, head to head ({len(h2h.semi_static_runs)} x {len(h2h.simultaneous_runs)} runs, "
                 f"{h2h.episodes} games a pairing and seat): semi-static win share {100 * h2h.win_share[0]:.1f} % "
                 f"[{100 * h2h.win_share[1]:.1f}, {100 * h2h.win_share[2]:.1f}]; {seats}")
    teams = scenarios.get(scenario).teams
    matched = equal_steps_rounds(runs, scenario)
    seeds = [derive_seed(0, FIGURE_PURPOSE + 1, k) for k in range(episodes)]
    by_seat: dict[str, list[float]] = defaultdict(list)
    used = []

    for seed, semi in sorted(runs["semi-static"].items()):
        simul = runs["simultaneous"].get(seed)
        if simul is None:
            continue
        noise = float(json.loads((semi / "config.json").read_text()).get("eval_noise_used", 0.1))
        for seat in teams:
            other = teams[1 - teams.index(seat)]
            round_other = matched[(seed, other)]
            used.append(f"seed {seed} {other} r{round_other}")
            games = play_games(load_snapshot(semi, seat, round=100), load_snapshot(simul, other, round=round_other),
                               seeds, seats=[seat], noise=noise, scenario=scenario)
            by_seat[seat].append(float(np.mean([g.outcome for g in games])))
    both = [np.mean(pair) for pair in zip(*by_seat.values())]
    lines.append(f"  equal gradient steps (semi-static round 100 against the simultaneous round of as many steps: "
                 f"{', '.join(used)}; {episodes} games a seat): semi-static win share "
                 f"{_interval(both, 100.0)} %; " + "; ".join(f"flying {seat} {_interval(v, 100.0)} %"
                                                            for seat, v in by_seat.items()))
    return lines + [""]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs_dir", help="league runs of one scenario, both modes")
    parser.add_argument("--out", required=True, help="folder of the matrices, head_to_head.csv and summary.txt")
    parser.add_argument("--curves", default=None, help="selfplay curves' episodes.csv of the same runs")
    parser.add_argument("--matrix-episodes", type=int, default=20)
    parser.add_argument("--figure-episodes", type=int, default=50)
    parser.add_argument("--h2h-episodes", type=int, default=10)
    parser.add_argument("--parts", nargs="+", default=["matrix", "figures", "rises", "modes"],
                        choices=["matrix", "figures", "rises", "modes"])
    args = parser.parse_args(argv)
    for name in ("matrix_episodes", "figure_episodes", "h2h_episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    runs = _runs(Path(args.runs_dir))
    if not runs:
        parser.error(f"no league runs under {args.runs_dir!r}")
    scenario = _scenario(runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from selfplay.measure import pinned_threads

    lines = [f"{scenario}: {', '.join(f'{m} seeds {sorted(by)}' for m, by in runs.items())}", ""]
    with pinned_threads():
        if "matrix" in args.parts:
            lines += matrices(runs, out, args.matrix_episodes)
        if "figures" in args.parts:
            lines += game_figures(runs, scenario, args.figure_episodes)
        if "rises" in args.parts and args.curves:
            lines += rises(Path(args.curves))
        if "modes" in args.parts:
            lines += modes(runs, scenario, out, args.h2h_episodes)
    text = "\n".join(lines)
    (out / "summary.txt").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
