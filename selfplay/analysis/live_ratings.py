"""The report's "Live ratings" section: the anchor-panel ratings the league wrote while it trained.

Input: the runs' ``rounds.csv`` columns ``<team>_rating`` (:mod:`selfplay.league.rating`; empty in unrated
rounds). A run's rating in a rated round is the mean μ of its two teams; ratings of one env config and evaluation
noise share one scale across rounds, runs and grids, so the modes can be set side by side.

Per (obstacle speed, algorithm, mode, training budget, rating scale) and rated round (the scale: the env config and
the evaluation noise, :func:`rating_scale`; runs of another scale are never averaged together): the mean rating over the runs with a 95 %
Student t interval across runs, and the mean gradient steps both teams spent up to that round (``gradient_steps``,
cumulative). Then, per cell, the change from the first rated round to the last: per round, and per 10,000 gradient
steps, each with its interval across runs; and semi-static minus simultaneous at the last rated round, paired by
seed.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from selfplay.measure.intervals import GRADIENT_UNIT, gain_rates, t_interval

__all__ = ["live_rating_results", "render"]


def _fmt(interval: tuple[float, float, float] | None, digits: int = 2) -> str:
    if interval is None:
        return "—"
    mean, low, high = interval
    return f"{mean:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def _plain(interval: tuple[float, float, float] | None, digits: int = 2) -> str:
    if interval is None:
        return "—"
    mean, low, high = interval
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _rating_cell(row: Mapping[str, Any]) -> str:
    return _plain(row["rating"]) if row["rating"] is not None else f"{row['mean']:.2f} (1 run)"


def budget_label(config: Mapping[str, Any]) -> str:
    """The run's training budget in words: episodes per round (and arenas)."""
    episodes = int(config.get("episodes_per_round", 1))
    arenas = int(config.get("n_envs", 1))
    label = f"{episodes} episode{'s' if episodes != 1 else ''} a round"
    return label + (f" x {arenas} arenas" if arenas != 1 else "")


def rating_scale(config: Mapping[str, Any]) -> str:
    """What a rating's scale depends on besides the scenario: the env config and the evaluation noise (the
    anchors' ratings come from games under both). Runs of one cell share it."""
    import json

    return json.dumps({"env": config.get("env_resolved"), "noise": config.get("eval_noise_used")}, sort_keys=True)


def run_ratings(run: Any) -> dict[int, tuple[float, int]]:
    """{rated round: (the run's rating, cumulative gradient steps)} of one run (empty if it was not rated)."""
    teams = [k[: -len("_rating")] for k in run.rows[0] if k.endswith("_rating")] if run.rows else []
    out, steps = {}, 0
    for row in run.rows:
        steps += int(row.get("gradient_steps", 0) or 0)
        values = [row.get(f"{team}_rating", "") for team in teams]
        if teams and all(v not in ("", None) for v in values):
            out[int(row["round"])] = (sum(float(v) for v in values) / len(values), steps)
    return out


def live_rating_results(runs: Sequence[Any]) -> list[dict[str, Any]]:
    """One result per (speed, algorithm, mode, budget) cell whose runs were rated (module docstring)."""
    cells: dict[tuple[float, str, str, str, str], list[Any]] = defaultdict(list)
    for run in runs:
        if run_ratings(run):
            cells[(run.obstacle_speed, run.algo, budget_label(run.config), run.mode, rating_scale(run.config))].append(run)
    results = []
    for (speed, algo, budget, mode, scale), cell in sorted(cells.items()):
        per_run = {run.seed: run_ratings(run) for run in cell}
        rounds = sorted(set.intersection(*(set(r) for r in per_run.values())))
        if not rounds:
            continue
        table = []
        for r in rounds:
            ratings = [per_run[s][r][0] for s in per_run]
            steps = [per_run[s][r][1] for s in per_run]
            table.append({"round": r, "rating": t_interval(ratings), "mean": sum(ratings) / len(ratings),
                          "gradient_steps": sum(steps) / len(steps), "runs": len(ratings)})
        first, last = rounds[0], rounds[-1]
        gains = [per_run[s][last][0] - per_run[s][first][0] for s in per_run]
        spent = [per_run[s][last][1] - per_run[s][first][1] for s in per_run]
        rates = [gain_rates(g, last - first, d) for g, d in zip(gains, spent)]
        per_round = [r for r, _ in rates if r is not None]
        per_step = [u for _, u in rates if u is not None]
        results.append({"obstacle_speed": speed, "algorithm": algo, "budget": budget, "mode": mode, "scale": scale,
                        "rounds": table, "first": first, "last": last,
                        "last_by_seed": {s: per_run[s][last][0] for s in per_run},
                        "gain": t_interval(gains), "per_round": t_interval(per_round),
                        "per_gradient_steps": t_interval(per_step)})
    return results


def render(results: Sequence[Mapping[str, Any]]) -> list[str]:
    """The report's "Live ratings" Markdown (empty without rated runs)."""
    if not results:
        return []
    md = ["## Live ratings", "",
          "The ratings the league wrote while it trained (`--rate-every`): each team against the fixed panel of "
          "scripted anchors, one OpenSkill scale for every round and run of one env config. A run's rating is the "
          "mean μ of its two teams; each figure is the mean over the runs with a 95 % t interval across runs.", "",
          "| v_max | algorithm | budget | mode | round | gradient steps | rating |", "|---|---|---|---|---|---|---|"]
    for result in results:
        for row in result["rounds"]:
            md.append(f"| {result['obstacle_speed']:g} | {result['algorithm']} | {result['budget']} | "
                      f"{result['mode']} | {row['round']} | {row['gradient_steps']:,.0f} | {_rating_cell(row)} |")
    md += ["", f"Change from the first rated round to the last, per round and per {GRADIENT_UNIT:,} gradient steps "
               "(both teams'):", "",
           "| v_max | algorithm | budget | mode | rounds | change | per round | per 10k gradient steps |",
           "|---|---|---|---|---|---|---|---|"]
    for result in results:
        md.append(f"| {result['obstacle_speed']:g} | {result['algorithm']} | {result['budget']} | {result['mode']} | "
                  f"{result['first']} → {result['last']} | {_fmt(result['gain'])} | {_fmt(result['per_round'], 3)} "
                  f"| {_fmt(result['per_gradient_steps'], 3)} |")
    pairs = defaultdict(dict)
    for result in results:
        pairs[(result["obstacle_speed"], result["algorithm"], result["last"], result["scale"])][
            (result["budget"], result["mode"])] = result
    lines = []
    for (speed, algo, last, _scale), by in sorted(pairs.items()):
        for (budget_s, mode_s), semi in sorted(by.items()):
            if mode_s != "semi-static":
                continue
            for (budget_m, mode_m), simul in sorted(by.items()):
                if mode_m != "simultaneous":
                    continue
                seeds = sorted(set(semi["last_by_seed"]) & set(simul["last_by_seed"]))
                diff = t_interval([semi["last_by_seed"][s] - simul["last_by_seed"][s] for s in seeds])
                lines.append(f"| {speed:g} | {algo} | {budget_s} | {budget_m} | {last} | {len(seeds)} | "
                             f"{_fmt(diff)} |")
    if lines:
        md += ["", "Semi-static minus simultaneous at the last rated round, paired by seed:", "",
               "| v_max | algorithm | semi-static budget | simultaneous budget | round | seeds | rating difference |",
               "|---|---|---|---|---|---|---|", *lines]
    return md + [""]
