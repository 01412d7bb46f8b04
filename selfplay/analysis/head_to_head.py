"""Head to head between the modes: every semi-static snapshot against every simultaneous one of the same cell.

For each obstacle speed and algorithm of a grid, every semi-static run's round-R snapshots meet every simultaneous
run's round-R snapshots (R: the last round both have), in both seats: the semi-static red team against the
simultaneous blue team, and the simultaneous red team against the semi-static blue team, each snapshot flying the
team it was trained as. Each pairing plays ``episodes`` episodes with the league's evaluation noise on seeds that
no training or evaluation draws (``derive_seed(0, H2H_PURPOSE, k)``, the same for every pairing).

The games are played by the measurement core (:func:`selfplay.measure.play_games`). The semi-static side's
**win share** (a win 1, a tie ½, a loss 0) and **mean margin** (its team reward minus the other's) are averaged over
every episode; their 95 % intervals come from the core's crossed cluster bootstrap
(:func:`selfplay.measure.cluster_bootstrap`), whose unit is the run: it resamples the semi-static runs and the
simultaneous runs (each with replacement, independently), so the pairing of the episodes inside a run pair is
respected and the interval says how much the verdict depends on the seeds drawn. The runs of a cell must share
their env config and evaluation noise. Written to ``head_to_head.csv`` (one row an episode) and drawn as ``head_to_head_speed{v}.png`` (the win
share of each run pair).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfplay import scenarios
from selfplay.measure import cluster_bootstrap
from selfplay.scenarios import DEFAULT_SCENARIO

__all__ = ["H2H_COLUMNS", "H2H_PURPOSE", "HeadToHead", "play_head_to_head", "read_head_to_head", "summarize"]

H2H_PURPOSE = 400
"""The seed purpose of the head-to-head episodes."""
H2H_COLUMNS = ("scenario", "obstacle_speed", "algorithm", "round", "semi_static_run", "simultaneous_run", "semi_static_seat",
               "episode", "seed", "semi_static_reward", "simultaneous_reward", "outcome")
EVAL_NOISE = 0.1
"""The evaluation noise of runs that do not record theirs."""


def _episode_seeds(episodes: int) -> list[int]:
    from selfplay.teamview.seeding import derive_seed

    return [derive_seed(0, H2H_PURPOSE, k) for k in range(episodes)]


Cell = tuple[str, float | None, str]
"""(scenario, obstacle speed (the drones; None elsewhere), algorithm)."""


def _cell_order(cell: Cell) -> tuple:
    scenario, speed, algo = cell
    return scenario != DEFAULT_SCENARIO, scenario, speed if speed is not None else 0.0, algo


def _cells(runs: Sequence[Any]) -> dict[Cell, dict[str, list[Any]]]:
    """The runs of a grid by (scenario, speed, algorithm) and mode.

    :raises ValueError: when the runs of one cell differ in env config or evaluation noise (their games would
        not be one experiment).
    """
    cells: dict[Cell, dict[str, list[Any]]] = defaultdict(lambda: {"semi-static": [], "simultaneous": []})
    for run in runs:
        if run.mode in ("semi-static", "simultaneous"):
            cells[(run.scenario, run.obstacle_speed if run.is_uav else None, run.algo)][run.mode].append(run)
    cells = {key: value for key, value in cells.items() if value["semi-static"] and value["simultaneous"]}
    for (scenario, speed, algo), by_mode in cells.items():
        cell_runs = by_mode["semi-static"] + by_mode["simultaneous"]
        settings = {(json.dumps(run.config.get("env_resolved"), sort_keys=True), _noise(run)) for run in cell_runs}
        if len(settings) > 1:
            where = f"{speed:g} m/s" if speed is not None else scenario
            raise ValueError(f"the {where} {algo} runs differ in env config or evaluation noise "
                             f"({', '.join(run.path.name for run in cell_runs)}): head to head plays one of each")
    return cells


def _noise(run: Any) -> float:
    return float(run.config.get("eval_noise_used", EVAL_NOISE))


def play_head_to_head(runs: Sequence[Any], out_dir: str | os.PathLike[str], episodes: int = 2,
                      round_index: int | None = None) -> list[dict[str, Any]]:
    """Play the head-to-head episodes of a grid's runs and write ``head_to_head.csv`` into ``out_dir``.

    :param runs: the grid's runs (:func:`selfplay.analysis.report.find_runs`).
    :param episodes: episodes per pairing and seat.
    :param round_index: the round whose snapshots meet; ``None``: the last round every run of a cell has.
    :returns: the rows written.
    :raises ValueError: for ``episodes`` < 1 or a round some run has no snapshot of.
    """
    from selfplay.measure import pinned_threads, play_games
    from selfplay.teamview.opponents import load_snapshot

    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"head-to-head episodes must be an integer >= 1, got {episodes!r}")
    rows: list[dict[str, Any]] = []
    seeds = _episode_seeds(episodes)
    with pinned_threads():
        for (scenario, speed, algo), by_mode in sorted(_cells(runs).items(), key=lambda item: _cell_order(item[0])):
            cell_runs = by_mode["semi-static"] + by_mode["simultaneous"]
            last = min(len(run.rows) for run in cell_runs) if round_index is None else round_index
            noise = _noise(cell_runs[0])
            teams = scenarios.get(scenario).teams
            for semi in by_mode["semi-static"]:
                for simul in by_mode["simultaneous"]:
                    for seat in teams:
                        other = teams[1 - teams.index(seat)]
                        mine = load_snapshot(semi.path, seat, round=last)
                        theirs = load_snapshot(simul.path, other, round=last)
                        for game in play_games(mine, theirs, seeds, seats=[seat], noise=noise, scenario=scenario):
                            rows.append({"scenario": scenario, "obstacle_speed": "" if speed is None else speed,
                                         "algorithm": algo, "round": last,
                                         "semi_static_run": semi.path.name, "simultaneous_run": simul.path.name,
                                         "semi_static_seat": seat, "episode": game.episode, "seed": game.seed,
                                         "semi_static_reward": game.own_reward,
                                         "simultaneous_reward": game.other_reward, "outcome": game.outcome})
    path = Path(out_dir) / "head_to_head.csv"
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(H2H_COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    return rows


def read_head_to_head(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a ``head_to_head.csv`` (empty if there is none)."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            speed = row["obstacle_speed"]
            rows.append({**row, "scenario": row.get("scenario") or DEFAULT_SCENARIO,  # files before other games
                         "obstacle_speed": float(speed) if speed not in ("", None) else None, "round": int(row["round"]),
                         "episode": int(row["episode"]), "seed": int(row["seed"]),
                         "semi_static_reward": float(row["semi_static_reward"]),
                         "simultaneous_reward": float(row["simultaneous_reward"]), "outcome": float(row["outcome"])})
    return rows


@dataclass(frozen=True)
class HeadToHead:
    """The head to head of one cell (scenario, obstacle speed, algorithm)."""

    obstacle_speed: float | None
    """The drones' obstacle speed; None for another scenario."""
    algorithm: str
    round: int
    episodes: int
    semi_static_runs: tuple[str, ...]
    simultaneous_runs: tuple[str, ...]
    win_share: tuple[float, float, float]
    """The semi-static side's win share (ties half) and its 95 % cluster-bootstrap interval."""
    margin: tuple[float, float, float]
    """The semi-static side's mean margin and its 95 % cluster-bootstrap interval."""
    pair_shares: np.ndarray
    """Win share of each (semi-static run, simultaneous run) pair, rows in ``semi_static_runs`` order."""
    scenario: str = DEFAULT_SCENARIO
    seat_shares: Mapping[str, tuple[float, float, float]] = dataclasses.field(default_factory=dict)
    """The semi-static side's win share when it flies each team (the other team flown by the simultaneous side),
    with its interval: the games of an asymmetric scenario differ by seat."""

    @property
    def label(self) -> str:
        """The cell in words: the obstacle speed for the drones, else the scenario."""
        return f"{self.obstacle_speed:g} m/s" if self.obstacle_speed is not None else self.scenario


def summarize(rows: Sequence[Mapping[str, Any]]) -> list[HeadToHead]:
    """One :class:`HeadToHead` per cell of ``rows`` (:func:`read_head_to_head`)."""
    cells: dict[Cell, list[Mapping[str, Any]]] = defaultdict(list)
    for row in rows:
        cells[(row.get("scenario", DEFAULT_SCENARIO), row["obstacle_speed"], row["algorithm"])].append(row)
    out = []
    for (scenario, speed, algo), cell in sorted(cells.items(), key=lambda item: _cell_order(item[0])):
        semis = tuple(sorted({r["semi_static_run"] for r in cell}))
        simuls = tuple(sorted({r["simultaneous_run"] for r in cell}))

        def pair_means(games: Sequence[Mapping[str, Any]], value) -> np.ndarray:
            matrix = np.zeros((len(semis), len(simuls)))
            for i, semi in enumerate(semis):
                for j, simul in enumerate(simuls):
                    matrix[i, j] = np.mean([value(r) for r in games if r["semi_static_run"] == semi
                                            and r["simultaneous_run"] == simul])
            return matrix

        shares = pair_means(cell, lambda r: r["outcome"])
        margins = pair_means(cell, lambda r: r["semi_static_reward"] - r["simultaneous_reward"])
        seats = sorted({r["semi_static_seat"] for r in cell})
        by_seat = {seat: cluster_bootstrap(pair_means([r for r in cell if r["semi_static_seat"] == seat],
                                                      lambda r: r["outcome"])) for seat in seats}
        episodes = len({(r["semi_static_seat"], r["episode"]) for r in cell}) // len(seats)
        out.append(HeadToHead(speed, algo, int(cell[0]["round"]), episodes, semis, simuls, cluster_bootstrap(shares),
                              cluster_bootstrap(margins), shares, scenario, by_seat))
    return out


def render(results: Sequence[HeadToHead], out: Path) -> tuple[list[str], list[str]]:
    """(the report's "Head to head" Markdown lines, the PNG files drawn into ``out``)."""
    if not results:
        return [], []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    md = ["## Head to head", "",
          "Every semi-static snapshot against every simultaneous snapshot of the same cell, the same round, both "
          "seats (`head_to_head.csv`; `selfplay.analysis.head_to_head`). The semi-static side's win share (ties "
          "count half) and mean margin, with 95 % intervals from a bootstrap over both modes' runs.", "",
          "| cell | algorithm | round | runs (semi-static × simultaneous) | episodes a pairing and seat | "
          "semi-static win share | semi-static margin | semi-static win share by the team it flies |",
          "|---|---|---|---|---|---|---|---|"]
    pictures: list[str] = []
    images: list[str] = []
    for h in results:
        seats = "; ".join(f"{seat} {100 * m:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
                          for seat, (m, lo, hi) in h.seat_shares.items())
        md.append(f"| {h.label} | {h.algorithm} | {h.round} | {len(h.semi_static_runs)} × "
                  f"{len(h.simultaneous_runs)} | {h.episodes} | {100 * h.win_share[0]:.1f} % "
                  f"[{100 * h.win_share[1]:.1f}, {100 * h.win_share[2]:.1f}] | {h.margin[0]:+.1f} "
                  f"[{h.margin[1]:+.1f}, {h.margin[2]:+.1f}] | {seats} |")
        figure, axes = plt.subplots(figsize=(1.2 + 0.9 * len(h.simultaneous_runs), 1.2 + 0.6 * len(h.semi_static_runs)))
        image = axes.imshow(h.pair_shares, vmin=0.0, vmax=1.0, cmap="RdBu")
        axes.set_xticks(range(len(h.simultaneous_runs)), [n.rsplit("_", 1)[-1] for n in h.simultaneous_runs])
        axes.set_yticks(range(len(h.semi_static_runs)), [n.rsplit("_", 1)[-1] for n in h.semi_static_runs])
        axes.set_xlabel("simultaneous run")
        axes.set_ylabel("semi-static run")
        axes.set_title(f"semi-static win share, {h.label}, round {h.round}", fontsize=9)
        figure.colorbar(image, ax=axes)
        suffix = "" if h.algorithm == "maddpg" else f"_{h.algorithm}"
        stem = f"speed{h.obstacle_speed:g}" if h.obstacle_speed is not None else h.scenario
        path = out / f"head_to_head_{stem}{suffix}.png"
        figure.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(figure)
        pictures.append(str(path))
        images.append(f"![Head to head, {h.label}]({path.name})")
    for image_line in images:  # after the table, which a line between its rows would end
        md += ["", image_line]
    return md + [""], pictures
