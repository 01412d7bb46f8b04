"""Strength curves: every run's snapshots of several rounds against a panel of scripted anchors, with intervals
whose unit is the run.

Usage::

    selfplay curves RUN [RUN ...] --out DIR [--rounds 1 10 25 50 75 100] [--against idle intercept pursuit]
        [--episodes 10] [--noise 0.1] [--workers 2] [--threads 1]
    selfplay curves --from-csv DIR/episodes.csv [--rounds 1 50 100]      # reprint the summary
    selfplay curves --from-csv A/episodes.csv --versus B/episodes.csv    # A against B, paired

(``python -m selfplay.analysis.curves`` and ``python3 benchmarks/bench_strength_curve.py`` take the same flags;
``--from-csv`` and ``--versus`` also read a gzipped ``episodes.csv.gz``, how ``results/`` stores the large ones.)

**What is played.** For every run, round (``--rounds``) and team of the run's scenario (``config["scenario"]``;
the drones' ``red`` / ``blue``, ``mpe2_simple_tag``'s ``adversary`` / ``good``), the team's snapshot of that round
flies its own team (``seats=[team]``) against every anchor, ``--episodes`` games each, through
:func:`selfplay.measure.play_games`, in the run's env config (``config["env_resolved"]``), both teams under
Gaussian action noise ``--noise`` (default: each run's own evaluation noise, ``config["eval_noise_used"]``). Game
k of every snapshot and anchor has the seed ``derive_seed(0, 600, k)``, ``k = 0 .. episodes - 1`` (:data:`SEED_RULE`;
a purpose that no training, evaluation, live rating, tournament or head to head draws): common random numbers.
The anchors (``--against``) are scripted teams that fit the scenario
(:func:`selfplay.teamview.opponents.scripted_names`); a snapshot meets those that fly the other team (a
scenario's own scripted team may fly one team only: :func:`opposes`); the default is the scenario's live-rating panel
(:func:`selfplay.league.rating.make_panel`'s anchors, the scenario's ``anchors``: ``idle intercept pursuit`` for
the drones, ``idle random`` for a scenario that names none). All runs of one output play one scenario. Torch
runs on ``--threads`` threads (default :data:`selfplay.measure.TORCH_THREADS`,
:func:`selfplay.measure.pinned_threads`), in every worker process too.

**Scoring.** A game's outcome is :func:`selfplay.measure.outcome`: 1 for a win, ½ for a tie, 0 for a loss (the
scenario's winner); its margin is the snapshot's summed reward minus the anchor's. A set of games' win share is
the mean outcome, its margin the mean margin (:func:`selfplay.measure.score`).

**Files** in ``--out``:

* ``episodes.csv``: one row a game (:data:`COLUMNS`): ``run`` (the run folder's name), ``mode``,
  ``obstacle_speed`` (empty outside the drones), ``seed`` (the league seed), ``team``, ``round``,
  ``gradient_steps`` (both teams' cumulative gradient steps up to that round, rounds.csv), ``anchor``,
  ``episode`` (k), ``episode_seed``, ``noise``, ``own_reward``, ``anchor_reward``, ``outcome``, ``run_path`` (the
  run folder's full resolved path) and ``scenario``. Files written before the last two existed are read as well:
  their runs are keyed by name and play the drones. Rows are appended as each snapshot finishes.
* ``runs.json``: each run's env config, by run key (the full path; an older file's: the name).
* ``curves.json``: the settings: ``scenario``, ``anchors``, ``episodes``, ``noise`` (as given: ``null`` for each
  run's own), ``rounds`` (every round played into the folder), ``runs`` (by full resolved path: name, mode,
  seed, obstacle speed, the noise it played with), ``seed_rule``, ``torch_threads``, ``columns``.
* ``summary.txt``: the summary below.

**Resume rule.** A rerun into the same ``--out`` resumes only with the same settings: the same scenario,
anchors (as a set), episodes, noise as given and torch threads. More runs and more rounds may be added. A
snapshot is keyed by (run full path, team, round) and counts as done when every (anchor it meets, episode) of
it is in ``episodes.csv``; a snapshot cut short by a killed run is dropped and played again, so a resumed folder holds what
a straight run writes. Refused with a one-line error (exit status 2), before anything is written: other
settings, an ``episodes.csv`` without ``curves.json`` (settings unknown), and two different run folders of the
same name (in one call, or beside a run of that name already in the folder: the ``run`` column would mix them).

**Figures**, per (obstacle speed or scenario, mode, round), over all snapshots of the runs of that cell; every
interval is a 95 % percentile bootstrap whose unit is the run (:func:`selfplay.measure.run_bootstrap`: runs
resampled with replacement, each with all its snapshots, seats and episodes; each call its own generator seeded
0):

* **vs <anchor>**: the win share against each anchor, over the episodes;
* **vs panel**, **panel margin**: each snapshot's win share and mean margin over all its games, averaged;
* **panel rating**: each snapshot's OpenSkill μ (:func:`selfplay.measure.skill.rate_against_fixed`, from the
  prior, its games by anchor then episode) against the anchors held at the live ratings' anchor ratings
  (:func:`selfplay.league.rating.make_panel` of the run's scenario, env config and noise); games against an
  anchor outside that panel are not rated. It is on its own scale: the same anchors' fixed ratings, but another
  number of games per update than rounds.csv's ``<team>_rating``, so the two are not comparable;
* **best anchor (max, biased up)**: per snapshot the highest of the anchors' shares against it (an anchor's
  share is 1 − the snapshot's outcome). A maximum over noisy shares is biased upward: it is no lower bound on
  anything;
* **best anchor, held out** (cross-fitted): per snapshot the anchor with the highest share on the even episodes
  (k = 0, 2, ...; a tie to the first in name order) scored on the odd ones, and the anchor best on the odd ones
  scored on the even ones, the two averaged (each half of the seeds is scored once, so how the odd seeds differ
  from the even ones cancels). Unbiased for the share of the anchors it picks, whose true share is at most the
  best anchor's: in expectation the best anchor's true share lies between the held-out figure and the max.
  Needs two episodes or more;
* **grad steps**: the mean cumulative gradient steps of both teams up to that round;
* **rise** between consecutive listed rounds: the panel win share and rating of round b minus round a, paired by
  snapshot (run, team), with the run bootstrap; the verdict reads the rating's interval: ``rises`` above zero,
  ``falls`` below, ``open`` otherwise.

Then per (speed or scenario, anchor), over every snapshot after round 1: the share of the outcomes' variance
that the seat and the episode seed explain (the variance of the per-(seat, episode) mean outcomes over the
variance of the outcomes), and how many (seat, episode) pairs nearly every snapshot wins or loses (a mean outcome
above 0.9 or below 0.1).

**--versus B/episodes.csv** (with ``--from-csv A/episodes.csv``): per (speed or scenario, round, anchor), A's win
share minus B's, pairing A's and B's games by (mode, league seed, team, episode); the bootstrap unit is the run
pair, keyed by (mode, league seed): A's run and B's run of one mode and seed come and go together. Also over all
anchors (the panel). A file that holds two runs of one (mode, seed) in a cell cannot be paired and is refused.

Nothing is asserted.
"""

from __future__ import annotations

import argparse
import csv
import functools
import gzip
import json
import math
import os
import sys
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfplay.measure.threads import TORCH_THREADS

__all__ = ["COLUMNS", "CURVE_PURPOSE", "DEFAULT_ROUNDS", "LEGACY_COLUMNS", "SEED_RULE", "CurvesError", "RunFacts",
           "SnapshotFigures", "best_anchor_shares", "build_parser", "check_anchors", "default_anchors",
           "episode_seeds", "load_run", "main", "opposes", "play_curves", "play_snapshot", "read_episodes",
           "seed_dominance", "snapshot_figures", "summarize", "versus"]

CURVE_PURPOSE = 600
"""The seed purpose of these games (the league's are below 10, the other tools' 100-500)."""
SEED_RULE = "derive_seed(0, 600, k), k = 0 .. episodes - 1"
"""How game k's seed is drawn, recorded in ``curves.json``."""
LEGACY_COLUMNS = ("run", "mode", "obstacle_speed", "seed", "team", "round", "gradient_steps", "anchor", "episode",
                  "episode_seed", "noise", "own_reward", "anchor_reward", "outcome")
"""The columns every ``episodes.csv`` has (the files written before ``run_path`` and ``scenario``)."""
COLUMNS = (*LEGACY_COLUMNS, "run_path", "scenario")
"""The columns of a new ``episodes.csv``."""
DEFAULT_ROUNDS = (1, 10, 25, 50, 75, 100)
SETTINGS_FILE = "curves.json"
_MAY_BE_EMPTY = ("gradient_steps", "obstacle_speed")
_CI = "95 %"


class CurvesError(ValueError):
    """A bad request (exit status 2)."""


def _default_scenario() -> str:
    from selfplay.scenarios import DEFAULT_SCENARIO

    return DEFAULT_SCENARIO


def episode_seeds(episodes: int) -> list[int]:
    """The seeds of games 0 .. episodes - 1 of every snapshot and anchor (:data:`SEED_RULE`)."""
    from selfplay.teamview.seeding import derive_seed

    return [derive_seed(0, CURVE_PURPOSE, k) for k in range(episodes)]


# ---------------------------------------------------------------------------------------------- runs
@dataclass(frozen=True)
class RunFacts:
    """What the curves read off a league run folder."""

    path: str
    """The folder's full resolved path (the run's key)."""
    name: str
    scenario: str
    teams: tuple[str, ...]
    mode: str
    seed: int
    obstacle_speed: float | None
    """The drones' obstacle speed; ``None`` in another scenario."""
    noise: float
    """The run's own evaluation noise."""
    env: dict[str, Any]
    """``config["env_resolved"]``."""
    gradient_steps: dict[int, int]
    """Round -> both teams' cumulative gradient steps up to it."""


def load_run(run_dir: str | os.PathLike[str]) -> RunFacts:
    """The facts of a league run folder.

    :raises CurvesError: if it is not one (no readable config.json with ``env_resolved``, no rounds.csv), or its
        scenario is not registered.
    """
    from selfplay import scenarios

    path = Path(run_dir)
    try:
        config = json.loads((path / "config.json").read_text())
        env = config["env_resolved"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CurvesError(f"{str(run_dir)!r} is not a league run directory (no readable config.json with "
                          f"env_resolved: {exc})") from None
    try:
        with open(path / "rounds.csv", newline="") as handle:
            rounds = list(csv.DictReader(handle))
        cumulative, total = {}, 0
        for row in rounds:
            total += int(row["gradient_steps"])
            cumulative[int(row["round"])] = total
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CurvesError(f"{str(run_dir)!r} is not a league run directory (rounds.csv unreadable: {exc})") from None
    name = config.get("scenario") or scenarios.DEFAULT_SCENARIO  # runs written before scenarios are drone runs
    try:
        scenario = scenarios.get(name)
    except ValueError as exc:
        raise CurvesError(f"run {str(run_dir)!r}: {exc}") from None
    drones = scenario.name == scenarios.DEFAULT_SCENARIO
    return RunFacts(path=str(path.resolve()), name=path.resolve().name, scenario=scenario.name,
                    teams=tuple(scenario.teams), mode=str(config["mode"]), seed=int(config["seed"]),
                    obstacle_speed=float(config["obstacle_speed"]) if drones else None,
                    noise=float(config["eval_noise_used"]), env=dict(env), gradient_steps=cumulative)


def _env_config(scenario: str, env: Mapping[str, Any]) -> Any:
    if scenario == _default_scenario():
        from envs.config import UAVConfig

        return UAVConfig.from_dict(dict(env))
    return dict(env)


@functools.lru_cache(maxsize=None)
def _panel(scenario: str, env_json: str, noise: float):
    from selfplay.league.rating import make_panel

    return make_panel(scenario, _env_config(scenario, json.loads(env_json)), noise)


def panel(scenario: str, env: Mapping[str, Any], noise: float):
    """The live ratings' anchor panel of ``scenario`` in ``env`` at ``noise`` (computed once per process)."""
    return _panel(scenario, json.dumps(dict(env), sort_keys=True), float(noise))


def default_anchors(scenario: str, env: Mapping[str, Any], noise: float) -> tuple[str, ...]:
    """The scenario's live-rating anchors (:func:`selfplay.league.rating.make_panel`)."""
    return tuple(panel(scenario, env, noise).anchors)


def check_anchors(anchors: Iterable[str], scenario: str) -> tuple[str, ...]:
    """``anchors`` without repeats, each a scripted team that fits ``scenario``
    (:func:`selfplay.teamview.opponents.scripted_names`).

    :raises CurvesError: for none, an unknown name, or a drone-flying team in another scenario.
    """
    from selfplay import scenarios
    from selfplay.teamview.opponents import scripted_name_error

    out = tuple(dict.fromkeys(anchors))
    if not out:
        raise CurvesError("--against needs at least one anchor")
    teams = scenarios.get(scenario).teams
    for name in out:
        error = scripted_name_error(name, scenario, what="anchor", search=True)
        if error:
            raise CurvesError(error)
        if not any(opposes(name, team, scenario) for team in teams):
            raise CurvesError(f"the anchor {name!r} flies no team of scenario {scenario!r}")
    return out


def opposes(anchor: str, team: str, scenario: str) -> bool:
    """Whether ``anchor`` can meet a snapshot of ``team``: it flies the scenario's other team (a scenario's own
    scripted team may fly one team only, :func:`selfplay.teamview.opponents.flies`)."""
    from selfplay import scenarios
    from selfplay.teamview.opponents import flies

    teams = scenarios.get(scenario).teams
    return flies(anchor, teams[1 - teams.index(team)], scenario)


# ---------------------------------------------------------------------------------------------- playing
def play_snapshot(job: tuple[str, str, int, tuple[str, ...], int, float | None, int]) -> list[dict[str, Any]]:
    """Every game of one snapshot against each of ``anchors``: ``job`` = (run folder, team, round, anchors,
    episodes, noise or ``None`` for the run's own, torch threads); one :data:`COLUMNS` row a game."""
    from selfplay.measure import pinned_threads, play_games
    from selfplay.teamview.opponents import load_snapshot

    run_dir, team, round_index, anchors, episodes, noise, threads = job
    facts = load_run(run_dir)
    noise = facts.noise if noise is None else float(noise)
    seeds = episode_seeds(episodes)
    rows = []
    with pinned_threads(threads):
        player = load_snapshot(facts.path, team, round_index)
        for anchor in anchors:
            games = play_games(player, anchor, seeds, seats=[team], noise=noise, env_config=facts.env,
                               scenario=facts.scenario)
            for game in games:
                rows.append({"run": facts.name, "mode": facts.mode,
                             "obstacle_speed": "" if facts.obstacle_speed is None else facts.obstacle_speed,
                             "seed": facts.seed, "team": team, "round": round_index,
                             "gradient_steps": facts.gradient_steps.get(round_index, ""), "anchor": anchor,
                             "episode": game.episode, "episode_seed": game.seed, "noise": game.noise,
                             "own_reward": game.own_reward, "anchor_reward": game.other_reward,
                             "outcome": game.outcome, "run_path": facts.path, "scenario": facts.scenario})
    return rows


_WORKER_PIN = ExitStack()


def _pin_worker(threads: int) -> None:
    """Pool initializer: the worker runs torch on ``threads`` threads for its whole life."""
    from selfplay.measure import pinned_threads

    _WORKER_PIN.enter_context(pinned_threads(threads))


def _opener(path: Path):
    return gzip.open if Path(path).suffix == ".gz" else open


def _raw_rows(path: Path) -> list[dict[str, str]]:
    """The complete rows of an ``episodes.csv`` as text (a line a killed run left short is dropped)."""
    with _opener(path)(path, "rt", newline="") as handle:
        reader = csv.DictReader(handle)
        missing = [c for c in LEGACY_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise CurvesError(f"{str(path)!r} is not an episodes.csv of strength curves (no {', '.join(missing)} "
                              "column)")
        rows = []
        for row in reader:
            if any(row.get(c) is None for c in reader.fieldnames) or any(
                    row[c] == "" and c not in _MAY_BE_EMPTY for c in LEGACY_COLUMNS):
                continue
            rows.append(row)
    return rows


def _typed(row: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = dict(row)
    out["obstacle_speed"] = float(row["obstacle_speed"]) if row["obstacle_speed"] != "" else None
    for column in ("round", "seed", "episode", "episode_seed"):
        out[column] = int(row[column])
    for column in ("outcome", "noise", "own_reward", "anchor_reward"):
        out[column] = float(row[column])
    out["gradient_steps"] = int(row["gradient_steps"]) if row["gradient_steps"] != "" else 0
    out["run_path"] = row.get("run_path") or ""
    out["scenario"] = row.get("scenario") or _default_scenario()
    out["key"] = out["run_path"] or row["run"]  # the run's key: its full path, or (older files) its name
    return out


def read_episodes(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of an ``episodes.csv``, or of a gzipped one (``episodes.csv.gz``), typed; each with ``key``, the
    run's key (``run_path``, or ``run`` in a file without it). Files without ``run_path`` and ``scenario`` are
    read as drone runs keyed by name.

    :raises CurvesError: for a file without the columns of one.
    """
    return [_typed(row) for row in _raw_rows(Path(path))]


def _read_settings(out: Path) -> dict[str, Any] | None:
    path = out / SETTINGS_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CurvesError(f"{str(path)!r} is unreadable: {exc}") from None


def _check_resume(out: Path, stored: dict[str, Any] | None, settings: dict[str, Any], runs: Sequence[RunFacts]) -> None:
    """Refuse a rerun into ``out`` with other settings (module docstring)."""
    if stored is None:
        if (out / "episodes.csv").exists():
            raise CurvesError(f"--out {str(out)!r} holds an episodes.csv without {SETTINGS_FILE} (its settings are "
                              "unknown, so it cannot be resumed): choose another --out")
        return
    differs = []
    for key in ("scenario", "episodes", "noise", "torch_threads", "seed_rule"):
        if stored.get(key) != settings[key]:
            differs.append(f"{key} {stored.get(key)!r} there, {settings[key]!r} now")
    if sorted(stored.get("anchors") or ()) != sorted(settings["anchors"]):
        differs.append(f"anchors {' '.join(stored.get('anchors') or ())} there, {' '.join(settings['anchors'])} now")
    if differs:
        raise CurvesError(f"--out {str(out)!r} holds curves with other settings ({'; '.join(differs)}): choose "
                          "another --out")
    names = {info.get("name"): path for path, info in (stored.get("runs") or {}).items()}
    for run in runs:
        if run.name in names and names[run.name] != run.path:
            raise CurvesError(f"--out {str(out)!r} holds run {run.name!r} of {names[run.name]!r}; {run.path!r} has "
                              "the same name: choose another --out")


def _write_json(path: Path, value: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def play_curves(run_dirs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *,
                rounds: Sequence[int] = DEFAULT_ROUNDS, anchors: Sequence[str] | None = None, episodes: int = 10,
                noise: float | None = None, workers: int = 2, threads: int = TORCH_THREADS) -> list[str]:
    """Play (or resume) the curves of ``run_dirs`` into ``out`` and write ``summary.txt`` (module docstring);
    returns the summary's lines.

    :raises CurvesError: for bad input or a rerun with other settings, before anything is written.
    """
    from selfplay.measure.threads import check_threads
    from selfplay.teamview.snapshots import snapshot_path

    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise CurvesError(f"--episodes must be an integer >= 1, got {episodes!r}")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise CurvesError(f"--workers must be an integer >= 1, got {workers!r}")
    try:
        threads = check_threads(threads)
    except ValueError as exc:
        raise CurvesError(f"--threads: {exc}") from None
    if noise is not None and not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise CurvesError(f"--noise must be a finite number >= 0, got {noise!r}")
    rounds = sorted({int(r) for r in rounds})
    if not rounds or rounds[0] < 1:
        raise CurvesError(f"--rounds must be rounds >= 1, got {rounds}")
    if not run_dirs:
        raise CurvesError("give RUN directories")
    runs = list({r.path: r for r in (load_run(d) for d in run_dirs)}.values())
    by_name: dict[str, str] = {}
    for run in runs:
        if run.name in by_name:
            raise CurvesError(f"two runs are named {run.name!r} ({by_name[run.name]!r} and {run.path!r}): the run "
                              "column would mix them; give them separate --out folders")
        by_name[run.name] = run.path
        if run.scenario != runs[0].scenario:
            raise CurvesError(f"run {run.path!r} plays {run.scenario!r}, run {runs[0].path!r} plays "
                              f"{runs[0].scenario!r}: one output plays one scenario")
    scenario = runs[0].scenario
    anchors = check_anchors(default_anchors(scenario, runs[0].env, runs[0].noise if noise is None else noise)
                            if anchors is None else anchors, scenario)
    for run in runs:
        for round_index in rounds:
            for team in run.teams:
                if not snapshot_path(run.path, team, round_index).is_file():
                    raise CurvesError(f"run {run.path!r} has no snapshot of {team} at round {round_index} "
                                      f"({snapshot_path(run.path, team, round_index)})")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CurvesError(f"--out {str(out)!r} exists and is not a directory")
    settings = {"scenario": scenario, "anchors": list(anchors), "episodes": episodes,
                "noise": None if noise is None else float(noise), "torch_threads": threads, "seed_rule": SEED_RULE}
    stored = _read_settings(out)
    _check_resume(out, stored, settings, runs)
    path = out / "episodes.csv"
    raw = _raw_rows(path) if path.is_file() and path.stat().st_size > 0 else None
    envs_path = out / "runs.json"
    try:
        envs = json.loads(envs_path.read_text()) if envs_path.exists() else {}
    except (OSError, ValueError) as exc:
        raise CurvesError(f"{str(envs_path)!r} is unreadable: {exc}") from None

    # ------------------------------------------------------------------ from here on, files are written
    out.mkdir(parents=True, exist_ok=True)
    stored_runs = dict((stored or {}).get("runs") or {})
    for run in runs:
        stored_runs[run.path] = {"name": run.name, "mode": run.mode, "seed": run.seed,
                                 "obstacle_speed": run.obstacle_speed,
                                 "noise": run.noise if noise is None else float(noise)}
    anchors = tuple(stored["anchors"]) if stored else anchors  # the folder's order
    record = {**settings, "anchors": list(anchors),
              "rounds": sorted(set((stored or {}).get("rounds") or ()) | set(rounds)), "runs": stored_runs,
              "columns": list(COLUMNS)}
    _write_json(out / SETTINGS_FILE, record)
    for run in runs:
        envs[run.path] = run.env
    _write_json(envs_path, envs)

    against = {team: tuple(a for a in anchors if opposes(a, team, scenario)) for run in runs for team in run.teams}
    expected = {team: {(a, k) for a in against[team] for k in range(episodes)} for team in against}
    if raw is not None:
        have: dict[tuple[str, str, int], set[tuple[str, int]]] = defaultdict(set)
        for row in raw:
            have[(row.get("run_path") or row["run"], row["team"], int(row["round"]))].add(
                (row["anchor"], int(row["episode"])))
        done = {key for key, games in have.items() if games == expected.get(key[1])}
        kept = [row for row in raw if (row.get("run_path") or row["run"], row["team"], int(row["round"])) in done]
        if len(kept) != len(raw) or not _has_header(path):
            tmp = path.with_name(path.name + ".tmp")  # drop the snapshots a killed run left short
            with open(tmp, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=COLUMNS, extrasaction="ignore")
                writer.writeheader()
                writer.writerows(kept)
            os.replace(tmp, path)
    else:
        done = set()
        with open(path, "w", newline="") as handle:
            csv.DictWriter(handle, fieldnames=COLUMNS).writeheader()
    jobs = [(run.path, team, round_index, against[team], episodes, noise, threads)
            for run in runs for round_index in rounds for team in run.teams
            if (run.path, team, round_index) not in done]
    pool = ProcessPoolExecutor(workers, initializer=_pin_worker, initargs=(threads,)) \
        if workers > 1 and len(jobs) > 1 else None
    try:
        with open(path, "a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=COLUMNS)
            for rows in (pool.map(play_snapshot, jobs) if pool else map(play_snapshot, jobs)):
                writer.writerows(rows)
                handle.flush()
    finally:
        if pool is not None:
            pool.shutdown()
    lines = summarize(read_episodes(path), envs)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    return lines


def _has_header(path: Path) -> bool:
    with open(path, newline="") as handle:
        return next(csv.reader(handle), None) == list(COLUMNS)


# ---------------------------------------------------------------------------------------------- figures
@dataclass(frozen=True)
class SnapshotFigures:
    """One snapshot's figures (module docstring)."""

    key: str
    team: str
    round: int
    shares: dict[str, float]
    """Anchor -> the snapshot's win share against it."""
    margins: dict[str, float]
    """Anchor -> its mean margin against it."""
    panel_share: float
    panel_margin: float
    rating: float | None
    """The panel rating's μ; ``None`` when no anchor it played has a live rating."""
    best_max: float
    """The best anchor's share, the maximum over anchors (biased up)."""
    best_held_out: float | None
    """The share on the odd episodes of the anchor best on the even ones; ``None`` with one episode."""


def _games(rows: Sequence[Mapping[str, Any]]):
    """The rows as :class:`selfplay.measure.Game` s of the snapshot's side (the winner read off the outcome)."""
    from selfplay import scenarios
    from selfplay.measure import TIE, Game

    games = []
    for r in rows:
        teams = scenarios.get(r["scenario"]).teams
        other = next((t for t in teams if t != r["team"]), "anchor")
        winner = "tie" if r["outcome"] == TIE else (r["team"] if r["outcome"] == 1.0 else other)
        games.append(Game(seat=r["team"], opponent_seat=other, episode=r["episode"], seed=r["episode_seed"],
                          noise=r["noise"], own_reward=r["own_reward"], other_reward=r["anchor_reward"],
                          winner=winner, steps=0))
    return games


def best_anchor_shares(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float | None]:
    """(best anchor's share, the maximum over anchors; the held-out best anchor's share) of one snapshot's rows
    (module docstring). An anchor's share is 1 − the snapshot's outcome (a tie ½ to both)."""
    by_anchor: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        by_anchor[r["anchor"]].append(r)

    def share(games: Sequence[Mapping[str, Any]]) -> float:
        return float(np.mean([1.0 - g["outcome"] for g in games]))

    best_max = max(share(games) for games in by_anchor.values())
    halves = [{a: [g for g in games if g["episode"] % 2 == parity] for a, games in by_anchor.items()}
              for parity in (0, 1)]
    candidates = [a for a in sorted(by_anchor) if halves[0][a] and halves[1][a]]
    if not candidates:
        return best_max, None
    held_out = []
    for choose, score_on in (halves, halves[::-1]):
        chosen = max(candidates, key=lambda a: share(choose[a]))  # the first in name order among equals
        held_out.append(share(score_on[chosen]))
    return best_max, float(np.mean(held_out))


def snapshot_figures(rows: Sequence[Mapping[str, Any]], envs: Mapping[str, Mapping[str, Any]] | None = None
                     ) -> dict[tuple[str, str, int], SnapshotFigures]:
    """Each snapshot's figures, by (run key, team, round). ``envs``: each run key's env config (``runs.json``),
    for the panel rating (``None``: no rating)."""
    from selfplay.measure import rate_against_fixed, score

    snapshots: dict[tuple[str, str, int], list[Mapping[str, Any]]] = defaultdict(list)
    for row in rows:
        snapshots[(row["key"], row["team"], row["round"])].append(row)
    out = {}
    for key, games in snapshots.items():
        by_anchor: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
        for g in games:
            by_anchor[g["anchor"]].append(g)
        scores = {a: score(_games(gs)) for a, gs in by_anchor.items()}
        whole = score(_games(games))
        rating = None
        if envs is not None:
            env = envs.get(key[0], envs.get(games[0]["run"]))
            if env is None:
                raise CurvesError(f"runs.json has no env config of run {key[0]!r}")
            fixed = panel(games[0]["scenario"], env, games[0]["noise"]).ratings
            rated = [((fixed[g["anchor"]]), g["outcome"])
                     for g in sorted(games, key=lambda g: (g["anchor"], g["episode"])) if g["anchor"] in fixed]
            rating = rate_against_fixed(rated)[0] if rated else None
        best_max, held_out = best_anchor_shares(games)
        out[key] = SnapshotFigures(key[0], key[1], key[2], {a: s.win_share for a, s in scores.items()},
                                   {a: s.margin for a, s in scores.items()}, whole.win_share, whole.margin, rating,
                                   best_max, held_out)
    return out


def _bootstrap(per_run: Mapping[str, Sequence[float]]) -> tuple[float, float, float] | None:
    from selfplay.measure import run_bootstrap

    per_run = {k: v for k, v in per_run.items() if len(v)}
    return run_bootstrap(per_run) if per_run else None


def _share(interval: tuple[float, float, float] | None) -> str:
    if interval is None:
        return "n/a"
    m, lo, hi = interval
    return f"{100 * m:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"


def _rating(interval: tuple[float, float, float] | None) -> str:
    if interval is None:
        return "n/a"
    m, lo, hi = interval
    return f"{m:6.2f} [{lo:6.2f}, {hi:6.2f}]"


def _margin(interval: tuple[float, float, float] | None) -> str:
    if interval is None:
        return "n/a"
    m, lo, hi = interval
    return f"{m:+7.1f} [{lo:+7.1f}, {hi:+7.1f}]"


def _is_drones(scenario: str) -> bool:
    return scenario == _default_scenario()


def _cell_order(cell: tuple) -> tuple:
    scenario, speed, mode, *team = cell
    return (scenario, -math.inf if speed is None else speed, mode, *team)


def _place(scenario: str, speed: float | None, unit: str = " m/s") -> str:
    """How a cell's scenario and speed are named: ``v_max 0.05 m/s`` for the drones, the scenario otherwise."""
    return f"v_max {speed:g}{unit}" if _is_drones(scenario) and speed is not None else scenario


LEGEND = (
    "Each snapshot flies its own team against each anchor on the same episode seeds; a win counts 1, a tie 1/2,",
    "a loss 0. Intervals: 95 % percentile bootstrap whose unit is the run (a run brings all its snapshots and",
    "episodes). vs panel, panel margin: over all of a snapshot's games. panel rating: OpenSkill mu against the",
    "anchors held at the live ratings' anchor ratings, on its own scale (another number of games per update than",
    "rounds.csv's ratings). best anchor (max, biased up): per snapshot the highest anchor's share, a max over noisy",
    "shares. best anchor, held out: the anchor best on the even episodes scored on the odd ones, and the other",
    "way round, averaged.",
    "",
)


def summarize(rows: Sequence[Mapping[str, Any]], envs: Mapping[str, Mapping[str, Any]] | None) -> list[str]:
    """The summary's lines (module docstring); ``envs`` maps each run key to its env config (``runs.json``;
    ``None``: no panel rating)."""
    lines = list(LEGEND)
    figures = snapshot_figures(rows, envs)
    # the drones' teams are alike (either seat, one cell); another scenario's teams are summarized apart
    cells: dict[tuple, list[Mapping[str, Any]]] = defaultdict(list)
    for row in rows:
        team = () if _is_drones(row["scenario"]) else (row["team"],)
        cells[(row["scenario"], row["obstacle_speed"], row["mode"], *team)].append(row)
    for (scenario, speed, mode, *team), cell in sorted(cells.items(), key=lambda item: _cell_order(item[0])):
        anchors = sorted({r["anchor"] for r in cell})
        labels = [*(f"vs {a}" for a in anchors), "vs panel", "panel margin", "panel rating",
                  "best anchor (max, biased up)", "best anchor, held out"]
        widths = [max(22, len(label)) for label in labels]
        widths[labels.index("panel margin")] = max(26, len("panel margin"))
        whose = f", the {team[0]} team" if team else ""
        lines.append(f"{_place(scenario, speed)}, {mode}{whose}: {len({r['key'] for r in cell})} runs, "
                     f"{len({r['episode'] for r in cell})} episodes per snapshot and anchor")
        lines.append("  round  grad steps  " + "  ".join(f"{label:>{w}}" for label, w in zip(labels, widths)))
        rounds = sorted({r["round"] for r in cell})
        at_round: dict[int, dict[tuple[str, str], SnapshotFigures]] = {}
        for round_index in rounds:
            at = [r for r in cell if r["round"] == round_index]
            snaps = {(k[0], k[1]): figures[k] for k in dict.fromkeys((r["key"], r["team"], r["round"]) for r in at)}
            at_round[round_index] = snaps

            def per_run(value) -> dict[str, list[float]]:
                out: dict[str, list[float]] = defaultdict(list)
                for (key, _team), fig in snaps.items():
                    v = value(fig)
                    if v is not None:
                        out[key].append(v)
                return out

            parts = []
            for anchor in anchors:
                outcomes: dict[str, list[float]] = defaultdict(list)
                for r in at:
                    if r["anchor"] == anchor:
                        outcomes[r["key"]].append(r["outcome"])
                parts.append(_share(_bootstrap(outcomes)))
            parts.append(_share(_bootstrap(per_run(lambda f: f.panel_share))))
            parts.append(_margin(_bootstrap(per_run(lambda f: f.panel_margin))))
            parts.append(_rating(_bootstrap(per_run(lambda f: f.rating))))
            parts.append(_share(_bootstrap(per_run(lambda f: f.best_max))))
            parts.append(_share(_bootstrap(per_run(lambda f: f.best_held_out))))
            steps = np.mean([r["gradient_steps"] for r in at])
            lines.append(f"  {round_index:5d}  {steps:10.0f}  " + "  ".join(
                f"{p:>{w}}" for p, w in zip(parts, widths)))
        for a, b in zip(rounds, rounds[1:]):
            share_rise: dict[str, list[float]] = defaultdict(list)
            rating_rise: dict[str, list[float]] = defaultdict(list)
            for (key, team), fig in at_round[b].items():
                before = at_round[a].get((key, team))
                if before is None:
                    continue
                share_rise[key].append(fig.panel_share - before.panel_share)
                if fig.rating is not None and before.rating is not None:
                    rating_rise[key].append(fig.rating - before.rating)
            share, rating = _bootstrap(share_rise), _bootstrap(rating_rise)
            share_text = "n/a" if share is None else \
                f"{100 * share[0]:+5.1f} points [{100 * share[1]:+5.1f}, {100 * share[2]:+5.1f}]"
            if rating is None:
                rating_text, verdict = "n/a", "open"
            else:
                rating_text = f"{rating[0]:+5.2f} [{rating[1]:+5.2f}, {rating[2]:+5.2f}]"
                verdict = "rises" if rating[1] > 0 else ("falls" if rating[2] < 0 else "open")
            lines.append(f"  rise {a:3d} -> {b:3d}: panel share {share_text}, rating {rating_text}: {verdict}")
        lines.append("")
    lines += seed_dominance(rows)
    return lines


def seed_dominance(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """How much of each anchor's outcomes the seat and the episode seed decide (module docstring)."""
    lines = ["How much the seat and the episode seed decide (every snapshot after round 1):"]
    groups: dict[tuple[str, float | None, str], list[Mapping[str, Any]]] = defaultdict(list)
    for row in rows:
        if row["round"] != 1:
            groups[(row["scenario"], row["obstacle_speed"], row["anchor"])].append(row)
    for (scenario, speed, anchor), group in sorted(groups.items(), key=lambda item: _cell_order(item[0])):
        outcomes = np.array([r["outcome"] for r in group])
        by_seed: dict[tuple[str, int], list[float]] = defaultdict(list)
        for r in group:
            by_seed[(r["team"], r["episode"])].append(r["outcome"])
        means = {k: float(np.mean(v)) for k, v in by_seed.items()}
        fitted = np.array([means[(r["team"], r["episode"])] for r in group])
        explained = float(fitted.var() / outcomes.var()) if outcomes.var() > 0 else 1.0
        decided = sum(m > 0.9 or m < 0.1 for m in means.values())
        lines.append(f"  {_place(scenario, speed, '')}, vs {anchor}: win share {100 * outcomes.mean():.1f} %, "
                     f"{100 * explained:.0f} % of the variance explained by (seat, seed); {decided} of {len(means)} "
                     "(seat, seed) pairs decided alike for nearly every snapshot")
    return lines + [""]


def versus(rows_a: Sequence[Mapping[str, Any]], rows_b: Sequence[Mapping[str, Any]]) -> list[str]:
    """A's win share minus B's, paired by (mode, seed, team, episode) within each (speed, round, anchor); the
    bootstrap unit is the run pair (mode, seed) (module docstring).

    :raises CurvesError: when a file holds two runs of one (mode, seed) in a cell (they cannot be paired).
    """
    def pair_key(r: Mapping[str, Any]) -> tuple:
        return (r["scenario"], r["obstacle_speed"], r["round"], r["anchor"], r["mode"], r["seed"], r["team"],
                r["episode"])

    def indexed(rows: Sequence[Mapping[str, Any]], which: str) -> dict[tuple, float]:
        index: dict[tuple, float] = {}
        owner: dict[tuple, str] = {}
        for r in rows:
            key = pair_key(r)
            if key in index and owner[key] != r["key"]:
                raise CurvesError(f"{which} holds two runs of mode {r['mode']} and seed {r['seed']} at "
                                  f"{_place(r['scenario'], r['obstacle_speed'])} ({owner[key]!r} and {r['key']!r}): "
                                  "they cannot be paired")
            index[key], owner[key] = r["outcome"], r["key"]
        return index

    index_b = indexed(rows_b, "B")
    indexed(rows_a, "A")
    cells: dict[tuple, dict[tuple[str, int], list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows_a:
        key = pair_key(r)
        if key in index_b:
            cells[(r["scenario"], r["obstacle_speed"], r["round"], r["anchor"])][(r["mode"], r["seed"])].append(
                r["outcome"] - index_b[key])
    lines = [f"A minus B, win share in points, paired by mode, seed, team and episode ({_CI} run bootstrap, one unit "
             "per run pair: A's and B's run of one mode and seed):"]
    panel_cells: dict[tuple, dict[tuple[str, int], list[float]]] = defaultdict(lambda: defaultdict(list))

    def order(item):
        (scenario, speed, *rest), _ = item
        return (scenario, -math.inf if speed is None else speed, *rest)

    for (scenario, speed, round_index, anchor), per_pair in sorted(cells.items(), key=order):
        m, lo, hi = _bootstrap({f"{mode}|{seed}": v for (mode, seed), v in per_pair.items()})
        lines.append(f"  {_place(scenario, speed, '')}, round {round_index:3d}, vs {anchor:<9}: {100 * m:+5.1f} "
                     f"[{100 * lo:+5.1f}, {100 * hi:+5.1f}] ({len(per_pair)} run pairs)")
        for pair, values in per_pair.items():
            panel_cells[(scenario, speed, round_index)][pair].extend(values)
    for (scenario, speed, round_index), per_pair in sorted(panel_cells.items(), key=order):
        m, lo, hi = _bootstrap({f"{mode}|{seed}": v for (mode, seed), v in per_pair.items()})
        lines.append(f"  {_place(scenario, speed, '')}, round {round_index:3d}, vs the panel: {100 * m:+5.1f} "
                     f"[{100 * lo:+5.1f}, {100 * hi:+5.1f}] ({len(per_pair)} run pairs)")
    return lines if len(lines) > 1 else ["no episodes in common"]


# ---------------------------------------------------------------------------------------------- CLI
def build_parser(prog: str = "python -m selfplay.analysis.curves") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Strength curves: every run's snapshots of several rounds against scripted anchors, with "
                    "intervals over runs; --from-csv reprints a summary, --versus sets two side by side.")
    parser.add_argument("runs", nargs="*", metavar="RUN", help="league run directories (one scenario)")
    parser.add_argument("--out", help="folder of episodes.csv, runs.json, curves.json and summary.txt")
    parser.add_argument("--rounds", type=int, nargs="+", default=None,
                        help=f"rounds to play (default {' '.join(map(str, DEFAULT_ROUNDS))}); with --from-csv, the "
                             "rounds to summarize (default all)")
    parser.add_argument("--against", nargs="+", default=None,
                        help="the anchors: scripted teams that fit the scenario (default: the scenario's "
                             "live-rating panel, idle intercept pursuit for the drones)")
    parser.add_argument("--episodes", type=int, default=10, help="games per snapshot and anchor (default 10)")
    parser.add_argument("--noise", type=float, default=None, help="evaluation noise (default: each run's)")
    parser.add_argument("--workers", type=int, default=2, help="processes playing snapshots in parallel (default 2)")
    parser.add_argument("--threads", type=int, default=TORCH_THREADS,
                        help=f"torch threads of every process (default {TORCH_THREADS})")
    parser.add_argument("--from-csv", help="reprint the summary of an episodes.csv(.gz) (runs.json beside it)")
    parser.add_argument("--versus", help="with --from-csv: another episodes.csv(.gz) to set it against, paired")

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message}\n")

    parser.error = error  # type: ignore[method-assign]  (one line, exit status 2)
    return parser


def _from_csv(path: Path, rounds: Sequence[int] | None) -> list[str]:
    envs_path = path.parent / "runs.json"
    try:
        envs = json.loads(envs_path.read_text())
    except (OSError, ValueError) as exc:
        raise CurvesError(f"--from-csv needs the runs.json beside {str(path)!r}: {exc}") from None
    rows = [r for r in _read(path) if rounds is None or r["round"] in rounds]
    if not rows:
        raise CurvesError(f"{str(path)!r} has no episodes" + ("" if rounds is None else " of those rounds"))
    return summarize(rows, envs)


def _read(path: Path) -> list[dict[str, Any]]:
    try:
        return read_episodes(path)
    except OSError as exc:
        raise CurvesError(f"cannot read {str(path)!r}: {exc}") from None


def main(argv: Sequence[str] | None = None, *, prog: str | None = None) -> int:
    """Run the command line (module docstring); ``prog`` names the program in its help and errors."""
    parser = build_parser() if prog is None else build_parser(prog)
    args = parser.parse_args(argv)
    try:
        if args.versus and not args.from_csv:
            raise CurvesError("--versus needs --from-csv")
        if args.from_csv:
            if args.runs:
                raise CurvesError("--from-csv reads a file: give no RUN directories with it")
            if args.versus:
                lines = versus(_read(Path(args.from_csv)), _read(Path(args.versus)))
            else:
                lines = _from_csv(Path(args.from_csv), args.rounds)
        else:
            if not args.runs or not args.out:
                raise CurvesError("give RUN directories and --out (or --from-csv)")
            lines = play_curves(args.runs, args.out, rounds=DEFAULT_ROUNDS if args.rounds is None else args.rounds,
                                anchors=args.against, episodes=args.episodes, noise=args.noise,
                                workers=args.workers, threads=args.threads)
    except CurvesError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
