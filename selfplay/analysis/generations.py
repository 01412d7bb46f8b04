"""The cross-generation matrix of one league run: every listed round of one team against every listed round of the
other (the checkpoint payoff matrix of Czarnecki et al. 2020, "Real World Games Look Like Spinning Tops").

Usage::

    selfplay generations RUN [--rounds 1 10 25 50 100] [--episodes 4] [--noise X] [--out DIR]

(``python -m selfplay.analysis.generations`` takes the same flags.)

**What is played.** The run's scenario (``config["scenario"]``; a run without the key plays the drones) has two
teams, the *first* and the *second* in the scenario's order (the drones' ``red`` / ``blue``, the mpe2 scenarios'
``adversary`` / ``good``). For every listed round i (a row) and every listed round j (a column), the first team's
round-i snapshot flies the first team against the second team's round-j snapshot: ``episodes`` games through
:func:`selfplay.measure.play_games` with ``seats=[first team]``, in the run's env config
(``config["env_resolved"]``), both teams under Gaussian action noise ``noise`` (default the run's evaluation noise
``config["eval_noise_used"]``, 0.1 where the run does not record it). Each snapshot flies the team it was trained
as, so every cell has one seat: that is what a generation of a team means (an mpe2 snapshot cannot fly the other
team anyway). Torch runs on :data:`selfplay.measure.TORCH_THREADS` threads (:func:`selfplay.measure.pinned_threads`).

**Rounds.** Default: the rounds among :data:`DEFAULT_ROUNDS` and the run's last round (the highest round with
snapshots of both teams) that have snapshots of both teams; when none of :data:`DEFAULT_ROUNDS` has, up to
:data:`MAX_SPREAD` rounds spread evenly over the rounds with snapshots of both teams (the first and the last
included). Listed rounds are sorted and played once each; the rows and the columns are the same rounds.

**Seeds.** Game k of every cell has the seed ``derive_seed(0, SEED_PURPOSE, k)``, ``k = 0 .. episodes - 1``
(:data:`SEED_PURPOSE` = 700, a purpose that no training, evaluation, live rating, tournament, head to head,
exploitability or strength curve draws): common random numbers, so two cells differ by their snapshots only.

**Scoring.** A game's outcome is :func:`selfplay.measure.outcome` for the first team: 1 for a win, ½ for a tie, 0 for
a loss (the second team's is 1 minus it); its margin the first team's summed reward minus the second's. A cell's
*win share* is the mean outcome over its games, its *margin* the mean margin, and each scenario fact
(``Game.facts``, e.g. ``touches`` in ``mpe2_simple_tag``, kills and arrivals per team for the drones) its mean per
game.

**Files** (:func:`write_matrix`; the CLI writes into ``--out``, default ``RUN/generations``):

* ``cross_generation.csv``: one row a cell: ``first_round``, ``second_round``, ``episodes``, ``win_share``,
  ``margin``, then one column per fact (its mean per game); floats written exactly (``repr``).
* ``cross_generation.png``: a heat map, rows the first team's rounds, columns the second team's, colour the first
  team's win share on 0..1, each cell's share written in it; the title names the teams and the run.
* ``cross_generation_<fact>.png``: the same heat map of each fact's mean per game (for predator and prey the
  touches say more than who won).
* ``generations.json``: the settings: ``run``, ``scenario``, ``teams``, ``rounds``, ``episodes``, ``noise``,
  ``seed_purpose``, ``seed_rule``, ``torch_threads``, ``facts`` and ``snapshots`` (each played snapshot's
  ``content_sha256``, by ``<team>/<round>``).

**Transitivity** (:func:`transitivity`), read off the win-share matrix W (rows the first team's rounds r_0 < ... <
r_last): for the first team, ``gain`` = the mean over the columns of W[r_last, j] − W[r_0, j], and for each pair of
consecutive rounds (a, b) ``step`` = the mean over the columns of W[b, j] − W[a, j] (paired by column: the same
opponent and seeds); for the second team the same with its own share 1 − W, over the rows. Positive: the later
generation does better than the earlier against the same opponents. A gain with falling steps, or rows that cross,
is the cycling the spinning-top picture warns about.

**The report.** ``selfplay report RUNS_DIR --generations-episodes E`` (default 2; 0: off) plays, for every run with
snapshots of both teams in at least two default rounds, its matrix at the default rounds with E episodes and the
run's noise, and writes ``cross_generation_<run>.csv`` / ``.png`` (and the fact maps) into the report's folder with a
section "Cross-generation matrix" (:func:`render`). A ``RUN/generations`` folder written with the same settings
(rounds, episodes, noise, seed purpose, torch threads, the same snapshot files) is read instead of playing again; a
matrix the report played is stored there when the folder holds none yet.

Bad input to the CLI (a folder that is not a league run, a round without snapshots of both teams, episodes < 1, a
negative noise) is refused with one line and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from selfplay.measure.threads import TORCH_THREADS

__all__ = ["CSV_NAME", "DEFAULT_ROUNDS", "EVAL_NOISE", "MAX_SPREAD", "PNG_NAME", "SEED_PURPOSE", "SEED_RULE",
           "SETTINGS_NAME", "GenerationsError", "build_parser", "cached_matrix", "cross_generation_matrix",
           "default_rounds", "episode_seeds", "main", "read_matrix", "render", "rounds_with_both_teams",
           "transitivity", "write_matrix"]

SEED_PURPOSE = 700
"""The seed purpose of these games (the league's are below 10, the other tools' 100-600)."""
SEED_RULE = "derive_seed(0, 700, k), k = 0 .. episodes - 1"
"""How game k's seed is drawn, recorded in ``generations.json``."""
DEFAULT_ROUNDS = (1, 10, 25, 50, 100)
"""The rounds played by default (with the run's last round), where they have snapshots of both teams."""
MAX_SPREAD = 6
"""How many rounds are spread over a run that has none of :data:`DEFAULT_ROUNDS`."""
EVAL_NOISE = 0.1
"""The evaluation noise of runs that do not record theirs."""
CSV_NAME = "cross_generation.csv"
PNG_NAME = "cross_generation.png"
SETTINGS_NAME = "generations.json"
OUT_FOLDER = "generations"
"""The CLI's default output folder inside the run (and where the report looks for a stored matrix)."""
BASE_COLUMNS = ("first_round", "second_round", "episodes", "win_share", "margin")
CACHE_KEYS = ("scenario", "teams", "rounds", "episodes", "noise", "seed_purpose", "torch_threads", "snapshots")
"""The settings a stored matrix must share to be reused."""


class GenerationsError(ValueError):
    """A bad request (exit status 2)."""


def episode_seeds(episodes: int) -> list[int]:
    """The seeds of games 0 .. episodes - 1 of every cell (:data:`SEED_RULE`)."""
    from selfplay.teamview.seeding import derive_seed

    return [derive_seed(0, SEED_PURPOSE, k) for k in range(episodes)]


# ---------------------------------------------------------------------------------------------- the run
def _run_config(run_dir: Path) -> dict[str, Any]:
    try:
        config = json.loads((run_dir / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise GenerationsError(f"{str(run_dir)!r} is not a league run directory (no readable config.json: "
                               f"{exc})") from None
    if not isinstance(config, dict):
        raise GenerationsError(f"{str(run_dir)!r} is not a league run directory (config.json is not an object)")
    if not (run_dir / "snapshots").is_dir():
        raise GenerationsError(f"{str(run_dir)!r} is not a league run directory (no snapshots/ folder)")
    return config


def _scenario_of(config: Mapping[str, Any], run_dir: Path) -> tuple[str, tuple[str, str]]:
    from selfplay import scenarios

    try:
        scenario = scenarios.get(config.get("scenario") or scenarios.DEFAULT_SCENARIO)
    except ValueError as exc:
        raise GenerationsError(f"run {str(run_dir)!r}: {exc}") from None
    first, second = scenario.teams
    return scenario.name, (first, second)


def rounds_with_both_teams(run_dir: str | os.PathLike[str], teams: Sequence[str]) -> list[int]:
    """The rounds of which ``run_dir`` has a snapshot of each of ``teams``, sorted.

    :raises ValueError: where :func:`selfplay.teamview.snapshots.list_snapshots` refuses the folder.
    """
    from selfplay.teamview.snapshots import list_snapshots

    entries = list_snapshots(run_dir)
    by_team = [{e.round for e in entries if e.team == team} for team in teams]
    return sorted(set.intersection(*by_team)) if by_team else []


def default_rounds(available: Sequence[int]) -> list[int]:
    """The default rounds of a run whose rounds with snapshots of both teams are ``available`` (module docstring)."""
    available = sorted(set(int(r) for r in available))
    if not available:
        return []
    fixed = [r for r in DEFAULT_ROUNDS if r in available]
    if fixed:
        return sorted({*fixed, available[-1]})
    picks = np.linspace(0, len(available) - 1, min(MAX_SPREAD, len(available)))
    return sorted({available[int(round(p))] for p in picks})


def _check_episodes(episodes: Any) -> int:
    if not isinstance(episodes, (int, np.integer)) or isinstance(episodes, bool) or episodes < 1:
        raise GenerationsError(f"episodes must be an integer >= 1, got {episodes!r}")
    return int(episodes)


def _check_noise(noise: Any) -> float:
    try:
        value = float(noise)
    except (TypeError, ValueError):
        raise GenerationsError(f"noise must be a number >= 0, got {noise!r}") from None
    if not math.isfinite(value) or value < 0:
        raise GenerationsError(f"noise must be a finite number >= 0, got {noise!r}")
    return value


def _snapshot_hash(path: Path) -> str:
    from safetensors import safe_open

    with safe_open(str(path), "pt") as handle:
        return str((handle.metadata() or {}).get("content_sha256", ""))


def _plan(run_dir: str | os.PathLike[str], rounds: Sequence[int] | None, episodes: int, noise: float | None,
          threads: int) -> dict[str, Any]:
    """The settings of a matrix, checked, without playing (what :func:`cross_generation_matrix` plays)."""
    from selfplay.teamview.snapshots import snapshot_path

    path = Path(run_dir)
    config = _run_config(path)
    scenario, teams = _scenario_of(config, path)
    episodes = _check_episodes(episodes)
    try:
        available = rounds_with_both_teams(path, teams)
    except ValueError as exc:
        raise GenerationsError(str(exc)) from None
    if not available:
        raise GenerationsError(f"{str(path)!r} has no round with snapshots of both teams ({' and '.join(teams)})")
    if rounds is None:
        wanted = default_rounds(available)
    else:
        wanted = []
        for r in rounds:
            if not isinstance(r, (int, np.integer)) or isinstance(r, bool):
                raise GenerationsError(f"a round is an integer, got {r!r}")
            wanted.append(int(r))
        wanted = sorted(set(wanted))
        if not wanted:
            raise GenerationsError("no rounds to play")
        missing = [r for r in wanted if r not in available]
        if missing:
            raise GenerationsError(f"round {missing[0]} has no snapshots of both teams ({' and '.join(teams)}) in "
                                   f"{str(path)!r}; rounds with both: {_ranges(available)}")
    noise = _check_noise(config.get("eval_noise_used", EVAL_NOISE) if noise is None else noise)
    snapshots = {f"{team}/{r}": _snapshot_hash(snapshot_path(path, team, r)) for team in teams for r in wanted}
    return {"run": str(path.resolve()), "run_name": path.resolve().name, "scenario": scenario, "teams": list(teams),
            "rounds": wanted, "episodes": episodes, "noise": noise, "seed_purpose": SEED_PURPOSE,
            "seed_rule": SEED_RULE, "torch_threads": int(threads), "snapshots": snapshots,
            "env": config.get("env_resolved")}


def _ranges(values: Sequence[int]) -> str:
    """``1-4, 7, 9-10``."""
    parts, start = [], None
    for k, v in enumerate(values):
        if start is None:
            start = v
        if k + 1 == len(values) or values[k + 1] != v + 1:
            parts.append(str(v) if v == start else f"{start}-{v}")
            start = None
    return ", ".join(parts)


# ---------------------------------------------------------------------------------------------- playing
def cross_generation_matrix(run_dir: str | os.PathLike[str], rounds: Sequence[int] | None = None, episodes: int = 4,
                            noise: float | None = None, *, threads: int = TORCH_THREADS) -> dict[str, Any]:
    """Play the cross-generation matrix of a league run (module docstring).

    :param rounds: the rounds (rows and columns); ``None``: :func:`default_rounds` of the run.
    :param episodes: games per cell.
    :param noise: both teams' action noise; ``None``: the run's evaluation noise.
    :param threads: torch threads to play on.
    :returns: ``{"run", "run_name", "scenario", "teams": [first, second], "rounds", "episodes", "noise", "seeds",
        "seed_purpose", "seed_rule", "torch_threads", "snapshots", "env", "win_share": (I, J) array of the first
        team's win share, "margin": (I, J) array of its mean margin, "facts": {fact: (I, J) array of its mean per
        game}, "games": {(first_round, second_round): [Game, ...]}}``, rows the rounds of the first team.
    :raises GenerationsError: for a folder that is not a league run, a round without snapshots of both teams,
        ``episodes`` < 1 or a negative noise.
    """
    from selfplay.measure import pinned_threads, play_games, score
    from selfplay.teamview.opponents import load_snapshot

    plan = _plan(run_dir, rounds, episodes, noise, threads)
    first, second = plan["teams"]
    wanted = plan["rounds"]
    seeds = episode_seeds(plan["episodes"])
    size = len(wanted)
    win_share, margin = np.zeros((size, size)), np.zeros((size, size))
    facts: dict[str, np.ndarray] = {}
    games: dict[tuple[int, int], list[Any]] = {}
    with pinned_threads(threads) as used:
        rows = [load_snapshot(plan["run"], first, round=r) for r in wanted]
        columns = [load_snapshot(plan["run"], second, round=r) for r in wanted]
        for i, player in enumerate(rows):
            for j, opponent in enumerate(columns):
                cell = play_games(player, opponent, seeds, seats=[first], noise=plan["noise"], env_config=plan["env"],
                                  scenario=plan["scenario"])
                games[(wanted[i], wanted[j])] = cell
                scored = score(cell)
                win_share[i, j], margin[i, j] = scored.win_share, scored.margin
                for name in _fact_names(cell):
                    facts.setdefault(name, np.full((size, size), np.nan))[i, j] = \
                        float(np.mean([g.facts[name] for g in cell]))
    return {**plan, "torch_threads": used, "seeds": seeds, "win_share": win_share, "margin": margin,
            "facts": facts, "games": games}


def _fact_names(games: Sequence[Any]) -> list[str]:
    """The numeric facts every game of ``games`` has, in the first game's order."""
    names = []
    for name, value in games[0].facts.items():
        if isinstance(value, (int, float, np.integer, np.floating)) and all(name in g.facts for g in games):
            names.append(str(name))
    return names


# ---------------------------------------------------------------------------------------------- figures
def transitivity(result: Mapping[str, Any]) -> dict[str, Any]:
    """Whether later generations beat earlier ones, read off the win-share matrix W of ``result``.

    For the first team (the rows, rounds r_0 < ... < r_last): ``gain`` = mean over the columns j of
    ``W[r_last, j] - W[r_0, j]``; ``steps`` = for each pair of consecutive rounds (a, b), the mean over the columns
    of ``W[b, j] - W[a, j]`` (a paired difference: the same opponents, the same seeds); ``rising`` = how many of
    those steps are above zero. For the second team (the columns) the same with its own win share ``1 - W``,
    averaged over the rows. Win shares count a tie ½; the numbers are shares (0.1 = 10 points).

    :returns: ``{"first": {...}, "second": {...}}``, each ``{"team", "from", "to", "gain", "steps": [{"from",
        "to", "difference"}, ...], "rising"}``; with one round ``gain`` is ``None`` and ``steps`` empty.
    """
    share = np.asarray(result["win_share"], dtype=float)
    rounds = [int(r) for r in result["rounds"]]
    first, second = result["teams"]

    def side(team: str, own: np.ndarray) -> dict[str, Any]:
        # own: rows this team's rounds, columns the opponent's; values this team's win share
        steps = [{"from": rounds[k], "to": rounds[k + 1], "difference": float(np.mean(own[k + 1] - own[k]))}
                 for k in range(len(rounds) - 1)]
        gain = float(np.mean(own[-1] - own[0])) if len(rounds) > 1 else None
        return {"team": team, "from": rounds[0], "to": rounds[-1], "gain": gain, "steps": steps,
                "rising": sum(s["difference"] > 0 for s in steps)}

    return {"first": side(first, share), "second": side(second, 1.0 - share.T)}


def _heat_map(matrix: np.ndarray, rounds: Sequence[int], teams: Sequence[str], title: str, label: str, path: Path,
              *, share: bool) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    size = len(rounds)
    fig = Figure(figsize=(max(4.8, 2.2 + 0.75 * size), 2.0 + 0.6 * size), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots()
    finite = matrix[np.isfinite(matrix)]
    if share:
        low, high, cmap = 0.0, 1.0, "PiYG"
    else:
        low = min(0.0, float(finite.min())) if finite.size else 0.0
        high = float(finite.max()) if finite.size else 1.0
        high = high if high > low else low + 1.0
        cmap = "viridis"
    image = axes.imshow(matrix, vmin=low, vmax=high, cmap=cmap, aspect="auto")
    for i in range(size):
        for j in range(size):
            value = matrix[i, j]
            text = "—" if not np.isfinite(value) else (f"{value:.2f}" if share else f"{value:.3g}")
            shade = (value - low) / (high - low) if np.isfinite(value) else 0.5
            dark = (0.2 < shade < 0.8) if share else shade > 0.6
            axes.text(j, i, text, ha="center", va="center", fontsize=8, color="black" if dark else "white")
    axes.set_xticks(range(size), [str(r) for r in rounds])
    axes.set_yticks(range(size), [str(r) for r in rounds])
    axes.set_xlabel(f"{teams[1]} round")
    axes.set_ylabel(f"{teams[0]} round")
    axes.set_title(title, fontsize=9)
    fig.colorbar(image, ax=axes, label=label)
    fig.savefig(path, dpi=100)


def _png_names(stem: str, facts: Sequence[str]) -> tuple[str, dict[str, str]]:
    return f"{stem}.png", {fact: f"{stem}_{fact}.png" for fact in facts}


def write_matrix(result: Mapping[str, Any], out_dir: str | os.PathLike[str], name: str | None = None
                 ) -> dict[str, Any]:
    """Write ``result`` (:func:`cross_generation_matrix` or :func:`read_matrix`) into ``out_dir`` (created if
    missing): ``cross_generation.csv``, ``cross_generation.png``, ``cross_generation_<fact>.png`` and
    ``generations.json`` (module docstring). With ``name`` the files are ``cross_generation_<name>.csv`` /
    ``.png`` / ``_<fact>.png`` and no ``generations.json`` (the report's copies, several runs in one folder).

    :returns: ``{"csv": str, "png": str, "facts": {fact: str}, "settings": str or None}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = "cross_generation" if name is None else f"cross_generation_{name}"
    rounds = [int(r) for r in result["rounds"]]
    teams = list(result["teams"])
    facts = list(result["facts"])
    share, margin = np.asarray(result["win_share"]), np.asarray(result["margin"])
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([*BASE_COLUMNS, *facts])
    for i, ri in enumerate(rounds):
        for j, rj in enumerate(rounds):
            writer.writerow([ri, rj, int(result["episodes"]), repr(float(share[i, j])), repr(float(margin[i, j])),
                             *(repr(float(result["facts"][f][i, j])) for f in facts)])
    csv_path = out / f"{stem}.csv"
    csv_path.write_text(buffer.getvalue(), encoding="utf-8")
    png, fact_pngs = _png_names(stem, facts)
    where = f"{result.get('run_name', '')}, " if result.get("run_name") else ""
    episodes = int(result["episodes"])
    matchup = f"{teams[0]} rounds (rows) against {teams[1]} rounds (columns)\n{where}{episodes} games a cell"
    _heat_map(share, rounds, teams, f"{teams[0]} win share: {matchup}", f"{teams[0]} win share", out / png,
              share=True)
    for fact, file in fact_pngs.items():
        _heat_map(np.asarray(result["facts"][fact]), rounds, teams, f"{fact} per game: {matchup}",
                  f"{fact} per game", out / file, share=False)
    settings_path = None
    if name is None:
        settings = {key: result.get(key) for key in ("run", "run_name", "scenario", "teams", "rounds", "episodes",
                                                     "noise", "seed_purpose", "seed_rule", "torch_threads")}
        settings["facts"] = facts
        settings["snapshots"] = dict(result.get("snapshots") or {})
        settings["files"] = [csv_path.name, png, *fact_pngs.values()]
        settings_path = out / SETTINGS_NAME
        settings_path.write_text(json.dumps(settings, indent=2) + "\n", encoding="utf-8")
    return {"csv": str(csv_path), "png": str(out / png), "facts": {f: str(out / p) for f, p in fact_pngs.items()},
            "settings": None if settings_path is None else str(settings_path)}


def read_matrix(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The matrix a :func:`write_matrix` folder holds (``cross_generation.csv`` with the settings of its
    ``generations.json``), in :func:`cross_generation_matrix`'s form, ``games`` empty.

    :raises OSError / ValueError: for a missing or unreadable file, or a CSV that is not a full square matrix.
    """
    out = Path(out_dir)
    settings = json.loads((out / SETTINGS_NAME).read_text(encoding="utf-8"))
    with open(out / CSV_NAME, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        facts = [c for c in (reader.fieldnames or []) if c not in BASE_COLUMNS]
        rows = list(reader)
    rounds = sorted({int(r["first_round"]) for r in rows})
    if sorted({int(r["second_round"]) for r in rows}) != rounds or len(rows) != len(rounds) ** 2 or not rounds:
        raise ValueError(f"{out / CSV_NAME} is not a square matrix of rounds")
    index = {r: k for k, r in enumerate(rounds)}
    size = len(rounds)
    share, margin = np.zeros((size, size)), np.zeros((size, size))
    fact_values = {f: np.zeros((size, size)) for f in facts}
    episodes = {int(r["episodes"]) for r in rows}
    for row in rows:
        i, j = index[int(row["first_round"])], index[int(row["second_round"])]
        share[i, j], margin[i, j] = float(row["win_share"]), float(row["margin"])
        for f in facts:
            fact_values[f][i, j] = float(row[f])
    return {**settings, "rounds": rounds, "episodes": episodes.pop() if len(episodes) == 1 else sorted(episodes),
            "seeds": episode_seeds(int(settings["episodes"])), "win_share": share, "margin": margin,
            "facts": fact_values, "games": {}}


def cached_matrix(run_dir: str | os.PathLike[str], episodes: int, rounds: Sequence[int] | None = None,
                  noise: float | None = None, *, threads: int = TORCH_THREADS) -> tuple[dict[str, Any], bool]:
    """(the matrix, whether it was read): ``RUN/generations`` when it was written with the same settings
    (:data:`CACHE_KEYS`: the same scenario, teams, rounds, episodes, noise, seed purpose, torch threads and
    snapshot files), else :func:`cross_generation_matrix` plays it (nothing is written).

    :raises GenerationsError: as :func:`cross_generation_matrix`.
    """
    plan = _plan(run_dir, rounds, episodes, noise, threads)
    folder = Path(run_dir) / OUT_FOLDER
    try:
        stored = read_matrix(folder)
        if all(stored.get(key) == plan[key] for key in CACHE_KEYS):
            return {**stored, "run": plan["run"], "run_name": plan["run_name"]}, True
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return cross_generation_matrix(run_dir, plan["rounds"], episodes, plan["noise"], threads=threads), False


# ---------------------------------------------------------------------------------------------- the report
def report_name(run_path: str | os.PathLike[str], runs_dir: str | os.PathLike[str]) -> str:
    """A run's name in the report's file names: its path below ``runs_dir`` joined with ``_`` (its folder's name
    when it is ``runs_dir`` itself), characters other than letters, digits, ``.``, ``_`` and ``-`` replaced."""
    path, root = Path(run_path).resolve(), Path(runs_dir).resolve()
    try:
        relative = path.relative_to(root)
    except ValueError:
        relative = Path(path.name)
    text = "_".join(relative.parts) or path.name
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def report_matrices(runs: Sequence[Any], runs_dir: str | os.PathLike[str], episodes: int
                    ) -> tuple[list[dict[str, Any]], list[str]]:
    """(the matrices, skipped lines) of the report's runs (:func:`selfplay.analysis.report.find_runs`): every run
    with snapshots of both teams in at least two :func:`default_rounds`, at those rounds with ``episodes`` games a
    cell and the run's noise, read from ``RUN/generations`` where it holds them (:func:`cached_matrix`). Each
    matrix has ``"name"`` (:func:`report_name`) and ``"cached"``. Nothing is written."""
    results, skipped = [], []
    if episodes < 1:
        return results, skipped
    for run in runs:
        path = Path(run.path)
        try:
            config = _run_config(path)
            _, teams = _scenario_of(config, path)
            rounds = default_rounds(rounds_with_both_teams(path, teams))
        except (OSError, ValueError):
            continue  # no snapshots (or none readable): no matrix to play
        if len(rounds) < 2:
            continue
        try:
            result, cached = cached_matrix(path, episodes, rounds)
        except (OSError, ValueError) as exc:
            skipped.append(f"{path}: no cross-generation matrix: {exc}")
            continue
        results.append({**result, "name": report_name(path, runs_dir), "cached": cached})
    return results, skipped


def _percent(value: float) -> str:
    return f"{100 * value:.0f}"


def render(results: Sequence[Mapping[str, Any]], out: Path) -> tuple[list[str], list[str]]:
    """(the report's "Cross-generation matrix" Markdown lines, the PNG files drawn into ``out``).

    Each matrix of ``results`` (:func:`report_matrices`) is written into ``out`` as ``cross_generation_<name>.csv``
    / ``.png`` / ``_<fact>.png`` (:func:`write_matrix`), and one the report played into ``RUN/generations`` when
    that folder holds no matrix yet (a failure to write there is ignored).
    """
    if not results:
        return [], []
    md = ["## Cross-generation matrix", "",
          "Each run's first team's snapshot of round i (rows) flies its own team against the second team's snapshot "
          "of round j (columns), the same seeds in every cell (`derive_seed(0, 700, k)`), at the run's evaluation "
          "noise (`selfplay.analysis.generations`; `selfplay generations RUN` plays one with more games). Cells: the "
          "first team's win share in % (ties count half; the second team's is 100 minus it), then each scenario "
          "fact's mean per game. *Gain*: the mean over the opponents of the last round's share minus the first's, "
          "in points; *steps*: the same between consecutive rounds.", ""]
    pictures: list[str] = []
    for result in results:
        name = str(result["name"])
        first, second = result["teams"]
        rounds = [int(r) for r in result["rounds"]]
        written = write_matrix(result, out, name=name)
        pictures += [written["png"], *written["facts"].values()]
        if not result.get("cached", True):
            store = Path(result["run"]) / OUT_FOLDER
            if not (store / SETTINGS_NAME).exists() and not (store / CSV_NAME).exists():
                try:
                    write_matrix(result, store)
                except OSError:
                    pass
        source = "read from `generations/`" if result.get("cached") else "played for this report"
        md += [f"### {name} ({result['scenario']})", "",
               f"{result['episodes']} games a cell, noise {result['noise']:g}, {source} "
               f"(`{Path(written['csv']).name}`).", "",
               f"{first} win share in % (rows: {first} round; columns: {second} round):", ""]
        header = [f"{first} \\ {second}", *map(str, rounds)]
        md += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        share = np.asarray(result["win_share"])
        for i, r in enumerate(rounds):
            md.append("| " + " | ".join([str(r), *(_percent(v) for v in share[i])]) + " |")
        md.append("")
        for fact, values in result["facts"].items():
            md += [f"{fact} per game:", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            for i, r in enumerate(rounds):
                md.append("| " + " | ".join([str(r), *(f"{v:.3g}" for v in np.asarray(values)[i])]) + " |")
            md.append("")
        trend = transitivity(result)
        for key in ("first", "second"):
            t = trend[key]
            if t["gain"] is None:
                continue
            steps = ", ".join(f"{s['from']}→{s['to']} {100 * s['difference']:+.0f}" for s in t["steps"])
            md.append(f"* {t['team']}: gain round {t['from']}→{t['to']} {100 * t['gain']:+.0f} points; steps "
                      f"{steps} ({t['rising']} of {len(t['steps'])} rising).")
        md += ["", f"![Cross-generation matrix, {name}]({Path(written['png']).name})", ""]
        for fact, picture in written["facts"].items():
            md += [f"![{fact}, {name}]({Path(picture).name})", ""]
    return md, pictures


# ---------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m selfplay.analysis.generations",
        description="Cross-generation matrix: every listed round of one team against every listed round of the "
                    "other, for one league run.")
    parser.add_argument("run", metavar="RUN", help="a league run directory")
    parser.add_argument("--rounds", type=int, nargs="+", default=None,
                        help=f"rounds to play (default: those of {' '.join(map(str, DEFAULT_ROUNDS))} and the last "
                             "with snapshots of both teams)")
    parser.add_argument("--episodes", type=int, default=4, help="games per cell (default 4)")
    parser.add_argument("--noise", type=float, default=None, help="evaluation noise (default: the run's)")
    parser.add_argument("--out", metavar="DIR", default=None, help="output folder (default: RUN/generations)")

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message}\n")

    parser.error = error  # type: ignore[method-assign]  (one line, exit status 2)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring); returns the exit status."""
    from selfplay.measure import pinned_threads

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with pinned_threads() as threads:
            result = cross_generation_matrix(args.run, args.rounds, args.episodes, args.noise, threads=threads)
        written = write_matrix(result, Path(args.run) / OUT_FOLDER if args.out is None else args.out)
    except (GenerationsError, OSError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    first, second = result["teams"]
    print(f"{result['run_name']}: {first} (rows) against {second} (columns), {first} win share in %, "
          f"{result['episodes']} games a cell, noise {result['noise']:g}")
    print("round " + "".join(f"{r:>6}" for r in result["rounds"]))
    for r, row in zip(result["rounds"], result["win_share"]):
        print(f"{r:>5} " + "".join(f"{_percent(v):>6}" for v in row))
    for t in transitivity(result).values():
        if t["gain"] is not None:
            print(f"{t['team']}: gain round {t['from']}->{t['to']} {100 * t['gain']:+.0f} points, "
                  f"{t['rising']} of {len(t['steps'])} steps rising")
    print(written["csv"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
