"""How strong are a league's snapshots? Each team's snapshot of one round against the ``idle`` team.

Usage::

    python benchmarks/bench_league_strength.py RUN_DIR [RUN_DIR ...] [--round N] [--episodes 100]
        [--noise 0.1] [--out FILE.json]

For every run directory (``python -m selfplay.league --out RUN_DIR``) and both teams, the snapshot of
``--round`` (default: the run's last) plays ``--episodes`` episodes against ``idle`` on the seeds of
``benchmarks/bench_learning.py`` (10,000 + k), on its own side (a red snapshot flies red, a blue one
blue), both teams with evaluation noise ``--noise``, in the run's own env config (each snapshot loaded with
:func:`selfplay.teamview.opponents.load_snapshot`, each episode played by :func:`selfplay.teamview.match.play_match`
through :func:`selfplay.analysis.evaluation.evaluate_matchup`). Printed per snapshot,
from its side: the margin over idle with a 95 % Student-t interval, the win rate with a 95 % Wilson
interval, kills and losses per episode; idle against idle on the same seeds first. Then, per mode and
obstacle speed (from each run's ``config.json``, stored with each result), over all snapshots of those runs:
the mean advantage of a snapshot's margin over idle's own margin in the same seat, with a 95 % t interval
across snapshots, its mean win rate, and how many snapshots are below idle (for results that store their
episodes: how many are significantly below or above it, by a 95 % t interval of the snapshot's margin minus
idle's, paired by evaluation seed, also printed per snapshot as ``advantage``; for results that store each
episode's kills: the snapshots' kills minus idle's in the same seat, paired by seed, their mean with a 95 % t
interval, and how many are at least idle's and significantly below it). ``--from-json FILE ...`` prints that
summary from earlier ``--out`` files without playing; with ``--versus FILE ...`` also the paired differences
(margin, win rate, kills) against other ``--out`` files, snapshot by snapshot on the same seat, seed, mode, speed and
round. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from envs.config import UAVConfig
from selfplay.analysis.evaluation import episode_kills, episode_margins, evaluate_matchup, summarize_matches
from selfplay.measure import paired_t_interval, t_interval
from selfplay.analysis.replay import ReplayError, load_run_env
from selfplay.teamview import snapshots
from selfplay.teamview.opponents import IdleTeam, load_snapshot

EVAL_SEED_BASE = 10_000


def last_round(run_dir: Path) -> int:
    """The highest round with a snapshot of both teams."""
    entries = snapshots.list_snapshots(run_dir)
    common = {e.round for e in entries if e.team == "red"} & {e.round for e in entries if e.team == "blue"}
    if not common:
        raise ValueError(f"{str(run_dir)!r} has no snapshots of both teams")
    return max(common)


RUN_KEYS = ("mode", "obstacle_speed", "seed")  # what the summaries group and pair by


def run_facts(run_dir: Path) -> dict:
    """The run's :data:`RUN_KEYS` from its ``config.json``."""
    config = json.loads((Path(run_dir) / "config.json").read_text())
    return {key: config.get(key) for key in RUN_KEYS}


def facts_of(result: dict) -> dict:
    """A result's run facts: stored with it (``config``), or read from its run's ``config.json`` (files written
    before the facts were stored)."""
    if "config" in result:
        return result["config"]
    try:
        return run_facts(Path(result["run"]))
    except OSError as exc:
        raise ValueError(f"the result of {result['run']!r} stores no run facts and its config.json is not there: "
                         f"{exc}") from exc


def strength(run_dir: Path, round_index: int | None, episodes: int, noise: float) -> dict:
    env_resolved, _ = load_run_env(run_dir)
    config = UAVConfig.from_dict(env_resolved)
    chosen = last_round(run_dir) if round_index is None else round_index
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    idle = IdleTeam(3 * config.n_per_team)
    rows = evaluate_matchup(idle, idle, config, seeds, noise)
    out = {"run": str(run_dir), "round": chosen, "config": run_facts(run_dir),
           "idle": {**summarize_matches(rows), "episode_margins": episode_margins(rows, "red"),
                    "episode_kills": {team: episode_kills(rows, team) for team in ("red", "blue")}}}
    for team in ("red", "blue"):
        player = load_snapshot(run_dir, team, chosen)  # ValueError: no such round, or a refused file
        pair = (player, idle) if team == "red" else (idle, player)
        rows = evaluate_matchup(*pair, config, seeds, noise)
        out[team] = {**summarize_matches(rows, team=team), "episode_margins": episode_margins(rows, team),
                     "episode_kills": episode_kills(rows, team)}
    return out


def paired_against_idle(result: dict, team: str) -> tuple[float, float, float] | None:
    """The snapshot's margin minus idle's own in the same seat, paired by evaluation seed (the same initial
    state, hit draws and noise): mean with a 95 % t interval; None for a result stored without episodes."""
    own, idle = result[team].get("episode_margins"), result["idle"].get("episode_margins")
    if own is None or idle is None:
        return None
    seat = idle if team == "red" else [-m for m in idle]
    return paired_t_interval(own, seat)


def paired_kills_against_idle(result: dict, team: str) -> tuple[float, float, float] | None:
    """The snapshot's kills per episode minus idle's own in the same seat, paired by evaluation seed: mean with a
    95 % t interval; None for a result stored without each episode's kills."""
    own, idle = result[team].get("episode_kills"), result["idle"].get("episode_kills")
    if own is None or idle is None:
        return None
    return paired_t_interval(own, idle[team])


def summarize(results: list[dict]) -> list[dict]:
    """Per (mode, obstacle speed): every snapshot's margin minus idle's own margin in its seat."""
    groups: dict[tuple, list[dict]] = {}
    for result in results:
        config = facts_of(result)
        key = (config["mode"], config["obstacle_speed"], result["round"])
        for team in ("red", "blue"):
            seat = result["idle"]["margin"] if team == "red" else -result["idle"]["margin"]
            groups.setdefault(key, []).append({"advantage": result[team]["margin"] - seat,
                                               "win_rate": result[team]["win_rate"],
                                               "paired": paired_against_idle(result, team),
                                               "kills": paired_kills_against_idle(result, team)})
    rows = []
    for (mode, speed, round_index), snaps in sorted(groups.items(), key=lambda item: str(item[0])):
        advantage = t_interval([s["advantage"] for s in snaps])
        rows.append({"mode": mode, "obstacle_speed": speed, "round": round_index, "snapshots": len(snaps),
                     "advantage": advantage[0], "advantage_low": advantage[1], "advantage_high": advantage[2],
                     "win_rate": sum(s["win_rate"] for s in snaps) / len(snaps),
                     "below_idle": sum(s["advantage"] < 0 for s in snaps)})
        if all(s["paired"] is not None for s in snaps):
            rows[-1]["significantly_below_idle"] = sum(s["paired"][2] < 0 for s in snaps)
            rows[-1]["significantly_above_idle"] = sum(s["paired"][1] > 0 for s in snaps)
        if all(s["kills"] is not None for s in snaps):
            gain = t_interval([s["kills"][0] for s in snaps])
            rows[-1].update(kills_gain=gain[0], kills_gain_low=gain[1], kills_gain_high=gain[2],
                            kills_at_least_idle=sum(s["kills"][0] >= 0 for s in snaps),
                            kills_significantly_below_idle=sum(s["kills"][2] < 0 for s in snaps))
    return rows


def print_summary(rows: list[dict]) -> None:
    for row in rows:
        print(f"{row['mode']} v_max {row['obstacle_speed']} round {row['round']}: {row['snapshots']} snapshots, "
              f"margin over idle's {row['advantage']:+6.1f} [{row['advantage_low']:+6.1f}, {row['advantage_high']:+6.1f}], "
              f"mean win rate {100 * row['win_rate']:4.1f} %, {row['below_idle']} below idle" + (
                  f" ({row['significantly_below_idle']} significantly, {row['significantly_above_idle']} significantly "
                  "above: paired by seed, 95 %)" if "significantly_below_idle" in row else ""), flush=True)
        if "kills_gain" in row:
            print(f"{'':>4}kills minus idle's in the seat {row['kills_gain']:+.2f} [{row['kills_gain_low']:+.2f}, "
                  f"{row['kills_gain_high']:+.2f}]: {row['kills_at_least_idle']} of {row['snapshots']} at least "
                  "idle's, "
                  f"{row['kills_significantly_below_idle']} significantly below (paired by seed, 95 %)", flush=True)


def paired_differences(results: list[dict], baseline: list[dict]) -> dict[str, tuple[float, float, float]]:
    """Each snapshot of ``results`` minus the baseline's snapshot of the same seat, mode, obstacle speed, seed
    and round (so two league settings are compared seat by seat on the same evaluation seeds): margin and win
    rate, kills per episode, means with 95 % t intervals across the pairs. Raises ValueError when a snapshot has no
    partner."""
    def keyed(rows: list[dict]) -> dict[tuple, dict]:
        out = {}
        for result in rows:
            config = facts_of(result)
            for team in ("red", "blue"):
                out[(config["mode"], config["obstacle_speed"], config["seed"], result["round"], team)] = result[team]
        return out

    ours, theirs = keyed(results), keyed(baseline)
    missing = sorted(set(ours) - set(theirs), key=str)
    if missing:
        raise ValueError(f"--versus has no snapshot for (mode, obstacle speed, seed, round, team) {missing[0]}")
    return {name: t_interval([ours[k][name] - theirs[k][name] for k in ours])
            for name in ("margin", "win_rate", "kills")}


def print_point(point: dict, label: str) -> None:
    print(f"{label:>28}  margin {point['margin']:+7.1f} [{point['margin_low']:+7.1f}, {point['margin_high']:+7.1f}]"
          f"  win {100 * point['win_rate']:5.1f} % [{100 * point['win_rate_low']:4.1f}, "
          f"{100 * point['win_rate_high']:4.1f}]  kills {point['kills']:.2f}  losses {point['losses']:.2f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_league_strength.py",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", help="league run directories")
    parser.add_argument("--from-json", nargs="+", default=None, metavar="FILE",
                        help="summarize earlier --out files instead of playing")
    parser.add_argument("--versus", nargs="+", default=None, metavar="FILE",
                        help="with --from-json: also print the paired differences against these --out files "
                             "(the same seeds, seats, modes, speeds and rounds)")
    parser.add_argument("--round", type=int, default=None, help="round of the snapshots (default: the last)")
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes per snapshot")
    parser.add_argument("--noise", type=float, default=0.1, help="evaluation action noise of both teams")
    parser.add_argument("--out", default=None, help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        if args.round is not None and args.round < 1:
            raise ValueError(f"--round must be >= 1, got {args.round}")
        if not args.noise >= 0:
            raise ValueError(f"--noise must be >= 0, got {args.noise}")
        if args.from_json:
            results = [r for name in args.from_json for r in json.loads(Path(name).read_text())]
            print_summary(summarize(results))
            if args.versus:
                baseline = [r for name in args.versus for r in json.loads(Path(name).read_text())]
                print_summary(summarize(baseline))
                diff = paired_differences(results, baseline)
                print(f"paired, {len(results) * 2} snapshots: margin {diff['margin'][0]:+.1f} "
                      f"[{diff['margin'][1]:+.1f}, {diff['margin'][2]:+.1f}], win rate "
                      f"{100 * diff['win_rate'][0]:+.1f} [{100 * diff['win_rate'][1]:+.1f}, "
                      f"{100 * diff['win_rate'][2]:+.1f}] points, kills {diff['kills'][0]:+.2f} "
                      f"[{diff['kills'][1]:+.2f}, {diff['kills'][2]:+.2f}] a game")
            return 0
        if args.versus:
            raise ValueError("--versus needs --from-json")
        if not args.runs:
            raise ValueError("name at least one run directory (or --from-json)")
        results = []
        for run in args.runs:
            result = strength(Path(run), args.round, args.episodes, args.noise)
            print(f"{run} (round {result['round']})")
            print_point(result["idle"], "idle vs idle")
            for team in ("red", "blue"):
                print_point(result[team], f"{team} snapshot vs idle")
                mean, low, high = paired_against_idle(result, team)
                kills = paired_kills_against_idle(result, team)
                print(f"{'':>28}  advantage over idle in its seat {mean:+7.1f} [{low:+7.1f}, {high:+7.1f}], kills "
                      f"{kills[0]:+.2f} [{kills[1]:+.2f}, {kills[2]:+.2f}] (paired by seed)", flush=True)
            results.append(result)
        if len(results) > 1:
            print_summary(summarize(results))
    except (ValueError, OSError, KeyError, ReplayError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
