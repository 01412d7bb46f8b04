"""Strength over rounds: every run's snapshots of several rounds against the scripted anchor panel, with intervals.

Usage::

    python benchmarks/bench_strength_curve.py RUN [RUN ...] --out DIR [--rounds 1 10 25 50 75 100]
        [--against idle intercept pursuit] [--episodes 10] [--noise 0.1] [--workers 2]
    python benchmarks/bench_strength_curve.py --from-csv DIR/episodes.csv [--rounds 1 50 100]   # reprint the summary
    python benchmarks/bench_strength_curve.py --from-csv A/episodes.csv --versus B/episodes.csv   # A against B
    (``--from-csv`` and ``--versus`` also read a gzipped ``episodes.csv.gz``)

For every run directory, team and round, the team's snapshot of that round flies its own team (a red snapshot red,
a blue one blue) against every ``--against`` scripted team for ``--episodes`` episodes, both teams with evaluation
noise ``--noise`` (default: the run's own evaluation noise), in the run's env config (kept in ``DIR/runs.json``), on seeds that no training, evaluation, rating or head
to head draws and that are the same for every snapshot (``derive_seed(0, 600, k)``: common random numbers). Every
episode is appended to ``DIR/episodes.csv`` as its snapshot finishes, so a rerun resumes.

Printed per (obstacle speed, mode, round), over all snapshots of the runs of that cell (runs are the clusters):

- the **win share** against each anchor and against the whole panel (a win 1, a tie ½, a loss 0), each a mean
  over snapshots with a 95 % bootstrap interval that resamples runs;
- the **panel rating**: each snapshot's OpenSkill μ rated against the anchors, whose ratings are held at the live
  panel's (:func:`selfplay.league.rating.make_panel`), so it is on the scale of rounds.csv's ``<team>_rating``;
  mean and the same run bootstrap;
- the **scripted exploiter's share**: against each snapshot, the best anchor's win share over it (the anchor that
  does best against that snapshot), a lower bound on its exploitability by the panel (lower: harder to exploit);
  mean and the same run bootstrap;
- the mean cumulative gradient steps both teams spent up to that round (``rounds.csv``), for strength per gradient
  step;
- the **rise** between consecutive listed rounds: the panel win share and rating of round b minus round a, paired
  by snapshot, with the run bootstrap: a rise is established where the interval is above zero.

Then per obstacle speed and anchor, over every snapshot after round 1: the share of the outcomes' variance that
the seat and the episode seed explain (the variance of the per-(seat, seed) mean outcomes over the variance of the
outcomes), and how many (seat, seed) pairs nearly every snapshot wins or loses (a mean outcome above 0.9 or below
0.1): where the seed decides most episodes whatever the snapshot, no snapshot's share can move far from the
others'.

``--versus B/episodes.csv`` (with ``--from-csv A/episodes.csv``) sets two measurements of the same seeds side by
side: per (obstacle speed, round, anchor), A's win share minus B's, paired by mode, run seed, team and episode seed
(runs of the same mode and league seed are matched, whatever their other flags), with the run bootstrap. It is how a learner
lever is judged against the default on the same seeds.

Nothing is asserted.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Sequence

import numpy as np

COLUMNS = ("run", "mode", "obstacle_speed", "seed", "team", "round", "gradient_steps", "anchor", "episode",
           "episode_seed", "noise", "own_reward", "anchor_reward", "outcome")
CURVE_PURPOSE = 600
"""The seed purpose of these episodes (the league's are below 10, the tools' 100-500)."""
BOOTSTRAP_DRAWS = 2000


def episode_seeds(episodes: int) -> list[int]:
    from selfplay.teamview.seeding import derive_seed

    return [derive_seed(0, CURVE_PURPOSE, k) for k in range(episodes)]


def run_facts(run: Path) -> dict[str, Any]:
    config = json.loads((run / "config.json").read_text())
    with open(run / "rounds.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    cumulative, total = {}, 0
    for row in rows:
        total += int(row["gradient_steps"])
        cumulative[int(row["round"])] = total
    return {"mode": config["mode"], "obstacle_speed": config["obstacle_speed"], "seed": config["seed"],
            "noise": config["eval_noise_used"], "gradient_steps": cumulative, "env": config["env_resolved"]}


def play_snapshot(job: tuple[str, str, int, tuple[str, ...], int, float | None]) -> list[dict[str, Any]]:
    """Every episode of one snapshot against every anchor."""
    from selfplay.teamview.match import play_match
    from selfplay.teamview.opponents import load_snapshot

    run_dir, team, round_index, anchors, episodes, noise = job
    run = Path(run_dir)
    facts = run_facts(run)
    noise = facts["noise"] if noise is None else noise
    player = load_snapshot(run, team, round_index)
    rows = []
    for anchor in anchors:
        for k, seed in enumerate(episode_seeds(episodes)):
            first, second = (player, anchor) if team == "red" else (anchor, player)
            result = play_match(first, second, seed=seed, noise=noise)
            own, other = result.rewards[team], result.rewards[result.teams[1 - result.teams.index(team)]]
            outcome = 0.5 if result.winner == "tie" else float(result.winner == team)
            rows.append({"run": run.name, "mode": facts["mode"], "obstacle_speed": facts["obstacle_speed"],
                         "seed": facts["seed"], "team": team, "round": round_index,
                         "gradient_steps": facts["gradient_steps"].get(round_index, ""), "anchor": anchor,
                         "episode": k, "episode_seed": seed, "noise": noise, "own_reward": own, "anchor_reward": other,
                         "outcome": outcome})
    return rows


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)  # the presets' small networks step fastest on one


def read_episodes(path: Path) -> list[dict[str, Any]]:
    """The rows of an ``episodes.csv``, or of a gzipped one (``episodes.csv.gz``, how ``results/`` stores them)."""
    opener = gzip.open if Path(path).suffix == ".gz" else open
    with opener(path, "rt", newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        row["obstacle_speed"] = float(row["obstacle_speed"])
        row["round"] = int(row["round"])
        row["seed"] = int(row["seed"])
        row["episode"] = int(row["episode"])
        row["outcome"] = float(row["outcome"])
        row["noise"] = float(row["noise"])
        row["own_reward"] = float(row["own_reward"])
        row["anchor_reward"] = float(row["anchor_reward"])
        row["gradient_steps"] = int(row["gradient_steps"]) if row["gradient_steps"] != "" else 0
    return rows


def run_bootstrap(per_run: dict[str, list[float]], rng: np.random.Generator) -> tuple[float, float, float]:
    """Mean over all values, and the 95 % percentile interval of the mean when runs are resampled."""
    runs = sorted(per_run)
    values = [np.asarray(per_run[r], dtype=float) for r in runs]
    mean = float(np.concatenate(values).mean())
    means = np.empty(BOOTSTRAP_DRAWS)
    for b in range(BOOTSTRAP_DRAWS):
        pick = rng.integers(0, len(runs), len(runs))
        means[b] = np.concatenate([values[i] for i in pick]).mean()
    low, high = np.percentile(means, [2.5, 97.5])
    return mean, float(low), float(high)


def snapshot_ratings(rows: Sequence[dict[str, Any]], anchor_ratings: dict[str, tuple[float, float]]
                     ) -> dict[tuple[str, str, int], float]:
    """Each snapshot's OpenSkill μ against anchors held at ``anchor_ratings``, episodes in a fixed order."""
    from openskill.models import PlackettLuce

    model = PlackettLuce()
    games: dict[tuple[str, str, int], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        games[(row["run"], row["team"], row["round"])].append(row)
    out = {}
    for key, episodes in games.items():
        rating = model.rating()
        for row in sorted(episodes, key=lambda r: (r["anchor"], r["episode"])):
            mu, sigma = anchor_ratings[row["anchor"]]
            ranks = [0, 0] if row["outcome"] == 0.5 else ([0, 1] if row["outcome"] == 1.0 else [1, 0])
            (rating,), _ = model.rate([[rating], [model.rating(mu=mu, sigma=sigma)]], ranks=ranks)
        out[key] = float(rating.mu)
    return out


def summarize(rows: Sequence[dict[str, Any]], envs: dict[str, dict[str, Any]]) -> list[str]:
    """The printed summary (module docstring); ``envs`` maps each run's name to its env config (``runs.json``)."""
    from envs.config import UAVConfig
    from selfplay.league.rating import make_panel

    lines = []
    rng = np.random.default_rng(0)
    anchors = sorted({r["anchor"] for r in rows})
    cells: dict[tuple[float, str], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        cells[(row["obstacle_speed"], row["mode"])].append(row)
    panels: dict[tuple[float, float], dict[str, tuple[float, float]]] = {}
    for (speed, mode), cell in sorted(cells.items()):
        noise = cell[0]["noise"]
        env = json.dumps(envs[cell[0]["run"]], sort_keys=True)
        if (env, noise) not in panels:  # the live ratings' panel of this env config and noise
            panel = make_panel("uav_confrontation_v0", UAVConfig.from_dict(json.loads(env)), noise)
            panels[(env, noise)] = panel.ratings
        ratings = snapshot_ratings(cell, panels[(env, noise)])
        lines.append(f"v_max {speed:g} m/s, {mode}: {len({r['run'] for r in cell})} runs, "
                     f"{len({r['episode'] for r in cell})} episodes per snapshot and anchor")
        header = "  round  grad steps  " + "  ".join(f"{'vs ' + a:>22}" for a in anchors) + \
            f"  {'vs panel':>22}  {'panel rating':>22}  {'scripted exploiter':>22}"
        lines.append(header)
        rounds = sorted({r["round"] for r in cell})
        panel_share: dict[int, dict[tuple[str, str], float]] = {}
        for round_index in rounds:
            at = [r for r in cell if r["round"] == round_index]
            parts = []
            for anchor in anchors:
                per_run: dict[str, list[float]] = defaultdict(list)
                for r in at:
                    if r["anchor"] == anchor:
                        per_run[r["run"]].append(r["outcome"])
                m, lo, hi = run_bootstrap(per_run, rng)
                parts.append(f"{100 * m:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]")
            by_snapshot: dict[tuple[str, str], list[float]] = defaultdict(list)
            for r in at:
                by_snapshot[(r["run"], r["team"])].append(r["outcome"])
            panel_share[round_index] = {k: float(np.mean(v)) for k, v in by_snapshot.items()}
            per_run = defaultdict(list)
            for (run, _team), share in panel_share[round_index].items():
                per_run[run].append(share)
            m, lo, hi = run_bootstrap(per_run, rng)
            parts.append(f"{100 * m:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]")
            per_run = defaultdict(list)
            for (run, team, rnd), mu in ratings.items():
                if rnd == round_index:
                    per_run[run].append(mu)
            m, lo, hi = run_bootstrap(per_run, rng)
            parts.append(f"{m:6.2f} [{lo:6.2f}, {hi:6.2f}]")
            by_anchor: dict[tuple[str, str, str], list[float]] = defaultdict(list)
            for r in at:
                by_anchor[(r["run"], r["team"], r["anchor"])].append(1.0 - r["outcome"])
            best: dict[tuple[str, str], float] = {}
            for (run, team, _anchor), shares in by_anchor.items():
                best[(run, team)] = max(best.get((run, team), 0.0), float(np.mean(shares)))
            per_run = defaultdict(list)
            for (run, _team), share in best.items():
                per_run[run].append(share)
            m, lo, hi = run_bootstrap(per_run, rng)
            parts.append(f"{100 * m:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]")
            steps = np.mean([r["gradient_steps"] for r in at])
            lines.append(f"  {round_index:5d}  {steps:10.0f}  " + "  ".join(parts))
        for a, b in zip(rounds, rounds[1:]):
            share_rise: dict[str, list[float]] = defaultdict(list)
            rating_rise: dict[str, list[float]] = defaultdict(list)
            for (run, team), share in panel_share[b].items():
                if (run, team) in panel_share[a]:
                    share_rise[run].append(share - panel_share[a][(run, team)])
                    rating_rise[run].append(ratings[(run, team, b)] - ratings[(run, team, a)])
            sm, slo, shi = run_bootstrap(share_rise, rng)
            rm, rlo, rhi = run_bootstrap(rating_rise, rng)
            verdict = "rises" if rlo > 0 else ("falls" if rhi < 0 else "open")
            lines.append(f"  rise {a:3d} -> {b:3d}: panel share {100 * sm:+5.1f} points [{100 * slo:+5.1f}, "
                         f"{100 * shi:+5.1f}], rating {rm:+5.2f} [{rlo:+5.2f}, {rhi:+5.2f}]: {verdict}")
        lines.append("")
    lines += seed_dominance(rows)
    return lines


def seed_dominance(rows: Sequence[dict[str, Any]]) -> list[str]:
    """How much of each anchor's outcomes the seat and the episode seed decide (module docstring)."""
    lines = ["How much the seat and the episode seed decide (every snapshot after round 1):"]
    groups: dict[tuple[float, str], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        if row["round"] != 1:
            groups[(row["obstacle_speed"], row["anchor"])].append(row)
    for (speed, anchor), group in sorted(groups.items()):
        outcomes = np.array([r["outcome"] for r in group])
        by_seed: dict[tuple[str, int], list[float]] = defaultdict(list)
        for r in group:
            by_seed[(r["team"], r["episode"])].append(r["outcome"])
        means = {k: float(np.mean(v)) for k, v in by_seed.items()}
        fitted = np.array([means[(r["team"], r["episode"])] for r in group])
        explained = float(fitted.var() / outcomes.var()) if outcomes.var() > 0 else 1.0
        decided = sum(m > 0.9 or m < 0.1 for m in means.values())
        lines.append(f"  v_max {speed:g}, vs {anchor}: win share {100 * outcomes.mean():.1f} %, {100 * explained:.0f} % "
                     f"of the variance explained by (seat, seed); {decided} of {len(means)} (seat, seed) pairs "
                     f"decided alike for nearly every snapshot")
    return lines + [""]


def versus(rows_a: Sequence[dict[str, Any]], rows_b: Sequence[dict[str, Any]]) -> list[str]:
    """A's win share minus B's, paired by (mode, seed, team, episode) within each (speed, round, anchor)."""
    rng = np.random.default_rng(0)

    def pair_key(r: dict[str, Any]) -> tuple:
        return r["mode"], r["obstacle_speed"], r["round"], r["anchor"], r["seed"], r["team"], r["episode"]

    index = {pair_key(r): r["outcome"] for r in rows_b}
    cells: dict[tuple[float, int, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows_a:
        key = pair_key(r)
        if key in index:
            cells[(r["obstacle_speed"], r["round"], r["anchor"])][r["seed"]].append(r["outcome"] - index[key])
    lines = ["A minus B, win share in points, paired by mode, seed, team and episode (95 % run bootstrap):"]
    panel: dict[tuple[float, int], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for (speed, round_index, anchor), per_seed in sorted(cells.items()):
        m, lo, hi = run_bootstrap(per_seed, rng)
        lines.append(f"  v_max {speed:g}, round {round_index:3d}, vs {anchor:<9}: {100 * m:+5.1f} [{100 * lo:+5.1f}, "
                     f"{100 * hi:+5.1f}] ({len(per_seed)} seeds)")
        for seed, values in per_seed.items():
            panel[(speed, round_index)][seed].extend(values)
    for (speed, round_index), per_seed in sorted(panel.items()):
        m, lo, hi = run_bootstrap(per_seed, rng)
        lines.append(f"  v_max {speed:g}, round {round_index:3d}, vs the panel: {100 * m:+5.1f} [{100 * lo:+5.1f}, "
                     f"{100 * hi:+5.1f}]")
    return lines if len(lines) > 1 else ["no episodes in common"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", help="league run directories")
    parser.add_argument("--out", help="folder of episodes.csv and summary.txt")
    parser.add_argument("--rounds", type=int, nargs="+", default=None,
                        help="rounds to play (default 1 10 25 50 75 100); with --from-csv, the rounds to summarize")
    parser.add_argument("--against", nargs="+", default=["idle", "intercept", "pursuit"])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--noise", type=float, default=None, help="evaluation noise (default: each run's)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--from-csv", help="reprint the summary of an episodes.csv")
    parser.add_argument("--versus", help="with --from-csv: another episodes.csv to set it against, paired")
    args = parser.parse_args(argv)
    if args.versus and not args.from_csv:
        parser.error("--versus needs --from-csv")
    if args.from_csv and args.versus:
        print("\n".join(versus(read_episodes(Path(args.from_csv)), read_episodes(Path(args.versus)))))
        return 0
    if args.from_csv:
        path = Path(args.from_csv)
        envs = json.loads((path.parent / "runs.json").read_text())
        rows = [r for r in read_episodes(path) if args.rounds is None or r["round"] in args.rounds]
        print("\n".join(summarize(rows, envs)))
        return 0
    if args.rounds is None:
        args.rounds = [1, 10, 25, 50, 75, 100]
    if not args.runs or not args.out:
        parser.error("give RUN directories and --out (or --from-csv)")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    for run in args.runs:
        if not (Path(run) / "config.json").is_file():
            parser.error(f"{run!r} is not a league run directory (no config.json in it)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "episodes.csv"
    envs_path = out / "runs.json"
    envs = json.loads(envs_path.read_text()) if envs_path.exists() else {}
    for run in args.runs:
        envs[Path(run).name] = run_facts(Path(run))["env"]
    envs_path.write_text(json.dumps(envs, indent=1, sort_keys=True))
    done = set()
    if path.exists():
        done = {(r["run"], r["team"], r["round"]) for r in read_episodes(path)}
    jobs = []
    for run in args.runs:
        for round_index in args.rounds:
            for team in ("red", "blue"):
                if (Path(run).name, team, round_index) not in done:
                    jobs.append((str(run), team, round_index, tuple(args.against), args.episodes, args.noise))
    new_file = not path.exists()
    pool = ProcessPoolExecutor(args.workers, initializer=_one_thread) if args.workers > 1 else None
    try:
        with open(path, "a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            if new_file:
                writer.writeheader()
            for rows in (pool.map(play_snapshot, jobs) if pool else map(play_snapshot, jobs)):
                writer.writerows(rows)
                handle.flush()
    finally:
        if pool is not None:
            pool.shutdown()
    lines = summarize(read_episodes(path), envs)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
