"""Cross-play ratings: a tournament between league snapshots and the scripted yardstick teams.

Usage::

    python -m selfplay.analysis.ratings RUN [RUN ...] [--rounds 1 10 25 50 75 100] [--scripted idle random
        pursuit evade] [--episodes 2] [--noise 0.1] [--seed 0] [--workers 1] [--out DIR]

Players: the snapshots ``RUN/snapshots/<team>/round_XXX.safetensors`` of the chosen rounds of both teams of each
run (default: ten rounds spread evenly from 1 to the run's last completed round), named
``RUN_NAME/team/rXXX`` (``RUN_NAME`` = the run directory's name), plus the scripted teams of
:data:`selfplay.teamview.opponents.SCRIPTED_TEAMS` named by themselves (default: all that fit the scenario).

Scenarios: any registered scenario (:mod:`selfplay.scenarios`); all runs of one tournament play the same
one (``config["scenario"]``; runs written before scenarios existed are UAV runs). The UAV confrontation
(``uav_confrontation_v0``, teams ``red`` / ``blue``): every pair of players meets with each player on each
side (observations and actions are egocentric, so any policy flies either team); the scripted teams are
``idle``, ``random``, ``pursuit``, ``evade`` and ``intercept``. Another scenario (e.g. ``mpe2_simple_tag``,
teams ``adversary`` / ``good``, which may differ in size): a snapshot plays only the team it was trained as, a
scripted team the sides it flies; a match is every (first-team player, second-team player) pair of different
players; the scripted teams are ``idle`` (the zero action: the centre of each agent's action space),
``random`` and the scenario's own (:func:`selfplay.teamview.opponents.scripted_names`: predator-prey's
``chaser`` and ``fleer``, physical deception's ``guesser`` and ``splitter``, each flying one team); the
drone-flying teams are refused there.

Matches: ``--episodes`` evaluation episodes per pairing and side, played by
:func:`selfplay.teamview.match.play_match` with both teams under Gaussian action noise ``--noise`` (the
league's evaluation noise, docs/environment.md#training-protocol). Episode k of every pairing has the seed ``derive_seed(--seed, 200, k)``,
so all pairings meet the same initial states and hit rolls (common random numbers). The env config is the
runs' ``config["env_resolved"]``; every run of one tournament must share it. The games are played and scored by
the measurement core (:mod:`selfplay.measure`): the scenario's winner (the higher team cumulative reward) wins an
episode; equal rewards are a tie, worth ½ to each player.

Ratings: OpenSkill's Plackett–Luce model (``openskill.models.PlackettLuce``, defaults μ = 25,
σ = 25 / 3), each episode a two-player game (a tie ranks both equal). The ratings are recomputed from the
full match list, the episodes taken in a canonical order (by a SHA-1 of ``red|blue|episode``, which mixes
the pairings and does not depend on the order the matches were played in), so a resumed tournament
gives exactly the ratings of one played straight through. The conservative rating is μ − 3σ
(OpenSkill's ``ordinal``).

Written to ``--out`` (default ``RUN/ratings`` for one run; required for several):

* ``tournament.json``: scenario, its env config, noise, seed, players, the torch threads the games ran on (a rerun
  with other settings is refused);
* ``matches.csv``: every episode (red, blue, episode, seed, noise, both rewards, winner, kills, steps),
  appended as played: a rerun resumes and never plays an episode twice. Another scenario's columns: its two
  team names (the players), episode, seed, noise, ``<team>_reward`` of both, winner, its fact columns (e.g.
  ``touches``), steps;
* ``ratings.csv``: player, run, team (the team the snapshot was trained as, or ``scripted``), round, mu, sigma,
  conservative, games, wins, ties;
* ``winrate.csv``: the win-share matrix (row player's mean outcome against the column player, both sides, a
  win 1, a tie ½; empty on the diagonal);
* ``rating_vs_round_<run>.png``: μ ± σ against round for the run's snapshots of both teams, the scripted
  teams as horizontal bands (μ ± σ);
* ``winrate_heatmap.png``.

Bad input (a folder that is not a league run, runs of different scenarios or env configs, an unknown scenario,
a round without a snapshot, an unknown scripted team or one that does not fit the scenario, a mismatched
rerun) is a one-line error with exit status 2, before any match is played.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfplay.scenarios import DEFAULT_SCENARIO
from selfplay.teamview.snapshots import snapshot_path

__all__ = ["RatingsError", "Player", "run_players", "scripted_players", "default_rounds", "episode_seeds",
           "compute_ratings", "win_rates", "run_tournament", "main"]

RATINGS_PURPOSE = 200
"""Purpose index of :func:`selfplay.league.derive_seed` for tournament episodes."""
DEFAULT_ROUND_COUNT = 10
MATCH_FIELDS = ("red", "blue", "episode", "seed", "noise", "red_reward", "blue_reward", "winner", "red_kills",
                "blue_kills", "steps")
"""The columns of a UAV tournament's matches.csv (:func:`match_fields` gives any scenario's)."""
UAV_TEAMS = ("red", "blue")
UAV_MATCH_FACTS = ("red_kills", "blue_kills")
GENERIC_SCRIPTED = ("idle", "random")
"""The scripted teams that play any scenario (``pursuit`` and ``evade`` fly drones)."""
RATING_FIELDS = ("player", "run", "team", "round", "mu", "sigma", "conservative", "games", "wins", "ties")


class RatingsError(ValueError):
    """A bad tournament request (exit status 2)."""


@dataclass(frozen=True)
class Player:
    """A tournament player: a snapshot of one team of one run at one round, or a scripted team."""

    name: str
    """Unique id: ``RUN_NAME/team/rXXX`` or the scripted team's name."""
    spec: str
    """What :func:`selfplay.teamview.match.play_match` takes: the snapshot path or the scripted name."""
    run: str = ""
    """The run directory's name ("" for a scripted team)."""
    team: str = "scripted"
    """The team the snapshot was trained as (``red`` / ``blue`` for the UAVs) or ``scripted``."""
    round: int | None = None

    def plays(self, team: str, scenario: str = DEFAULT_SCENARIO) -> bool:
        """Whether the player can play ``team``: a scripted team the sides it flies (``idle`` and ``random``
        either; a scenario's own the teams it was registered for), a UAV snapshot either side (the drones'
        observations and actions are egocentric), another scenario's snapshot only its own team."""
        if self.team == "scripted":
            from selfplay.teamview.opponents import flies

            return flies(self.spec, team, scenario)
        return scenario == DEFAULT_SCENARIO or self.team == team


def match_fields(teams: Sequence[str], facts: Sequence[str]) -> tuple[str, ...]:
    """The columns of a tournament's matches.csv: the two players (each under its team's name), episode, seed,
    noise, both rewards, winner, the scenario's facts, steps (:data:`MATCH_FIELDS` for the UAVs)."""
    first, second = teams
    return (first, second, "episode", "seed", "noise", f"{first}_reward", f"{second}_reward", "winner", *facts,
            "steps")


def scenario_facts(scenario: str) -> tuple[str, ...]:
    """The per-episode facts matches.csv records: kills for the UAVs, the scenario's fact columns otherwise."""
    from selfplay import scenarios

    return UAV_MATCH_FACTS if scenario == DEFAULT_SCENARIO else scenarios.get(scenario).fact_columns


def _scenario_of(name: str):
    from selfplay import scenarios

    try:
        return scenarios.get(name)
    except ValueError as exc:
        raise RatingsError(str(exc)) from None


# ---------------------------------------------------------------------------------------------- players
def _completed_rounds(run_dir: Path) -> int:
    from selfplay.league.metrics import read_rounds

    try:
        return len(read_rounds(run_dir / "rounds.csv"))
    except (OSError, ValueError, KeyError) as exc:
        raise RatingsError(f"{str(run_dir)!r}: rounds.csv is unreadable: {exc}") from exc


def default_rounds(last_round: int, count: int = DEFAULT_ROUND_COUNT) -> list[int]:
    """About ``count`` rounds spread evenly from 1 to ``last_round``, both included."""
    if last_round < 1:
        raise RatingsError("the run has no completed round")
    return sorted({int(round(r)) for r in np.linspace(1, last_round, min(count, last_round))})


def load_run(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``config.json`` of a league run directory.

    :raises RatingsError: if the folder is not a league run (no config.json with ``env_resolved``, no
        rounds.csv, no snapshots folder).
    """
    from selfplay.analysis.replay import ReplayError, load_run_env

    path = Path(run_dir)
    if not path.is_dir():
        raise RatingsError(f"{str(path)!r} is not a directory")
    try:
        _, config = load_run_env(path)
    except ReplayError as exc:
        raise RatingsError(f"{str(path)!r} is not a league run: {exc}") from exc
    if not (path / "rounds.csv").is_file() or not (path / "snapshots").is_dir():
        raise RatingsError(f"{str(path)!r} is not a league run: it has no rounds.csv or snapshots/")
    config.setdefault("scenario", DEFAULT_SCENARIO)  # runs written before scenarios existed are UAV runs
    _scenario_of(config["scenario"])
    return config


def run_players(run_dir: str | os.PathLike[str], rounds: Sequence[int] | None = None) -> list[Player]:
    """The snapshot players of one run: both teams at each of ``rounds`` (default :func:`default_rounds`).

    :raises RatingsError: for a folder that is not a run or a chosen round without a snapshot.
    """
    path = Path(run_dir)
    config = load_run(path)
    teams = _scenario_of(config["scenario"]).teams
    chosen = default_rounds(_completed_rounds(path)) if rounds is None else sorted({int(r) for r in rounds})
    players = []
    for r in chosen:
        for team in teams:
            snapshot = snapshot_path(path, team, r)
            if not snapshot.is_file():
                raise RatingsError(f"run {str(path)!r} has no snapshot of round {r} ({snapshot})")
            players.append(Player(f"{path.name}/{team}/r{r:03d}", str(snapshot), path.name, team, r))
    return players


def scripted_players(names: Iterable[str], scenario: str = DEFAULT_SCENARIO) -> list[Player]:
    """Scripted yardstick players by name (:func:`selfplay.teamview.opponents.scripted_names`).

    :raises RatingsError: for a name that is not one of the scenario's scripted teams (``pursuit``, ``evade``
        and ``intercept`` fly drones: the UAVs only), listing them.
    """
    from selfplay.teamview.opponents import scripted_name_error

    out = []
    for name in dict.fromkeys(names):
        error = scripted_name_error(name, scenario, search=True)
        if error:
            raise RatingsError(error)
        out.append(Player(name, name))
    return out


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The seeds of episodes 0 .. episodes - 1 of every pairing."""
    from selfplay.league import derive_seed

    return [derive_seed(int(seed), RATINGS_PURPOSE, k) for k in range(episodes)]


# ---------------------------------------------------------------------------------------------- matches
_POLICY_CACHE: dict[str, Any] = {}


def _policy(spec: str, config) -> Any:
    """A snapshot loaded once per process; scripted names pass through (play_match resolves and seeds them)."""
    from selfplay.teamview.opponents import FrozenPolicy, is_scripted_name

    if is_scripted_name(spec):
        return spec
    if spec not in _POLICY_CACHE:
        _POLICY_CACHE[spec] = FrozenPolicy.load(spec)
    return _POLICY_CACHE[spec]


def _play_pairing(red: Player, blue: Player, env: Mapping[str, Any], episodes: Sequence[tuple[int, int]],
                  noise: float, scenario: str = DEFAULT_SCENARIO) -> list[dict[str, Any]]:
    """Play the given (episode, seed) pairs of one pairing (``red`` plays the scenario's first team, ``blue``
    its second); one matches.csv row each."""
    from envs.config import UAVConfig
    from selfplay.measure import pinned_threads, play_games

    with pinned_threads():  # the same float rounding in every worker and in-process
        uav = scenario == DEFAULT_SCENARIO
        first, second = UAV_TEAMS if uav else _scenario_of(scenario).teams
        facts = scenario_facts(scenario)
        config = UAVConfig.from_dict(dict(env)) if uav else dict(env)
        games = play_games(_policy(red.spec, config), _policy(blue.spec, config), [seed for _, seed in episodes],
                           episodes=[episode for episode, _ in episodes], seats=[first], noise=noise,
                           env_config=config, scenario=scenario)
        return [{first: red.name, second: blue.name, "episode": game.episode, "seed": game.seed, "noise": noise,
                 f"{first}_reward": game.own_reward, f"{second}_reward": game.other_reward, "winner": game.winner,
                 **{k: game.facts[k] for k in facts}, "steps": game.steps} for game in games]


def _number(text: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        return float(text)


def read_matches(path: Path, teams: Sequence[str] = UAV_TEAMS,
                 facts: Sequence[str] = UAV_MATCH_FACTS) -> list[dict[str, Any]]:
    """The rows of a matches.csv of a tournament between ``teams`` (a last line cut short by a killed run is
    dropped)."""
    if not path.is_file():
        return []
    fields = match_fields(teams, facts)
    first, second = teams
    rows = []
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            if any(row.get(k) in (None, "") for k in fields):
                continue
            rows.append({first: row[first], second: row[second], "episode": int(row["episode"]),
                         "seed": int(row["seed"]), "noise": float(row["noise"]),
                         f"{first}_reward": float(row[f"{first}_reward"]),
                         f"{second}_reward": float(row[f"{second}_reward"]), "winner": row["winner"],
                         **{k: _number(row[k]) for k in facts}, "steps": int(row["steps"])})
    return rows


def _csv_cell(value: Any) -> Any:
    return repr(value) if isinstance(value, float) else value


class _MatchLog:
    """matches.csv opened for appending; each row flushed as it is written."""

    def __init__(self, path: Path, rows: list[dict[str, Any]], fields: Sequence[str] = MATCH_FIELDS):
        self.fields = tuple(fields)
        if path.is_file():  # rewrite the valid rows: drops a line a killed run left half written
            tmp = path.with_suffix(".csv.tmp")
            with open(tmp, "w", newline="") as handle:
                writer = csv.DictWriter(handle, fieldnames=self.fields)
                writer.writeheader()
                writer.writerows({k: _csv_cell(r[k]) for k in self.fields} for r in rows)
            os.replace(tmp, path)
            self.handle = open(path, "a", newline="")
            self.writer = csv.DictWriter(self.handle, fieldnames=self.fields)
        else:
            self.handle = open(path, "w", newline="")
            self.writer = csv.DictWriter(self.handle, fieldnames=self.fields)
            self.writer.writeheader()
            self.handle.flush()

    def add(self, row: dict[str, Any]) -> None:
        self.writer.writerow({k: _csv_cell(row[k]) for k in self.fields})
        self.handle.flush()

    def close(self) -> None:
        self.handle.close()


# ---------------------------------------------------------------------------------------------- ratings
def _canonical_key(row: Mapping[str, Any], teams: Sequence[str] = UAV_TEAMS) -> str:
    return hashlib.sha1(f"{row[teams[0]]}|{row[teams[1]]}|{row['episode']}".encode()).hexdigest()


def compute_ratings(players: Sequence[Player], matches: Sequence[Mapping[str, Any]],
                    teams: Sequence[str] = UAV_TEAMS) -> list[dict[str, Any]]:
    """OpenSkill Plackett–Luce ratings of ``players`` from ``matches`` (module docstring), one row per player
    in ``players``' order; matches of players not listed are ignored. ``teams``: the scenario's teams, the
    keys of a match row's two players."""
    from selfplay.measure import outcome
    from selfplay.measure.skill import model, update_pair

    first, second = teams
    rating_model = model()
    ratings = {p.name: rating_model.rating(name=p.name) for p in players}
    counts = {p.name: {"games": 0, "wins": 0, "ties": 0} for p in players}
    for row in sorted(matches, key=lambda m: _canonical_key(m, teams)):
        red, blue = row[first], row[second]
        if red not in ratings or blue not in ratings:
            continue
        ratings[red], ratings[blue] = update_pair(rating_model, ratings[red], ratings[blue],
                                                  outcome(row["winner"], first))
        for name, side in ((red, first), (blue, second)):
            counts[name]["games"] += 1
            counts[name]["wins"] += row["winner"] == side
            counts[name]["ties"] += row["winner"] == "tie"
    out = []
    for p in players:
        rating = ratings[p.name]
        out.append({"player": p.name, "run": p.run, "team": p.team, "round": "" if p.round is None else p.round,
                    "mu": float(rating.mu), "sigma": float(rating.sigma),
                    "conservative": float(rating.mu - 3.0 * rating.sigma), **counts[p.name]})
    return out


def win_rates(players: Sequence[Player], matches: Sequence[Mapping[str, Any]],
              teams: Sequence[str] = UAV_TEAMS) -> np.ndarray:
    """``(P, P)`` matrix: row player's win share against the column player (both sides; a win 1, a tie ½, a loss
    0: :func:`selfplay.measure.outcome`); NaN where they did not meet."""
    from selfplay.measure import outcome

    first, second = teams
    index = {p.name: i for i, p in enumerate(players)}
    wins = np.zeros((len(players), len(players)))
    games = np.zeros_like(wins)
    for row in matches:
        if row[first] not in index or row[second] not in index:
            continue
        r, b = index[row[first]], index[row[second]]
        games[r, b] += 1
        games[b, r] += 1
        wins[r, b] += outcome(row["winner"], first)
        wins[b, r] += outcome(row["winner"], second)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(games > 0, wins / np.maximum(games, 1), np.nan)


# ---------------------------------------------------------------------------------------------- outputs
def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    os.replace(tmp, path)


def _plot_rating_vs_round(path: Path, run: str, ratings: Sequence[Mapping[str, Any]],
                          teams: Sequence[str] = UAV_TEAMS) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    colors = ("tab:green", "tab:purple", "tab:brown", "tab:gray", "tab:olive", "tab:cyan", "tab:pink", "tab:orange")
    for i, row in enumerate(r for r in ratings if r["team"] == "scripted"):
        color = colors[i % len(colors)]
        ax.axhspan(row["mu"] - row["sigma"], row["mu"] + row["sigma"], color=color, alpha=0.15)
        ax.axhline(row["mu"], color=color, lw=1, ls="--", label=f"{row['player']} (scripted)")
    for team, color in zip(teams, ("tab:red", "tab:blue")):
        own = sorted((r for r in ratings if r["run"] == run and r["team"] == team), key=lambda r: r["round"])
        if own:
            ax.errorbar([r["round"] for r in own], [r["mu"] for r in own], yerr=[r["sigma"] for r in own],
                        color=color, marker="o", capsize=3, label=f"{team} snapshots")
    ax.set_xlabel("round")
    ax.set_ylabel("rating μ ± σ (OpenSkill Plackett–Luce)")
    ax.set_title(f"{run}: rating against round")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_heatmap(path: Path, players: Sequence[Player], rates: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    size = max(5.0, 0.3 * len(players) + 2.0)
    fig, ax = plt.subplots(figsize=(size + 1.0, size))
    image = ax.imshow(np.ma.masked_invalid(rates), vmin=0.0, vmax=1.0, cmap="RdBu_r")
    ax.set_xticks(range(len(players)), [p.name for p in players], rotation=90, fontsize=6)
    ax.set_yticks(range(len(players)), [p.name for p in players], fontsize=6)
    ax.set_xlabel("opponent")
    ax.set_ylabel("player")
    fig.colorbar(image, ax=ax, label="win rate of the row player")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(out: Path, players: Sequence[Player], matches: Sequence[Mapping[str, Any]],
                  plots: bool = True, teams: Sequence[str] = UAV_TEAMS) -> list[dict[str, Any]]:
    """ratings.csv, winrate.csv and (with ``plots``) the PNGs; returns the rating rows."""
    ratings = compute_ratings(players, matches, teams)
    _write_csv(out / "ratings.csv", RATING_FIELDS, ([_csv_cell(r[k]) for k in RATING_FIELDS] for r in ratings))
    rates = win_rates(players, matches, teams)
    _write_csv(out / "winrate.csv", ["player", *[p.name for p in players]],
               ([p.name, *["" if math.isnan(v) else repr(float(v)) for v in rates[i]]]
                for i, p in enumerate(players)))
    if plots:
        for run in dict.fromkeys(p.run for p in players if p.run):
            _plot_rating_vs_round(out / f"rating_vs_round_{run}.png", run, ratings, teams)
        _plot_heatmap(out / "winrate_heatmap.png", players, rates)
    return ratings


# ---------------------------------------------------------------------------------------------- tournament
def _check_settings(out: Path, settings: dict[str, Any]) -> None:
    path = out / "tournament.json"
    if path.is_file():
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise RatingsError(f"{str(path)!r} is unreadable: {exc}") from exc
        stored.setdefault("scenario", DEFAULT_SCENARIO)  # written before tournaments of other scenarios
        differs = sorted(k for k in ("scenario", "env_resolved", "noise", "seed") if stored.get(k) != settings[k])
        if differs:
            raise RatingsError(f"--out {str(out)!r} holds a tournament with other settings ({', '.join(differs)}); "
                               "choose another --out")


def run_tournament(run_dirs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str],
                   rounds: Sequence[int] | None = None, scripted: Sequence[str] | None = None,
                   episodes: int = 2, noise: float = 0.1, seed: int = 0, workers: int = 1,
                   plots: bool = True, scenario: str | None = None) -> dict[str, Any]:
    """Play (or resume) a tournament into ``out`` and write its outputs (module docstring).

    :param scripted: the scripted players; ``None`` = every one of the scenario's
        (:func:`selfplay.teamview.opponents.scripted_names`).
    :param scenario: the scenario of a tournament without runs (default: the runs', else the UAVs'); given
        with runs, it must be theirs.
    :returns: ``{"players", "ratings", "matches", "played", "scenario", "teams"}`` (``played``: episodes played
        by this call).
    :raises RatingsError: for bad input, before any match is played.
    """
    from selfplay.teamview.opponents import scripted_names

    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise RatingsError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise RatingsError(f"workers must be an integer >= 1, got {workers!r}")
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise RatingsError(f"noise must be a finite number >= 0, got {noise!r}")
    if rounds is not None and any(int(r) < 1 for r in rounds):
        raise RatingsError(f"rounds must be >= 1, got {list(rounds)}")
    configs = [load_run(run_dir) for run_dir in run_dirs]
    for run_dir, config in zip(run_dirs, configs):
        if config["scenario"] != configs[0]["scenario"]:
            raise RatingsError(f"run {str(run_dir)!r} plays scenario {config['scenario']!r}, run "
                               f"{str(run_dirs[0])!r} plays {configs[0]['scenario']!r}: a tournament plays one "
                               "scenario")
    if scenario is not None:
        _scenario_of(scenario)
        if configs and scenario != configs[0]["scenario"]:
            raise RatingsError(f"scenario {scenario!r} is not the runs' ({configs[0]['scenario']!r})")
    name = configs[0]["scenario"] if configs else (scenario or DEFAULT_SCENARIO)
    uav = name == DEFAULT_SCENARIO
    teams = UAV_TEAMS if uav else _scenario_of(name).teams
    facts = scenario_facts(name)
    fields = match_fields(teams, facts)
    if len(set(fields)) != len(fields):
        raise RatingsError(f"scenario {name!r}: its team or fact names {teams + tuple(facts)} clash with the "
                           "columns of matches.csv")
    players = scripted_players(scripted_names(name) if scripted is None else scripted, name)
    env = None
    names = set()
    for run_dir, config in zip(run_dirs, configs):
        if env is None:
            env = config["env_resolved"]
        elif config["env_resolved"] != env:
            raise RatingsError(f"run {str(run_dir)!r} has another scenario than {str(run_dirs[0])!r}: a tournament "
                               "plays one scenario (rate each obstacle speed apart)")
        if Path(run_dir).name in names:
            raise RatingsError(f"two runs are named {Path(run_dir).name!r}: player names would clash")
        names.add(Path(run_dir).name)
        players.extend(run_players(run_dir, rounds))
    if env is None:
        from envs.config import UAVConfig

        env = UAVConfig().to_dict() if uav else {}
    if len(players) < 2:
        raise RatingsError("a tournament needs at least two players")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RatingsError(f"--out {str(out)!r} exists and is not a directory")
    settings = {"scenario": name, "env_resolved": env, "noise": float(noise), "seed": int(seed)}
    _check_settings(out, settings)
    out.mkdir(parents=True, exist_ok=True)
    from selfplay.measure import TORCH_THREADS

    record = {**settings, "episodes": episodes, "runs": [str(r) for r in run_dirs], "torch_threads": TORCH_THREADS,
              "players": [p.name for p in players]}
    (out / "tournament.json").write_text(json.dumps(record, indent=2))

    matches = read_matches(out / "matches.csv", teams, facts)
    done = {(m[teams[0]], m[teams[1]], m["episode"]) for m in matches}
    seeds = episode_seeds(seed, episodes)
    tasks = []
    for i, first in enumerate(players):
        for second in players[i + 1:]:
            for red, blue in ((first, second), (second, first)):
                if not (red.plays(teams[0], name) and blue.plays(teams[1], name)):
                    continue  # another scenario's snapshot plays its own team only
                todo = [(k, s) for k, s in enumerate(seeds) if (red.name, blue.name, k) not in done]
                if todo:
                    tasks.append((red, blue, todo))
    log = _MatchLog(out / "matches.csv", matches, fields)
    played = 0
    try:
        if workers == 1:
            for red, blue, todo in tasks:
                for row in _play_pairing(red, blue, env, todo, float(noise), name):
                    log.add(row)
                    matches.append(row)
                    played += 1
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = [pool.submit(_play_pairing, red, blue, env, todo, float(noise), name)
                           for red, blue, todo in tasks]
                for future in as_completed(futures):
                    for row in future.result():
                        log.add(row)
                        matches.append(row)
                        played += 1
    finally:
        log.close()
    ratings = write_outputs(out, players, matches, plots=plots, teams=teams)
    return {"players": players, "ratings": ratings, "matches": matches, "played": played, "scenario": name,
            "teams": teams}


# ---------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    from selfplay.teamview.opponents import SCRIPTED_TEAMS

    parser = argparse.ArgumentParser(
        prog="python -m selfplay.analysis.ratings",
        description="Cross-play tournament of league snapshots and scripted teams, rated with OpenSkill.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="RUN", help="league run directories (one scenario)")
    parser.add_argument("--rounds", type=int, nargs="+", default=None,
                        help="rounds whose snapshots play (default: ten spread from 1 to each run's last)")
    parser.add_argument("--scripted", nargs="*", default=None,
                        help=f"scripted teams that play (default: every one of the scenario's: "
                             f"{' '.join(SCRIPTED_TEAMS)} for the UAVs, {' '.join(GENERIC_SCRIPTED)} and the "
                             "scenario's own elsewhere)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per pairing and side")
    parser.add_argument("--noise", type=float, default=0.1, help="std of both teams' evaluation action noise")
    parser.add_argument("--seed", type=int, default=0, help="seed the episode seeds derive from")
    parser.add_argument("--workers", type=int, default=1, help="processes playing matches in parallel")
    parser.add_argument("--out", default=None, help="output folder (default RUN/ratings; required for several runs)")
    parser.add_argument("--scenario", default=None,
                        help="the runs' scenario, checked against their config.json (default: the runs')")
    parser.add_argument("--no-plots", action="store_true", help="write the CSVs only")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.out is None and len(args.runs) > 1:
        parser.exit(2, f"{parser.prog}: error: --out is required with several runs\n")
    out = Path(args.out) if args.out else Path(args.runs[0]) / "ratings"
    try:
        result = run_tournament(args.runs, out, rounds=args.rounds, scripted=args.scripted,
                                episodes=args.episodes, noise=args.noise, seed=args.seed, workers=args.workers,
                                plots=not args.no_plots, scenario=args.scenario)
    except RatingsError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    best = max(result["ratings"], key=lambda r: r["conservative"])
    print(f"{len(result['players'])} players, {len(result['matches'])} episodes ({result['played']} played now) "
          f"in {out}; top: {best['player']} (mu {best['mu']:.2f}, sigma {best['sigma']:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
