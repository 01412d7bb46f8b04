"""The paper's Figure 3: 3D trajectories of an evaluation episode played by a run's final snapshots.

:func:`figure3_callback` plugs into :func:`selfplay.analysis.report.write_report` (``figure3_callback=``): for every
(obstacle speed, mode) group of runs (and algorithm, if a group mixes them) it takes the first seed's run
that has final snapshots, i.e. ``snapshots/{red,blue}/round_R.safetensors`` with R = the rows of its ``rounds.csv``,
plays one episode with :func:`selfplay.analysis.replay.record_match` (red's snapshot acting in ``TeamEnv("red", ...)``,
blue's frozen inside it, deterministic: noise 0, episode seed :func:`selfplay.analysis.replay.episode_seed` of the
run's seed, scenario from ``config["env_resolved"]``) and draws it with
:func:`envs.render.trajectory_figure`: trails, a star at the target of each drone that reached it, an ``x``
where a drone was destroyed. Written to ``out_dir``:

* ``fig3_trajectories_speed{v}_{mode}.png`` (suffix ``_{algo}`` for algorithms other than ``maddpg``);
* ``figure3.json``: per figure the run, round, episode seed, rewards, winner and the kill / arrival counts,
  so the pictures can be checked (and replayed: ``python -m selfplay.analysis.replay RED BLUE --out x.gif`` with the
  same snapshots shows the same episode).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure3_name", "final_snapshots", "figure3_for_run", "figure3_callback"]

FIGSIZE = (8.0, 6.0)
DPI = 110


def figure3_name(speed: float, mode: str, algo: str = "maddpg") -> str:
    """File name of the Figure 3 picture of one (speed, mode[, algo]) group."""
    suffix = "" if algo == "maddpg" else f"_{algo}"
    return f"fig3_trajectories_speed{speed:g}_{mode}{suffix}.png"


def _rounds_done(run_dir: Path) -> int:
    from selfplay.league.metrics import read_rounds

    return len(read_rounds(run_dir / "rounds.csv"))


def final_snapshots(run_dir: str | os.PathLike[str]) -> tuple[int, Path, Path]:
    """``(R, red_snapshot, blue_snapshot)``: the ``.safetensors`` snapshots of the last completed round R of a run.

    :raises FileNotFoundError: if the run has no completed round or lacks a snapshot of it (for a run with only
        older ``.zip`` snapshots the message says how to export them).
    """
    from selfplay.teamview.snapshots import LEGACY_SUFFIX, snapshot_path

    run_dir = Path(run_dir)
    rounds = _rounds_done(run_dir)
    if rounds < 1:
        raise FileNotFoundError(f"{run_dir} has no completed round")
    paths = [snapshot_path(run_dir, team, rounds) for team in ("red", "blue")]
    for path in paths:
        if not path.is_file():
            if path.with_suffix(LEGACY_SUFFIX).is_file():
                raise FileNotFoundError(f"{path.with_suffix(LEGACY_SUFFIX)} is an older .zip snapshot, which unpickles "
                                        "when loaded; if you trust its source, convert the run with `python -m "
                                        f"selfplay.teamview.snapshots export {run_dir} --trust`")
            raise FileNotFoundError(f"missing snapshot {path}")
    return rounds, paths[0], paths[1]


def _team_counts(world) -> dict[str, dict[str, int]]:
    alive = np.asarray(world.alive, dtype=bool)
    reached = np.asarray(world.reached, dtype=bool)
    team = np.asarray(world.team_index)
    return {name: {"reached": int(reached[team == t].sum()), "destroyed": int((~alive[team == t]).sum()),
                   "drones": int((team == t).sum())} for t, name in enumerate(("red", "blue"))}


def figure3_for_run(run_dir: str | os.PathLike[str], path: str | os.PathLike[str],
                    title_prefix: str | None = None) -> dict[str, Any]:
    """Play the final snapshots of one run (deterministic) and write its Figure 3 to ``path``.

    :returns: what ``figure3.json`` records for it (``figure``, ``run_dir``, ``run_name``, ``seed``,
        ``round``, ``episode_seed``, ``red_snapshot``, ``blue_snapshot``, ``rewards``, ``winner``,
        ``steps``, kill / arrival counts and per-team ``reached`` / ``destroyed``).
    """
    from envs.config import UAVConfig
    from envs.render import trajectory_figure
    from selfplay.analysis.replay import episode_seed, record_match
    from selfplay.analysis.report import algorithm_label

    run_dir = Path(run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    rounds, red_snapshot, blue_snapshot = final_snapshots(run_dir)
    seed = episode_seed(int(config["seed"]))
    env_config = UAVConfig.from_dict(config["env_resolved"])
    result = record_match(red_snapshot, blue_snapshot, env_config, seed=seed, noise=0.0, record=True)
    counts = _team_counts(result["world"])
    label = algorithm_label(str(config.get("algo", "maddpg")), str(config.get("mode")))
    speed = float(config.get("obstacle_speed", env_config.obstacle_max_speed))
    head = title_prefix or f"Figure 3: {label}, obstacle max speed {speed:g} m/s, seed {config['seed']}"
    r = result["rewards"]
    lines = [f"{head}, round {rounds} snapshots, {result['steps']} steps",
             " vs ".join(f"{team} {r[team]:.1f} ({counts[team]['reached']} reached, "
                         f"{counts[team]['destroyed']} destroyed)" for team in ("red", "blue"))
             + f": winner {result['winner']}"]
    fig = trajectory_figure(result["world"], result["trails"], "", figsize=FIGSIZE, dpi=DPI)
    fig.suptitle("\n".join(lines), fontsize=10)
    fig.subplots_adjust(top=0.9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return {
        "figure": path.name, "run_dir": str(run_dir), "run_name": config.get("run_name", run_dir.name),
        "mode": config.get("mode"), "algo": config.get("algo", "maddpg"), "obstacle_speed": speed,
        "seed": int(config["seed"]), "round": rounds, "episode_seed": seed, "noise": 0.0,
        "red_snapshot": str(red_snapshot), "blue_snapshot": str(blue_snapshot), "rewards": dict(r),
        "winner": result["winner"], "steps": result["steps"],
        **{k: result[k] for k in ("red_kills", "blue_kills", "red_arrivals", "blue_arrivals")},
        "teams": counts,
    }


def figure3_callback(grouped: Mapping[tuple[float, str], Sequence[Path]], out_dir: str | os.PathLike[str]
                     ) -> list[Path]:
    """Figure 3 for :func:`selfplay.analysis.report.write_report`: one PNG per (speed, mode) group (and algorithm),
    from the first seed's run with final snapshots; writes ``figure3.json`` beside them.

    :param grouped: ``{(obstacle_speed, mode): [run_dir, ...]}`` (sorted by algo, then seed).
    :returns: the PNG paths written. A group without a usable run is skipped with a warning on stderr.
    """
    from selfplay.teamview.snapshots import atomic_write

    out = Path(out_dir)
    written: list[Path] = []
    records: list[dict[str, Any]] = []
    for (speed, mode), run_dirs in sorted(grouped.items()):
        by_algo: dict[str, list[Path]] = {}
        for run_dir in run_dirs:
            try:
                algo = str(json.loads((Path(run_dir) / "config.json").read_text()).get("algo", "maddpg")).lower()
            except (OSError, ValueError):
                continue
            by_algo.setdefault(algo, []).append(Path(run_dir))
        for algo, dirs in sorted(by_algo.items()):
            path = out / figure3_name(speed, mode, algo)
            problems = []
            for run_dir in dirs:
                try:
                    records.append(figure3_for_run(run_dir, path))
                except (OSError, ValueError, KeyError) as exc:
                    problems.append(f"{run_dir}: {exc}")
                    continue
                written.append(path)
                break
            else:
                print(f"warning: no Figure 3 for speed {speed:g}, {mode}, {algo}: "
                      + ("; ".join(problems) or "no runs"), file=sys.stderr)
    atomic_write(out / "figure3.json", lambda tmp: Path(tmp).write_text(json.dumps(records, indent=2)))
    return written
