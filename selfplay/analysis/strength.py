"""The report's "Strength" section: the tournament ratings of :mod:`selfplay.analysis.ratings`, by mode and speed.

Input: every ``ratings.csv`` under the report's runs folder (with its ``winrate.csv`` beside it), e.g. one
tournament per obstacle speed written with ``python -m selfplay.analysis.ratings RUN ... --out
RUNS_DIR/ratings/v0.05``. A run is matched to the first tournament (sorted path order) that rated its snapshots
(``ratings.csv`` column ``run`` = the run directory's name).

Per run, at its last rated round R: the run's rating is the mean μ of its red and blue snapshots of round R,
its win rate against a scripted team the mean of both snapshots' win rates against it. Strength per round
is the rating gain from the first rated round R0 to R divided by R − R0; strength per gradient step the same
gain per 10,000 gradient steps spent in rounds R0 + 1 .. R (``rounds.csv`` column ``gradient_steps``, both
teams). Per (speed, mode): the mean over seeds with a 95 % Student t interval. Ratings are comparable only
within one tournament, so the modes are compared (semi-static − simultaneous, paired by seed where both ran,
else Welch) only where both were rated in the same tournament.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from selfplay.measure.intervals import gain_rates, t_interval, welch_interval

__all__ = ["find_tournaments", "render_strength", "run_strength", "strength_results", "strength_section"]

STRENGTH_COLUMNS = ("obstacle_speed", "mode", "seed", "tournament", "round", "rating", "rating_red", "rating_blue",
                    "first_round", "gain_per_round", "gradient_steps", "gain_per_10k_gradient_steps",
                    "episodes_per_round")


def find_tournaments(runs_dir: str | os.PathLike[str]) -> list[Path]:
    """Folders under ``runs_dir`` holding a ``ratings.csv``, in sorted path order."""
    found = []
    for current, dirs, files in os.walk(runs_dir):
        dirs.sort()
        if "ratings.csv" in files:
            found.append(Path(current))
    return found


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _load(folder: Path) -> tuple[dict[str, dict[str, str]], dict[str, dict[str, str]]]:
    ratings = {row["player"]: row for row in _read_csv(folder / "ratings.csv")}
    winrate_path = folder / "winrate.csv"
    rates = {row["player"]: row for row in _read_csv(winrate_path)} if winrate_path.is_file() else {}
    return ratings, rates


def run_strength(run: Any, tournament: Path, ratings: Mapping[str, Mapping[str, str]],
                 rates: Mapping[str, Mapping[str, str]]) -> dict[str, Any] | None:
    """The strength figures of one run (module docstring), or ``None`` if the tournament did not rate it."""
    name = run.path.name
    rounds = sorted({int(r["round"]) for r in ratings.values() if r["run"] == name and r["round"]})
    if not rounds:
        return None
    last, first = rounds[-1], rounds[0]

    def mu(team: str, r: int) -> float | None:
        row = ratings.get(f"{name}/{team}/r{r:03d}")
        return float(row["mu"]) if row else None

    red, blue = mu("red", last), mu("blue", last)
    if red is None or blue is None:
        return None
    rating = (red + blue) / 2.0
    start = [mu(t, first) for t in ("red", "blue")]
    gain = rating - sum(start) / 2.0 if None not in start and last > first else None
    steps = sum(int(row["gradient_steps"]) for row in run.rows if first < int(row["round"]) <= last)
    scripted = sorted(p for p, r in ratings.items() if r["team"] == "scripted")
    win = {}
    for opponent in scripted:
        values = [rates.get(f"{name}/{t}/r{last:03d}", {}).get(opponent, "") for t in ("red", "blue")]
        values = [float(v) for v in values if v not in ("", None)]
        win[opponent] = sum(values) / len(values) if values else None
    per_round, per_unit = gain_rates(gain, last - first, steps)
    return {"obstacle_speed": run.obstacle_speed, "mode": run.mode, "seed": run.seed, "tournament": str(tournament),
            "round": last, "rating": rating, "rating_red": red, "rating_blue": blue, "first_round": first,
            "gain_per_round": per_round, "gradient_steps": steps, "gain_per_10k_gradient_steps": per_unit,
            "episodes_per_round": run.config.get("episodes_per_round", 1), "win": win}


def _fmt(value: float | None, digits: int = 2) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def _mean_ci(values: Sequence[float | None], digits: int = 2) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "—"
    interval = t_interval(values)
    if interval is None:
        return f"{values[0]:.{digits}f} (1 seed)"
    return f"{interval[0]:.{digits}f} [{interval[1]:.{digits}f}, {interval[2]:.{digits}f}]"


def _compare(rows_s: Sequence[Mapping[str, Any]], rows_m: Sequence[Mapping[str, Any]]) -> str:
    by_seed_s = {r["seed"]: r["rating"] for r in rows_s}
    by_seed_m = {r["seed"]: r["rating"] for r in rows_m}
    paired = sorted(set(by_seed_s) & set(by_seed_m))
    if len(paired) >= 2:
        interval = t_interval([by_seed_s[s] - by_seed_m[s] for s in paired])
        how = f"paired over {len(paired)} seeds"
    else:
        interval = welch_interval(list(by_seed_s.values()), list(by_seed_m.values()))
        how = "Welch, unpaired"
    if interval is None:
        return "too few seeds to say which mode made the stronger team."
    diff, low, high = interval
    verdict = ("semi-static play made the stronger team" if low > 0 else
               "simultaneous play made the stronger team" if high < 0 else
               "neither mode made a clearly stronger team (the interval includes 0)")
    return f"semi-static − simultaneous rating {diff:+.2f} [{low:+.2f}, {high:+.2f}] ({how}): **{verdict}**."


def strength_results(runs: Sequence[Any], runs_dir: str | os.PathLike[str]
                     ) -> tuple[list[Path], list[dict[str, Any]]]:
    """The tournaments under ``runs_dir`` and, for each run one of them rated, its :func:`run_strength` figures
    from the first that did."""
    tournaments = find_tournaments(runs_dir)
    loaded = {folder: _load(folder) for folder in tournaments}
    results = []
    for run in runs:
        for folder, (ratings, rates) in loaded.items():
            result = run_strength(run, folder, ratings, rates)
            if result is not None:
                results.append(result)
                break
    return tournaments, results


def strength_section(runs: Sequence[Any], runs_dir: str | os.PathLike[str]) -> tuple[list[str], list[list[str]]]:
    """(markdown lines of the section, strength.csv rows) for the report's runs."""
    return render_strength(*strength_results(runs, runs_dir), runs_dir)


def render_strength(tournaments: Sequence[Path], results: Sequence[Mapping[str, Any]],
                    runs_dir: str | os.PathLike[str]) -> tuple[list[str], list[list[str]]]:
    """(markdown lines of the section, strength.csv rows) from :func:`strength_results`; tournament folders are
    named relative to ``runs_dir``."""
    md = ["## Strength", ""]
    if not tournaments:
        md += ["No tournament ratings found under the runs folder. To rate the runs, play a tournament per obstacle "
               "speed, e.g. `python -m selfplay.analysis.ratings RUNS_DIR/*_v0.05_* --out RUNS_DIR/ratings/v0.05` "
               "(docs/guide.md), then rebuild this report.", ""]
        return md, []
    if not results:
        md += [f"The tournaments found ({', '.join(str(t) for t in tournaments)}) rate none of these runs.", ""]
        return md, []
    md += ["Ratings: OpenSkill Plackett–Luce μ from a cross-play tournament of snapshots and scripted teams "
           "(`selfplay.analysis.ratings`); a run's rating is the mean of its two teams' μ at its last rated round; "
           "mean over seeds with a 95 % t interval. Gain per round and per 10k gradient steps: rating gain from "
           "the first rated round to the last, per round and per 10,000 gradient steps spent in between "
           "(`--equal-compute` runs give semi-static play the gradient steps of simultaneous play).", ""]
    scripted = sorted({name for r in results for name in r["win"]})
    csv_rows = []
    for speed in sorted({r["obstacle_speed"] for r in results}):
        at_speed = [r for r in results if r["obstacle_speed"] == speed]
        md += [f"### Obstacle max speed {speed:g} m/s", ""]
        header = ["Mode", "Seeds", "Round", "Rating μ", "Gain / round", "Gain / 10k grad. steps",
                  "Grad. steps", *[f"Win rate vs {s}" for s in scripted]]
        body = []
        for mode in ("semi-static", "simultaneous"):
            rows = [r for r in at_speed if r["mode"] == mode]
            if not rows:
                continue
            rounds = sorted({r["round"] for r in rows})
            body.append([f"{mode} (episodes/round {', '.join(sorted({str(r['episodes_per_round']) for r in rows}))})",
                         str(len(rows)), ", ".join(map(str, rounds)), _mean_ci([r["rating"] for r in rows]),
                         _mean_ci([r["gain_per_round"] for r in rows], 3),
                         _mean_ci([r["gain_per_10k_gradient_steps"] for r in rows], 3),
                         _fmt(sum(r["gradient_steps"] for r in rows) / len(rows), 0),
                         *[_mean_ci([r["win"].get(s) for r in rows]) for s in scripted]])
        md += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        md += ["| " + " | ".join(row) + " |" for row in body] + [""]
        by_tournament: dict[str, dict[str, list]] = {}
        for r in at_speed:
            by_tournament.setdefault(r["tournament"], {}).setdefault(r["mode"], []).append(r)
        for folder, modes in by_tournament.items():
            if "semi-static" in modes and "simultaneous" in modes:
                md += [f"Tournament `{os.path.relpath(folder, runs_dir)}`: "
                       + _compare(modes["semi-static"], modes["simultaneous"]), ""]
            else:
                md += [f"Tournament `{os.path.relpath(folder, runs_dir)}` rated only {', '.join(modes)} runs: "
                       "no comparison of the modes (ratings compare within one tournament).", ""]
        for r in at_speed:
            csv_rows.append([_fmt(r[c], 6) if isinstance(r[c], float) or r[c] is None else str(r[c])
                             for c in STRENGTH_COLUMNS])
    return md, csv_rows
