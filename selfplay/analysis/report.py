"""Reports that set league runs beside the paper's Tables 3–6, its headline claims and its Figure 2.

Usage::

    python -m selfplay.analysis.report RUNS_DIR [--out DIR] [--generations-episodes E]

``RUNS_DIR`` is scanned recursively for *run directories* (a folder holding both ``config.json`` and
``rounds.csv``). The metrics are recomputed from ``rounds.csv`` with :mod:`selfplay.league.metrics`
(``summary.json`` is not read). Runs are grouped by obstacle speed, algorithm (``config["algo"]``) and
mode; ``simultaneous`` is labelled MADDPG and ``semi-static`` S-MADDPG (MATD3 / S-MATD3 for
``algo = "matd3"``; those are compared with the paper's MADDPG numbers all the same). Written to ``--out``
(default ``RUNS_DIR``):

* ``report.md``: per obstacle speed, the layout of the paper's Tables 3/5 (wins, conversions) and 4/6
  (optimal reward, reward difference, training time), one row per seed, MADDPG and S-MADDPG side by side,
  each cell ``ours (paper)``; the paper's numbers come from ``selfplay/data/paper_tables.csv`` matched by
  (obstacle speed, algorithm, seed), ``—`` where the paper has no such seed. Then the headline claims.
* ``report_tables.csv``: the same numbers in long format ``obstacle_speed,algorithm,seed,metric,ours,paper``.
* ``claims.csv``: one row per (obstacle speed, algorithm, claim).
* a section "Strength" (:mod:`selfplay.analysis.strength`): per mode and speed the last round's tournament
  rating with a CI across seeds, the win rate against each scripted team, the rating gain per round and
  per gradient step, and which mode made the stronger team; ``strength.csv`` (one row per run). It reads
  the ``ratings.csv`` of :mod:`selfplay.analysis.ratings` tournaments under ``RUNS_DIR`` and says how to make
  them when there are none.
* a section "Live ratings" (:mod:`selfplay.analysis.live_ratings`): the anchor-panel ratings the league wrote
  while it trained, per rated round, per round and per gradient step, the modes side by side.
* a section "Cross-generation matrix" (:mod:`selfplay.analysis.generations`), with ``--generations-episodes E``
  (``selfplay report``'s default 2; 0, the library default, turns it off): for every run (of any scenario) with
  snapshots of both teams in at least two of the default rounds (1, 10, 25, 50, 100 and the last), the first team's
  snapshot of each round against the second team's of each round, E games a cell at the run's evaluation noise;
  per run a table of the first team's win share in % and one per scenario fact, ``cross_generation_<run>.csv``
  and ``cross_generation_<run>.png`` (and ``cross_generation_<run>_<fact>.png``), ``<run>`` the run's path below
  ``RUNS_DIR`` joined with ``_``. A ``RUN/generations`` folder written with the same settings is read instead of
  playing; a matrix the report played is stored there when the folder holds none.
* ``fig_reward_difference_speed{v}.png`` (Figure 2): per seed, ``|R_red − R_blue|`` per round, MADDPG and
  S-MADDPG in two panels side by side (suffix ``_matd3`` for MATD3 runs).

Runs of a scenario other than the UAVs (``config["scenario"]``, e.g. ``mpe2_simple_tag``; a run without the
key is a UAV run) are kept apart from the paper: per (scenario, algorithm) a section with the win–lose table
and a table of the optimal reward, the reward differences, both teams' mean rewards, the totals of the
scenario's fact columns (e.g. ``touches``) and the times, headed with the scenario's team names (e.g.
``adversary/good wins``) and facts, one row per seed, MADDPG and S-MADDPG side by side, no paper numbers;
``fig_reward_difference_<scenario>.png`` (``|R_first − R_second|`` per round); ``scenario_tables.csv`` (long
format ``scenario,algorithm,seed,metric,ours``, metrics named with the teams and facts:
``adversary_wins_all``, ``touches_late``, ...). The paper's tables, claims, Figure 3 and the Strength section
cover the UAV runs only; a report of UAV runs alone is what it was before scenarios existed. Duplicates are
judged per scenario.

Claims
------
The paper's numbers (text of §4, obstacle speed 0.05 m/s) are reproduced exactly from its tables by
averaging *per-seed* values over its five seeds, so our estimator does the same, paired by seed:

* conversion share (conversions late / conversions all): claim S-MADDPG > MADDPG. Estimate: mean over seeds
  of ``share_S − share_M`` in percentage points (paper: 43.16 % − 35.57 % = 7.59 pp; its text says
  "8.59 % higher", an arithmetic slip).
* training time −40.43 %, reward difference −34.18 % (all rounds) and −46.61 % (late window), optimal
  reward +8.43 %: estimate = mean over seeds of the relative change ``(S − M) / |M|`` in percent. Rewards
  are negative, so dividing by ``|M|`` keeps the sign meaningful: a less negative optimal reward under
  S-MADDPG is a positive change.

The 95 % confidence interval is a Student t interval on the per-seed values (paired by seed) when at least
two seeds ran in both modes; otherwise, with at least two seeds per mode, a Welch interval (share
difference) or a percentile bootstrap over seeds with a fixed RNG seed of the ratio of means
``(mean S − mean M) / |mean M|``. Verdict: *supported* if the whole interval lies on the claimed side of 0,
*not supported* if it lies on the other side (0 included), *inconclusive (CI includes both directions)*
otherwise and *inconclusive (too few seeds)* without an interval. Whether the interval also contains the
paper's value is reported separately (``ci_contains_paper``).

:func:`write_report` is the library entry point (``selfplay.analysis.compare`` calls it): :func:`compute_report`
loads the runs and computes every number the report shows into a :class:`ReportData`, writing nothing;
:func:`render_report` writes that data as ``report.md``, the CSVs and the figures.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from selfplay.analysis.exploit import read_exploitability
from selfplay.analysis.exploit import render as render_exploitability
from selfplay.analysis.generations import render as render_generations
from selfplay.analysis.generations import report_matrices
from selfplay.analysis.head_to_head import read_head_to_head
from selfplay.analysis.head_to_head import render as render_head_to_head
from selfplay.analysis.head_to_head import summarize as summarize_head_to_head
from selfplay.analysis.live_ratings import live_rating_results
from selfplay.analysis.live_ratings import render as render_live_ratings
from selfplay.analysis.strength import STRENGTH_COLUMNS, render_strength, strength_results
from selfplay.league.metrics import read_rounds, summarize, teams_of
from selfplay.measure.intervals import bootstrap_interval, t_interval, welch_interval

__all__ = [
    "MODES",
    "RunInfo",
    "find_runs",
    "load_paper_table",
    "algorithm_label",
    "evaluate_claim",
    "ReportData",
    "PaperSection",
    "ScenarioSection",
    "RewardCurve",
    "compute_report",
    "render_report",
    "write_report",
    "main",
]

MODES = ("simultaneous", "semi-static")
"""League modes, in the column order of the report (MADDPG first, S-MADDPG second)."""

DASH = "—"
PAPER_ROUNDS = 100
UAV_SCENARIO = "uav_confrontation_v0"
SPEED_DIGITS = 6  # obstacle speeds are grouped after rounding to this many decimals

# our per-run metric name -> (how to get it from summarize(...), paper_tables.csv column or callable)
def _paper_share(row: Mapping[str, float]) -> float | None:
    conv_all = row.get("conv_1_100")
    if conv_all is None or row.get("conv_61_100") is None or conv_all == 0:
        return None
    return row["conv_61_100"] / conv_all


def _team_wins(window: Mapping[str, Any], position: int) -> int:
    """Wins of the scenario's first (0) or second (1) team: ``r_wins`` / ``b_wins`` for the UAVs, else
    ``<team>_wins``, the two ``*_wins`` keys in order (another scenario's teams stand in red's and blue's
    columns: first team, second team)."""
    return [value for key, value in window.items() if key.endswith("_wins")][position]


METRICS: tuple[tuple[str, Callable[[dict], Any], Any], ...] = (
    ("rounds", lambda s: s["rounds"], lambda p: PAPER_ROUNDS),
    ("r_wins_all", lambda s: _team_wins(s["all"], 0), "r_wins_1_100"),
    ("b_wins_all", lambda s: _team_wins(s["all"], 1), "b_wins_1_100"),
    ("ties_all", lambda s: s["all"]["ties"], None),
    ("r_wins_late", lambda s: _team_wins(s["late"], 0), "r_wins_61_100"),
    ("b_wins_late", lambda s: _team_wins(s["late"], 1), "b_wins_61_100"),
    ("ties_late", lambda s: s["late"]["ties"], None),
    ("conv_all", lambda s: s["all"]["conversions"], "conv_1_100"),
    ("conv_late", lambda s: s["late"]["conversions"], "conv_61_100"),
    ("conversion_share", lambda s: s["conversion_share"], _paper_share),
    ("optimal_reward", lambda s: s["all"]["optimal_reward"], "optimal_reward"),
    ("avg_reward_diff_all", lambda s: s["all"]["avg_reward_diff"], "avg_reward_diff_1_100"),
    ("avg_reward_diff_late", lambda s: s["late"]["avg_reward_diff"], "avg_reward_diff_61_100"),
    ("avg_train_time_s", lambda s: s["all"]["avg_train_seconds"], "avg_train_time_s"),
    ("avg_eval_time_s", lambda s: s["all"]["avg_eval_seconds"], None),
    ("env_steps", lambda s: s["all"]["env_steps"], None),
    ("gradient_steps", lambda s: s["all"]["gradient_steps"], None),
)
"""Metrics of ``report_tables.csv``: ``_all`` = rounds 1..R, ``_late`` = the last 40 % (see
:func:`selfplay.league.metrics.window_rounds`); the paper's windows are 1–100 and 61–100."""


@dataclass(frozen=True)
class Claim:
    """One headline claim of the paper (S-MADDPG vs MADDPG)."""

    key: str
    text: str
    metric: str
    kind: str  # "difference" (percentage points of a share) or "relative" ((S - M) / |M| in %)
    direction: int  # +1: S should be higher, -1: S should be lower
    stated: float | None  # the paper's number in its text (obstacle speed 0.05), same unit as ours


CLAIMS: tuple[Claim, ...] = (
    Claim("conversion_share", "The conversion share (late / all rounds) is higher with S-MADDPG than MADDPG",
          "conversion_share", "difference", +1, 43.16 - 35.57),
    Claim("training_time", "S-MADDPG shortens the mean training time per round", "avg_train_time_s",
          "relative", -1, -40.43),
    Claim("reward_diff_all", "S-MADDPG reduces the average reward difference over all rounds",
          "avg_reward_diff_all", "relative", -1, -34.18),
    Claim("reward_diff_late", "S-MADDPG reduces the average reward difference over the late window",
          "avg_reward_diff_late", "relative", -1, -46.61),
    Claim("optimal_reward", "S-MADDPG raises the optimal reward", "optimal_reward", "relative", +1, 8.43),
)
STATED_SPEED = 0.05  # the paper states its claim numbers for Tables 3-4 (obstacle speed 0.05 m/s)

CLAIM_COLUMNS = (
    "obstacle_speed", "comparison", "claim", "metric", "unit", "direction", "estimator", "n_seeds", "paired",
    "s_value", "m_value", "estimate", "ci_low", "ci_high", "paper_value", "paper_source", "paper_from_tables",
    "paper_s_value", "paper_m_value", "ci_contains_paper", "verdict", "text",
)


@dataclass
class RunInfo:
    """One run directory with its config and recomputed metrics."""

    path: Path
    config: dict[str, Any]
    mode: str
    algo: str
    seed: int
    obstacle_speed: float
    rows: list[dict[str, Any]] = field(repr=False)
    summary: dict[str, Any] = field(repr=False)
    scenario: str = UAV_SCENARIO

    @property
    def is_uav(self) -> bool:
        """The run played the paper's UAV confrontation (only those meet the paper's numbers and Figure 3)."""
        return self.scenario == UAV_SCENARIO


# --------------------------------------------------------------------------------------------- loading

def _speed_of(config: Mapping[str, Any]) -> float:
    value = config.get("obstacle_speed")
    if value is None and isinstance(config.get("env"), Mapping):
        value = config["env"].get("obstacle_max_speed", config["env"].get("obstacle_speed"))
    if value is None:
        raise ValueError("config.json has no obstacle_speed")
    speed = float(value)
    if not math.isfinite(speed):
        raise ValueError(f"obstacle_speed is not finite: {value!r}")
    return round(speed, SPEED_DIGITS)


def _load_run(path: Path) -> RunInfo:
    with open(path / "config.json", encoding="utf-8") as handle:
        config = json.load(handle)
    if not isinstance(config, dict):
        raise ValueError("config.json is not a JSON object")
    mode = config.get("mode")
    if mode not in MODES:
        raise ValueError(f"config.json mode must be one of {', '.join(MODES)}, got {mode!r}")
    algo = str(config.get("algo", "maddpg")).lower()
    seed = config.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"config.json seed must be an integer, got {seed!r}")
    speed = _speed_of(config)
    rows = read_rounds(path / "rounds.csv")
    if not rows:
        raise ValueError("rounds.csv has no rounds yet")
    return RunInfo(path=path, config=config, mode=mode, algo=algo, seed=seed, obstacle_speed=speed,
                   rows=list(rows), summary=summarize(rows), scenario=str(config.get("scenario", UAV_SCENARIO)))


def find_runs(runs_dir: str | os.PathLike[str]) -> tuple[list[RunInfo], list[str]]:
    """Find and load every run directory under ``runs_dir`` (recursively, in sorted path order).

    :returns: ``(runs, skipped)``: the loaded runs, and one line per folder that was skipped (unreadable
        config or rounds, no rounds yet, or a duplicate (speed, algo, mode, seed) of an earlier run).
    :raises FileNotFoundError: if ``runs_dir`` does not exist; :class:`NotADirectoryError` if it is a file.
    """
    root = Path(runs_dir)
    if not root.exists():
        raise FileNotFoundError(f"runs directory does not exist: {root}")
    if not root.is_dir():
        raise NotADirectoryError(f"not a directory: {root}")
    runs: list[RunInfo] = []
    skipped: list[str] = []
    seen: dict[tuple, Path] = {}
    for current, dirs, files in os.walk(root):
        dirs.sort()
        if "config.json" not in files or "rounds.csv" not in files:
            continue
        path = Path(current)
        try:
            run = _load_run(path)
        except (OSError, ValueError, KeyError, TypeError) as error:  # json errors are ValueErrors
            skipped.append(f"{path}: {error}")
            continue
        key = (run.scenario, run.obstacle_speed if run.is_uav else None, run.algo, run.mode, run.seed)
        if key in seen:
            what = "speed, algo, mode and seed" if run.is_uav else "scenario, algo, mode and seed"
            skipped.append(f"{path}: duplicate of {seen[key]} (same {what})")
            continue
        seen[key] = path
        runs.append(run)
    return runs, skipped


def load_paper_table(path: str | os.PathLike[str] | None = None) -> dict[tuple[float, str, int], dict[str, float]]:
    """The paper's Tables 3–6 keyed by (obstacle speed, algorithm "MADDPG"/"S-MADDPG", seed).

    :param path: a CSV in the format of ``selfplay/data/paper_tables.csv`` (``#`` lines are comments);
        default: that packaged file.
    """
    if path is None:
        text = resources.files("selfplay").joinpath("data/paper_tables.csv").read_text(encoding="utf-8")
    else:
        text = Path(path).read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    table: dict[tuple[float, str, int], dict[str, float]] = {}
    for row in csv.DictReader(lines):
        key = (round(float(row["obstacle_max_speed"]), SPEED_DIGITS), row["algorithm"].strip(), int(row["seed"]))
        table[key] = {k: float(v) for k, v in row.items()
                      if k not in ("obstacle_max_speed", "algorithm", "seed") and v not in (None, "")}
    return table


def learner_label(config: Mapping[str, Any]) -> str:
    """What trained in a run, in words, from its ``config.json``: the preset, the action prior and its scale, the
    training reward and the episodes a round (runs written before the training settings had their own record kept
    them in ``preset_resolved``; a missing field reads as its default: no prior, the paper's reward)."""
    preset = config.get("training_resolved") or config.get("preset_resolved")
    preset = preset if isinstance(preset, Mapping) else {}
    parts = [f"`{config.get('algo', 'maddpg')}`"]
    prior = preset.get("action_prior")
    if prior:
        parts.append(f"a residual over the `{prior}` prior at scale {preset.get('action_prior_scale', 1.0):g}")
    else:
        parts.append("the bare actor over the flow field")
    parts.append("zero-sum training reward" if preset.get("zero_sum") else "the team's own training reward")
    episodes = config.get("episodes_per_round", 1)
    if episodes != 1:
        parts.append(f"{episodes} training episodes a round")
    return ", ".join(parts)


def _learners_line(runs: Sequence[RunInfo]) -> str:
    counts: dict[str, int] = {}
    for run in runs:
        label = learner_label(run.config)
        counts[label] = counts.get(label, 0) + 1
    if len(counts) == 1:
        return f"Learner of every run: {next(iter(counts))}."
    ordered = sorted(counts.items(), key=lambda item: (-item[1], item[0]))  # the most common first
    return "Learners: " + "; ".join(f"{label} ({n} run{'s' * (n != 1)})" for label, n in ordered) + "."


def algorithm_label(algo: str, mode: str) -> str:
    """``MADDPG`` / ``S-MADDPG`` (or ``MATD3`` / ``S-MATD3``, …) for an algo and a league mode."""
    base = algo.upper()
    return f"S-{base}" if mode == "semi-static" else base


def _paper_label(mode: str) -> str:
    return "S-MADDPG" if mode == "semi-static" else "MADDPG"


def _paper_metric(paper_row: Mapping[str, float] | None, source: Any) -> float | None:
    if paper_row is None or source is None:
        return None
    if callable(source):
        return source(paper_row)
    return paper_row.get(source)


# --------------------------------------------------------------------------------------------- claims

def _verdict(interval: tuple[float, float] | None, direction: int) -> str:
    if interval is None:
        return "inconclusive (too few seeds)"
    low, high = interval
    if direction > 0:
        if low > 0:
            return "supported"
        if high <= 0:
            return "not supported"
    else:
        if high < 0:
            return "supported"
        if low >= 0:
            return "not supported"
    return "inconclusive (CI includes both directions)"


def _mean(values: Iterable[float]) -> float | None:
    values = list(values)
    return math.fsum(values) / len(values) if values else None


def evaluate_claim(s_values: Mapping[int, float | None], m_values: Mapping[int, float | None], kind: str,
                   direction: int) -> dict[str, Any]:
    """Estimate one claim from per-seed values of S-MADDPG (``s_values``) and MADDPG (``m_values``).

    :param kind: ``"difference"``: estimate ``S − M`` in percentage points of a share (values are
        fractions); ``"relative"``: ``(S − M) / |M|`` in percent.
    :param direction: ``+1`` if the claim is S > M, ``-1`` if S < M.
    :returns: ``estimator``, ``n_seeds``, ``paired``, ``s_value``, ``m_value`` (means over the seeds used),
        ``estimate``, ``ci_low``, ``ci_high`` (``None`` without an interval), ``per_seed`` and ``verdict``.
    """
    s = {seed: float(v) for seed, v in s_values.items() if v is not None and math.isfinite(v)}
    m = {seed: float(v) for seed, v in m_values.items() if v is not None and math.isfinite(v)}
    common = sorted(set(s) & set(m))
    if kind == "relative":
        common = [seed for seed in common if m[seed] != 0.0]
    result: dict[str, Any] = {"estimator": "", "n_seeds": 0, "paired": False, "s_value": None, "m_value": None,
                              "estimate": None, "ci_low": None, "ci_high": None, "per_seed": {}}
    interval = None
    if len(common) >= 2 or (common and (len(s) < 2 or len(m) < 2)):
        if kind == "difference":
            per_seed = {seed: 100.0 * (s[seed] - m[seed]) for seed in common}
            result["estimator"] = "mean over seeds of (S − M), paired t interval"
        else:
            per_seed = {seed: 100.0 * (s[seed] - m[seed]) / abs(m[seed]) for seed in common}
            result["estimator"] = "mean over seeds of (S − M)/|M|, paired t interval"
        result.update(n_seeds=len(common), paired=True, per_seed=per_seed,
                      s_value=_mean(s[x] for x in common), m_value=_mean(m[x] for x in common),
                      estimate=_mean(per_seed.values()))
        ci = t_interval(list(per_seed.values()))
        if ci is not None:
            interval = (ci[1], ci[2])
    elif len(s) >= 2 and len(m) >= 2:
        s_list, m_list = list(s.values()), list(m.values())
        result.update(n_seeds=min(len(s), len(m)), paired=False, s_value=_mean(s_list), m_value=_mean(m_list))
        if kind == "difference":
            ci = welch_interval(s_list, m_list)
            result["estimator"] = "difference of means (S − M), Welch t interval (unpaired seeds)"
            if ci is not None:
                result["estimate"] = 100.0 * ci[0]
                interval = (100.0 * ci[1], 100.0 * ci[2])
        else:
            def ratio(a, b):
                mb = float(b.mean())
                return 100.0 * (float(a.mean()) - mb) / abs(mb) if mb != 0 else math.nan
            ci = bootstrap_interval(s_list, m_list, ratio)
            result["estimator"] = ("(mean S − mean M)/|mean M|, percentile bootstrap over seeds "
                                   "(unpaired seeds, fixed RNG seed)")
            if ci is not None:
                result["estimate"] = ci[0]
                interval = (ci[1], ci[2])
    else:
        result.update(n_seeds=min(len(s), len(m)), s_value=_mean(s.values()), m_value=_mean(m.values()))
        result["estimator"] = "none (too few seeds)"
    if interval is not None:
        result["ci_low"], result["ci_high"] = interval
    result["verdict"] = _verdict(interval, direction)
    return result


def _paper_claim_value(paper: Mapping, speed: float, claim: Claim) -> tuple[float | None, float | None,
                                                                                float | None]:
    """(estimate, S mean, M mean) of a claim recomputed from the paper's tables at ``speed``."""
    paper_source = {name: psrc for name, _, psrc in METRICS}[claim.metric]
    s_vals: dict[int, float | None] = {}
    m_vals: dict[int, float | None] = {}
    for (p_speed, algorithm, seed), row in paper.items():
        if p_speed != speed:
            continue
        target = s_vals if algorithm == "S-MADDPG" else m_vals if algorithm == "MADDPG" else None
        if target is not None:
            target[seed] = _paper_metric(row, paper_source)
    if not s_vals or not m_vals:
        return None, None, None
    result = evaluate_claim(s_vals, m_vals, claim.kind, claim.direction)
    return result["estimate"], result["s_value"], result["m_value"]


# --------------------------------------------------------------------------------------------- formatting

def _fmt_speed(speed: float) -> str:
    return f"{speed:g}"


def _num(value: float | None, digits: int = 2, unit: str = "") -> str:
    return DASH if value is None else f"{value:.{digits}f}{unit}"


def _count(value: float | None) -> str:
    if value is None:
        return DASH
    return f"{value:g}" if float(value).is_integer() else f"{value:.1f}"


def _csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return lines


# --------------------------------------------------------------------------------------------- computing

SCENARIO_TABLE_COLUMNS = ("scenario", "algorithm", "seed", "metric", "ours")
"""Columns of ``scenario_tables.csv``, the long-format numbers of the runs of scenarios other than the UAVs."""

Row = int | None
"""A table row: a seed, or ``None`` for the mean over the seeds (shown when there are several)."""


@dataclass(frozen=True)
class RewardCurve:
    """One panel of a reward-difference figure: ``|R_first − R_second|`` per round of one run."""

    rounds: list[int]
    diffs: list[float]
    late: tuple[int, int] | None  # first and last round of the late window, shaded
    mean: float | None  # the mean over all rounds, a dashed line


@dataclass
class PaperSection:
    """The UAV runs of one obstacle speed and algorithm: the paper's Tables 3–6 layout, Figure 2 and the claims.

    ``cells[(mode, row)][metric] = (ours, paper)`` for every metric of :data:`METRICS` and every row of
    ``rows`` (``None``: the means over the seeds); ``ours`` is ``None`` where that seed did not run in that mode.
    ``ran`` holds the (mode, seed) pairs that ran (the rows of ``report_tables.csv``); ``claims`` one record
    per claim with the columns of ``claims.csv``; ``curves[(seed, mode)]`` Figure 2's panels.
    """

    speed: float
    algo: str
    seeds: list[int]
    rows: list[Row]
    labels: dict[str, str]
    windows: tuple[str, str]
    rounds: list[int]  # the distinct round counts of the runs
    cells: dict[tuple[str, Row], dict[str, tuple[Any, Any]]]
    ran: list[tuple[str, int]]
    claims: list[dict[str, Any]]
    curves: dict[tuple[int, str], RewardCurve]


@dataclass
class ScenarioSection:
    """The runs of one scenario other than the UAVs and one algorithm: its tables and reward-difference figure.

    ``values[(mode, row)][metric]`` as :func:`_scenario_metrics` names them (empty where that seed did not run in
    that mode; row ``None``: the means over the seeds); ``ran`` and ``curves`` as in :class:`PaperSection`.
    """

    scenario: str
    algo: str
    description: str
    teams: tuple[str, str]
    facts: list[str]
    seeds: list[int]
    rows: list[Row]
    labels: dict[str, str]
    windows: tuple[str, str]
    values: dict[tuple[str, Row], dict[str, Any]]
    ran: list[tuple[str, int]]
    curves: dict[tuple[int, str], RewardCurve]


@dataclass
class ReportData:
    """Every number of a report, before any of it is written (:func:`compute_report`, :func:`render_report`).

    ``strength`` is ``None`` without UAV runs, else ``(tournaments, results)`` of
    :func:`selfplay.analysis.strength.strength_results`; ``figure3_runs`` the UAV run directories by
    (obstacle speed, mode), sorted by algorithm then seed, for a Figure 3 callback.
    """

    runs_dir: str
    runs: list[RunInfo]
    skipped: list[str]
    learners: str
    paper_sections: list[PaperSection]
    scenario_sections: list[ScenarioSection]
    figure3_runs: dict[tuple[float, str], list[Path]]
    strength: tuple[list[Path], list[dict[str, Any]]] | None
    head_to_head: list[Any] = field(default_factory=list)
    """The cells of ``head_to_head.csv`` (:func:`selfplay.analysis.head_to_head.summarize`), if the grid has one."""
    exploitability: list[dict[str, Any]] = field(default_factory=list)
    """The rows of ``exploit/exploitability.csv`` (:mod:`selfplay.analysis.exploit`), if the grid has one."""
    live_ratings: list[dict[str, Any]] = field(default_factory=list)
    """The rated UAV cells (:func:`selfplay.analysis.live_ratings.live_rating_results`)."""
    generations: list[dict[str, Any]] = field(default_factory=list)
    """The runs' cross-generation matrices (:func:`selfplay.analysis.generations.report_matrices`)."""

    @property
    def has_uav_runs(self) -> bool:
        return any(run.is_uav for run in self.runs)

    @property
    def has_other_runs(self) -> bool:
        return any(not run.is_uav for run in self.runs)


def _scenario_metrics(run: RunInfo) -> list[tuple[str, Any]]:
    """(metric, value) of one run of a scenario other than the UAVs, named with its teams and facts."""
    from selfplay.league.metrics import fact_columns, wins_key

    first, second = teams_of(run.rows[0])
    facts = fact_columns(run.rows[0])
    s = run.summary
    out: list[tuple[str, Any]] = [("rounds", s["rounds"])]
    for window in ("all", "late"):
        out += [(f"{first}_wins_{window}", s[window][wins_key(first)]),
                (f"{second}_wins_{window}", s[window][wins_key(second)]), (f"ties_{window}", s[window]["ties"])]
    out += [("conv_all", s["all"]["conversions"]), ("conv_late", s["late"]["conversions"]),
            ("conversion_share", s["conversion_share"]), ("optimal_reward", s["all"]["optimal_reward"]),
            ("avg_reward_diff_all", s["all"]["avg_reward_diff"]), ("avg_reward_diff_late", s["late"]["avg_reward_diff"]),
            (f"avg_{first}_reward_all", s["all"][f"avg_{first}_reward"]),
            (f"avg_{second}_reward_all", s["all"][f"avg_{second}_reward"])]
    for window in ("all", "late"):
        out += [(f"{fact}_{window}", s[window][fact]) for fact in facts]
    out += [("avg_train_time_s", s["all"]["avg_train_seconds"]), ("avg_eval_time_s", s["all"]["avg_eval_seconds"]),
            ("env_steps", s["all"]["env_steps"]), ("gradient_steps", s["all"]["gradient_steps"])]
    return out


def _window_label(runs: Iterable[RunInfo], window: str) -> str:
    bounds = {(r.summary["windows"][window]["first"], r.summary["windows"][window]["last"]) for r in runs}
    if len(bounds) == 1:
        first, last = next(iter(bounds))
        return f"{first}–{last}"
    return "1–R" if window == "all" else "last 40 %"


def _mean_of(values: Iterable[float | None]) -> float | None:
    """The mean of the values that are not ``None`` (``None`` if none is)."""
    return _mean(v for v in values if v is not None)


def _curve(run: RunInfo) -> RewardCurve:
    first, second = teams_of(run.rows[0])
    late = run.summary["windows"]["late"]
    return RewardCurve(rounds=[r["round"] for r in run.rows],
                       diffs=[abs(r[f"{first}_reward"] - r[f"{second}_reward"]) for r in run.rows],
                       late=None if late["first"] is None else (late["first"], late["last"]),
                       mean=run.summary["all"]["avg_reward_diff"])


def _claim_record(claim: Claim, section: PaperSection, paper: Mapping) -> dict[str, Any]:
    """One row of ``claims.csv``: the claim estimated from the section's seeds, beside the paper's value."""
    s_vals = {seed: section.cells[("semi-static", seed)][claim.metric][0] for seed in section.seeds}
    m_vals = {seed: section.cells[("simultaneous", seed)][claim.metric][0] for seed in section.seeds}
    result = evaluate_claim(s_vals, m_vals, claim.kind, claim.direction)
    from_tables, paper_s, paper_m = _paper_claim_value(paper, section.speed, claim)
    if section.speed == STATED_SPEED and claim.stated is not None:
        paper_value, paper_source = claim.stated, "paper text (§4, Tables 3–4)"
    elif from_tables is not None:
        paper_value, paper_source = from_tables, "recomputed from the paper's tables"
    else:
        paper_value, paper_source = None, ""
    contains = None
    if paper_value is not None and result["ci_low"] is not None:
        contains = result["ci_low"] <= paper_value <= result["ci_high"]
    scale = 100.0 if claim.kind == "difference" else 1.0
    m_lab, s_lab = section.labels["simultaneous"], section.labels["semi-static"]
    return {
        "obstacle_speed": section.speed, "comparison": f"{s_lab} vs {m_lab}", "claim": claim.key,
        "metric": claim.metric, "unit": "pp" if claim.kind == "difference" else "%",
        "direction": "S > M" if claim.direction > 0 else "S < M",
        "estimator": result["estimator"], "n_seeds": result["n_seeds"], "paired": result["paired"],
        "s_value": None if result["s_value"] is None else scale * result["s_value"],
        "m_value": None if result["m_value"] is None else scale * result["m_value"],
        "estimate": result["estimate"], "ci_low": result["ci_low"], "ci_high": result["ci_high"],
        "paper_value": paper_value, "paper_source": paper_source, "paper_from_tables": from_tables,
        "paper_s_value": None if paper_s is None else scale * paper_s,
        "paper_m_value": None if paper_m is None else scale * paper_m,
        "ci_contains_paper": contains, "verdict": result["verdict"], "text": claim.text,
    }


def _paper_section(speed: float, algo: str, by_mode: Mapping[str, Mapping[int, RunInfo]],
                   paper: Mapping) -> PaperSection:
    section_runs = [run for mode in by_mode.values() for run in mode.values()]
    seeds = sorted({run.seed for run in section_runs})
    rows: list[Row] = list(seeds) + ([None] if len(seeds) > 1 else [])
    cells: dict[tuple[str, Row], dict[str, tuple[Any, Any]]] = {}
    ran = []
    for mode in MODES:
        for seed in seeds:
            run = by_mode.get(mode, {}).get(seed)
            paper_row = paper.get((speed, _paper_label(mode), seed))  # only the UAV runs meet the paper's numbers
            cells[(mode, seed)] = {name: (getter(run.summary) if run is not None else None,
                                          _paper_metric(paper_row, source)) for name, getter, source in METRICS}
            if run is not None:
                ran.append((mode, seed))
        if len(seeds) > 1:
            cells[(mode, None)] = {name: (_mean_of(cells[(mode, seed)][name][0] for seed in seeds),
                                          _mean_of(cells[(mode, seed)][name][1] for seed in seeds))
                                   for name, _, _ in METRICS}
    section = PaperSection(
        speed=speed, algo=algo, seeds=seeds, rows=rows, labels={mode: algorithm_label(algo, mode) for mode in MODES},
        windows=(_window_label(section_runs, "all"), _window_label(section_runs, "late")),
        rounds=sorted({run.summary["rounds"] for run in section_runs}), cells=cells, ran=ran, claims=[],
        curves={(seed, mode): _curve(run) for mode, by_seed in by_mode.items() for seed, run in by_seed.items()})
    section.claims = [_claim_record(claim, section, paper) for claim in CLAIMS]
    return section


def _scenario_section(name: str, algo: str, by_mode: Mapping[str, Mapping[int, RunInfo]]) -> ScenarioSection:
    from selfplay import scenarios
    from selfplay.league.metrics import fact_columns

    section_runs = [run for mode in by_mode.values() for run in mode.values()]
    seeds = sorted({run.seed for run in section_runs})
    try:
        description = scenarios.get(name).description
    except ValueError:
        description = ""
    values: dict[tuple[str, Row], dict[str, Any]] = {}
    ran = []
    for mode in MODES:
        for seed in seeds:
            run = by_mode.get(mode, {}).get(seed)
            values[(mode, seed)] = dict(_scenario_metrics(run)) if run is not None else {}
            if run is not None:
                ran.append((mode, seed))
        if len(seeds) > 1:
            metrics = dict.fromkeys(metric for seed in seeds for metric in values[(mode, seed)])
            values[(mode, None)] = {metric: _mean_of(values[(mode, seed)].get(metric) for seed in seeds)
                                    for metric in metrics}
    first_row = section_runs[0].rows[0]
    return ScenarioSection(
        scenario=name, algo=algo, description=description, teams=teams_of(first_row),
        facts=list(fact_columns(first_row)), seeds=seeds, rows=list(seeds) + ([None] if len(seeds) > 1 else []),
        labels={mode: algorithm_label(algo, mode) for mode in MODES},
        windows=(_window_label(section_runs, "all"), _window_label(section_runs, "late")), values=values, ran=ran,
        curves={(seed, mode): _curve(run) for mode, by_seed in by_mode.items() for seed, run in by_seed.items()})


def compute_report(runs_dir: str | os.PathLike[str], generations_episodes: int = 0) -> ReportData:
    """Load every run directory under ``runs_dir`` and compute what the report shows; writes nothing.

    The UAV runs are grouped by obstacle speed and algorithm (:class:`PaperSection`), the runs of other
    scenarios by scenario and algorithm (:class:`ScenarioSection`), each in sorted order. With
    ``generations_episodes`` > 0 each run's cross-generation matrix is played with that many games a cell (or
    read from ``RUN/generations``); a run whose matrix cannot be played is listed as skipped.

    :raises FileNotFoundError / NotADirectoryError: if ``runs_dir`` is not a directory.
    :raises ValueError: if no run directory could be loaded.
    """
    runs, skipped = find_runs(runs_dir)
    if not runs:
        detail = f" ({len(skipped)} skipped: {skipped[0]})" if skipped else ""
        raise ValueError(f"no run directories (config.json + rounds.csv) found under {runs_dir}{detail}")
    paper = load_paper_table()
    uav_runs = [run for run in runs if run.is_uav]
    grid: dict[float, dict[str, dict[str, dict[int, RunInfo]]]] = {}  # speed -> algo -> mode -> seed -> run
    for run in uav_runs:
        grid.setdefault(run.obstacle_speed, {}).setdefault(run.algo, {}).setdefault(run.mode, {})[run.seed] = run
    others: dict[str, dict[str, dict[str, dict[int, RunInfo]]]] = {}  # scenario -> algo -> mode -> seed -> run
    for run in runs:
        if not run.is_uav:
            others.setdefault(run.scenario, {}).setdefault(run.algo, {}).setdefault(run.mode, {})[run.seed] = run
    figure3_runs: dict[tuple[float, str], list[Path]] = {}
    for run in sorted(uav_runs, key=lambda r: (r.obstacle_speed, r.mode, r.algo, r.seed)):
        figure3_runs.setdefault((run.obstacle_speed, run.mode), []).append(run.path)
    generations, not_played = report_matrices(runs, runs_dir, generations_episodes)
    return ReportData(
        runs_dir=str(runs_dir), runs=runs, skipped=skipped + not_played, learners=_learners_line(runs),
        paper_sections=[_paper_section(speed, algo, grid[speed][algo], paper)
                        for speed in sorted(grid) for algo in sorted(grid[speed])],
        scenario_sections=[_scenario_section(name, algo, others[name][algo])
                           for name in sorted(others) for algo in sorted(others[name])],
        figure3_runs=figure3_runs, strength=strength_results(uav_runs, runs_dir) if uav_runs else None,
        head_to_head=summarize_head_to_head(read_head_to_head(Path(runs_dir) / "head_to_head.csv")),
        exploitability=read_exploitability(Path(runs_dir) / "exploit" / "exploitability.csv"),
        live_ratings=live_rating_results(uav_runs), generations=generations)


# --------------------------------------------------------------------------------------------- figures

def _figure2(curves: Mapping[tuple[int, str], RewardCurve], seeds: Sequence[int], algo: str, path: Path, *,
             title: str, ylabel: str = "|R_red − R_blue|") -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(11.0, max(2.4, 2.2 * len(seeds))), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(seeds), 2, squeeze=False, sharey="row")  # same scale for both modes of a seed
    for row, seed in enumerate(seeds):
        for col, mode in enumerate(MODES):
            ax = axes[row][col]
            curve = curves.get((seed, mode))
            ax.set_title(f"{algorithm_label(algo, mode)} (seed {seed})", fontsize=9)
            if curve is None:
                ax.text(0.5, 0.5, "no run", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            ax.plot(curve.rounds, curve.diffs, color="tab:blue" if col == 0 else "tab:red", lw=1.2,
                    marker="o" if len(curve.rounds) <= 30 else None, ms=3)
            if curve.late is not None:
                ax.axvspan(curve.late[0] - 0.5, curve.late[1] + 0.5, color="0.9", zorder=0,
                           label=f"rounds {curve.late[0]}–{curve.late[1]}")
            if curve.mean is not None:
                ax.axhline(curve.mean, color="0.4", lw=0.8, ls="--", label=f"mean {curve.mean:.1f}")
            ax.set_xlim(0.5, max(curve.rounds) + 0.5)
            ax.set_ylim(bottom=0)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.legend(fontsize=7, loc="upper right", framealpha=0.6)
            if row == len(seeds) - 1:
                ax.set_xlabel("round")
            if col == 0:
                ax.set_ylabel(ylabel)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)


# --------------------------------------------------------------------------------------------- rendering

def _header_md(data: ReportData) -> list[str]:
    if data.has_uav_runs:
        return [
            "# Semi-static self-play: our runs beside the paper",
            "",
            f"{len(data.runs)} run(s) found under `{data.runs_dir}`; metrics recomputed from each `rounds.csv`. "
            "Cells read **ours (paper)**; the paper's numbers (Deng, Dong, Ding 2024, Tables 3–6) are for rounds "
            "1–100 and 61–100 and are matched by obstacle speed, algorithm and seed; "
            f"`{DASH}` = not available. MADDPG = `simultaneous` mode (both teams train every round), S-MADDPG = "
            "`semi-static` (only the loser of the last evaluation trains). Wins are shown as R/B "
            "(a third number counts ties when there were any).",
            "",
            data.learners,
            "",
        ]
    return [
        "# Semi-static self-play: league runs",
        "",
        f"{len(data.runs)} run(s) found under `{data.runs_dir}`; metrics recomputed from each `rounds.csv`. "
        "MADDPG = `simultaneous` mode (both teams train every round), S-MADDPG = `semi-static` (only the "
        f"loser of the last evaluation trains). `{DASH}` = not available.",
        "",
        data.learners,
        "",
    ]


def _paper_tables_md(section: PaperSection) -> list[str]:
    """The section's heading and its Tables 3/5 and 4/6 layouts, cells ``ours (paper)``."""
    speed, cells = section.speed, section.cells
    m_lab, s_lab = section.labels["simultaneous"], section.labels["semi-static"]
    w_all, w_late = section.windows
    mixed_rounds = len(section.rounds) > 1
    md = [f"## Obstacle max speed {_fmt_speed(speed)} m/s — {m_lab} vs {s_lab}", ""]
    if section.algo != "maddpg":
        md += [f"Our runs use `{section.algo}`; the paper's columns are its MADDPG / S-MADDPG numbers.", ""]
    if section.rounds != [PAPER_ROUNDS]:
        md += [f"Our runs have {', '.join(map(str, section.rounds))} round(s) (the paper: 100), so the "
               f"windows are {w_all} and {w_late} (the last 40 %); counts are not directly comparable "
               "with the paper's.", ""]

    def wins(mode: str, row: Row, window: str) -> str:
        cell = cells[(mode, row)]
        r, b, t = cell[f"r_wins_{window}"], cell[f"b_wins_{window}"], cell[f"ties_{window}"]
        ours = DASH if r[0] is None else f"{_count(r[0])}/{_count(b[0])}" + (f"/{_count(t[0])}" if t[0] else "")
        theirs = DASH if r[1] is None else f"{_count(r[1])}/{_count(b[1])}"
        return f"{ours} ({theirs})"

    def pair(mode: str, row: Row, name: str, fmt: Callable[[Any], str]) -> str:
        ours, theirs = cells[(mode, row)][name]
        return f"{fmt(ours)} ({fmt(theirs)})"

    header = ["Seed"]
    for what in (f"R/B wins {w_all}", f"R/B wins {w_late}", f"Conversions {w_all}", f"Conversions {w_late}",
                 "Conversion share"):
        header += [f"{what} {m_lab}", f"{what} {s_lab}"]
    if mixed_rounds:
        header.append("Rounds (M/S)")
    body = []
    for row in section.rows:
        line = ["mean" if row is None else str(row)]
        for window in ("all", "late"):
            line += [wins(mode, row, window) for mode in MODES]
        for name in ("conv_all", "conv_late"):
            line += [pair(mode, row, name, _count) for mode in MODES]
        line += [pair(mode, row, "conversion_share", lambda v: _num(None if v is None else 100 * v, 1, " %"))
                 for mode in MODES]
        if mixed_rounds:
            line.append("/".join(_count(cells[(mode, row)]["rounds"][0]) if row is not None else DASH
                                 for mode in MODES))
        body.append(line)
    table_no = "3" if speed == STATED_SPEED else "5" if speed == 0.1 else "3/5"
    md += [f"### Win–lose relationship (paper Table {table_no} layout)", ""] + _md_table(header, body) + [""]

    header = ["Seed"]
    for what in (f"Optimal reward {w_all}", f"Avg reward difference {w_all}", f"Avg reward difference {w_late}",
                 f"Avg training time {w_all}", f"Avg evaluation time {w_all}"):
        header += [f"{what} {m_lab}", f"{what} {s_lab}"]
    body = []
    for row in section.rows:
        line = ["mean" if row is None else str(row)]
        for name, fmt in (("optimal_reward", _num), ("avg_reward_diff_all", _num), ("avg_reward_diff_late", _num),
                          ("avg_train_time_s", lambda v: _num(v, 2, " s")),
                          ("avg_eval_time_s", lambda v: _num(v, 2, " s"))):
            line += [pair(mode, row, name, fmt) for mode in MODES]
        body.append(line)
    table_no = "4" if speed == STATED_SPEED else "6" if speed == 0.1 else "4/6"
    md += [f"### Optimal reward, reward difference, training time (paper Table {table_no} layout)", ""]
    return md + _md_table(header, body) + [""]


def _claims_md(section: PaperSection) -> list[str]:
    m_lab, s_lab = section.labels["simultaneous"], section.labels["semi-static"]
    md = [f"### Headline claims ({s_lab} vs {m_lab}, obstacle speed {_fmt_speed(section.speed)} m/s)", ""]
    rows = []
    for record in section.claims:
        unit, paper_value, from_tables = record["unit"], record["paper_value"], record["paper_from_tables"]
        ci = DASH if record["ci_low"] is None else f"[{record['ci_low']:+.2f}, {record['ci_high']:+.2f}] {unit}"
        if unit == "pp":
            ours_txt = (f"{_num(record['s_value'], 2, ' %')} vs {_num(record['m_value'], 2, ' %')}; "
                        f"Δ = {_num(record['estimate'], 2, ' pp')}")
            paper_txt = (f"{_num(record['paper_s_value'], 2, ' %')} vs "
                         f"{_num(record['paper_m_value'], 2, ' %')}; Δ = {_num(paper_value, 2, ' pp')}")
        else:
            ours_txt = DASH if record["estimate"] is None else f"{record['estimate']:+.2f} %"
            paper_txt = DASH if paper_value is None else f"{paper_value:+.2f} %"
        if paper_value is not None and from_tables is not None and abs(paper_value - from_tables) > 0.05:
            paper_txt += f" (its tables give {from_tables:+.2f} {unit})"
        seeds_txt = str(record["n_seeds"]) + (" paired" if record["paired"] else "")
        contains = record["ci_contains_paper"]
        holds = DASH if contains is None else ("yes" if contains else "no")
        rows.append([record["text"], ours_txt, ci, seeds_txt, paper_txt, holds, f"**{record['verdict']}**"])
    return md + _md_table(["Claim", "Ours", "95 % CI", "Seeds", "Paper", "CI holds paper's value", "Verdict"],
                          rows) + [""]


def _scenario_tables_md(section: ScenarioSection) -> list[str]:
    """The section's heading, its win–lose table and its rewards / facts / time table (no paper numbers)."""
    name, values = section.scenario, section.values
    first, second = section.teams
    facts = section.facts
    m_lab, s_lab = section.labels["simultaneous"], section.labels["semi-static"]
    w_all, w_late = section.windows
    md = [f"## Scenario `{name}` — {m_lab} vs {s_lab}", ""]
    md += [(f"{section.description}. " if section.description else "") + f"Teams: `{first}` (first) and "
           f"`{second}` (second). Windows {w_all} and {w_late} (the last 40 %). The paper's numbers concern the "
           "UAV confrontation and are not shown.", ""]

    def wins(mode: str, row: Row, window: str) -> str:
        a, b, t = (values[(mode, row)].get(f"{team}_{window}") for team in (f"{first}_wins", f"{second}_wins",
                                                                               "ties"))
        return DASH if a is None else f"{_count(a)}/{_count(b)}" + (f"/{_count(t)}" if t else "")

    header = ["Seed"]
    for what in (f"{first}/{second} wins {w_all}", f"{first}/{second} wins {w_late}", f"Conversions {w_all}",
                 f"Conversions {w_late}", "Conversion share"):
        header += [f"{what} {m_lab}", f"{what} {s_lab}"]
    body = []
    for row in section.rows:
        line = ["mean" if row is None else str(row)]
        for window in ("all", "late"):
            line += [wins(mode, row, window) for mode in MODES]
        for metric in ("conv_all", "conv_late"):
            line += [_count(values[(mode, row)].get(metric)) for mode in MODES]
        line += [_num(None if (share := values[(mode, row)].get("conversion_share")) is None else 100 * share, 1, " %")
                 for mode in MODES]
        body.append(line)
    md += ["### Win–lose relationship", ""] + _md_table(header, body) + [""]

    columns = [("optimal_reward", f"Optimal reward {w_all}", _num),
               ("avg_reward_diff_all", f"Avg reward difference {w_all}", _num),
               ("avg_reward_diff_late", f"Avg reward difference {w_late}", _num),
               (f"avg_{first}_reward_all", f"Avg {first} reward {w_all}", _num),
               (f"avg_{second}_reward_all", f"Avg {second} reward {w_all}", _num),
               *[(f"{fact}_all", f"{fact} {w_all} (total)", _count) for fact in facts],
               *[(f"{fact}_late", f"{fact} {w_late} (total)", _count) for fact in facts],
               ("avg_train_time_s", f"Avg training time {w_all}", lambda v: _num(v, 2, " s")),
               ("avg_eval_time_s", f"Avg evaluation time {w_all}", lambda v: _num(v, 2, " s"))]
    header = ["Seed"] + [f"{title} {lab}" for _, title, _ in columns for lab in (m_lab, s_lab)]
    body = [["mean" if row is None else str(row)]
            + [fmt(values[(mode, row)].get(metric)) for metric, _, fmt in columns for mode in MODES]
            for row in section.rows]
    md += [f"### Rewards, {', '.join(facts) + ', ' if facts else ''}training time", ""]
    return md + _md_table(header, body) + [""]


def _notes_md(data: ReportData) -> list[str]:
    md = ["## Definitions and notes", ""]
    if data.has_uav_runs:
        md += [
            "* Windows: *all* = rounds 1..R; *late* = the last 40 %, rounds r > floor(0.6 R) (61–100 for R = 100).",
            "* R/B wins: rounds whose evaluation red / blue won; a tie counts for neither.",
            "* Win–lose conversion: a round r > the window's first round whose winner differs from round r − 1's; "
            "a tie is an outcome of its own (red → tie is a conversion, tie → tie is not). Conversion share = "
            "conversions(late) / conversions(all).",
            "* Optimal reward: the highest team cumulative reward of either team in any round. Average reward "
            "difference: mean of |R_red − R_blue| over the window. Training time: mean wall seconds per round spent "
            "training (evaluation apart). The paper's times are from an RTX 2060 + i7-9750H; compare ratios only.",
            "* Claims: the paper's stated numbers are means over its seeds of per-seed values, and its tables "
            "reproduce them that way (43.16 % / 35.57 %, −40.43 %, −46.61 %, +8.43 %), so we estimate each claim "
            "as the mean over seeds of the per-seed relative change (S − M)/|M| (rewards are negative: dividing by "
            "|M| makes a less negative S a positive change), or of the share difference S − M in percentage "
            "points. 95 % CI: t interval on the paired per-seed values; with unpaired seeds a Welch interval "
            "(shares) or a percentile bootstrap of (mean S − mean M)/|mean M| with a fixed RNG seed. Verdict: "
            "*supported* if the CI lies on the claimed side of 0, *not supported* if on the other side, "
            "otherwise inconclusive.",
            "* Paper inconsistencies: its text says S-MADDPG's share is \"8.59 % higher\", but 43.16 − 35.57 = 7.59 "
            "percentage points. Its −34.18 % (reward difference, rounds 1–100) is not what Table 4 gives "
            "(−11.57 % by the same estimator); it is reproduced if MADDPG seed 8's 63.92 is read as 163.92, so that "
            "cell is probably a typo. Table 6's 365.022 (MADDPG seed 16) is kept as printed.",
        ]
    if data.has_other_runs:
        md += ["* Windows: *all* = rounds 1..R; *late* = the last 40 %, rounds r > floor(0.6 R)."]
        for first, second in sorted({section.teams for section in data.scenario_sections}):
            md += [f"* {first}/{second} wins: rounds whose evaluation `{first}` / `{second}` won (the higher team "
                   "cumulative reward); a tie counts for neither. Average reward difference: mean of "
                   f"|R_{first} − R_{second}| over the window."]
        md += ["* Win–lose conversion: a round r > the window's first round whose winner differs from round "
               "r − 1's; a tie is an outcome of its own. Conversion share = conversions(late) / conversions(all). "
               "Optimal reward: the highest team cumulative reward of either team in any round.",
               "* Scenario facts (e.g. `touches`): the scenario's per-episode counts summed over each round's "
               "evaluation episodes, totalled over the window. Training time: mean wall seconds per round spent "
               "training (evaluation apart).",
               "* Tournament ratings of these runs: `python -m selfplay.analysis.ratings RUN ...` writes "
               "`ratings.csv` / `winrate.csv` (docs/guide.md)."]
    notes = [f"At obstacle speed {_fmt_speed(section.speed)} m/s the paper states no numbers; its column shows the "
             "same estimator applied to its tables (if it has that speed)."
             for section in data.paper_sections if section.speed != STATED_SPEED]
    md += [f"* {note}" for note in dict.fromkeys(notes)]
    if data.skipped:
        md += ["", "## Skipped folders", ""] + [f"* {line}" for line in data.skipped]
    return md


def _figure3(data: ReportData, out: Path,
             callback: Callable[[dict[tuple[float, str], list[Path]], Path], Any] | None) -> list[str]:
    if callback is None or not data.has_uav_runs:
        return []
    made = callback(data.figure3_runs, out)
    if made is None:
        return []
    if isinstance(made, (str, os.PathLike)):
        return [str(made)]
    return [str(p) for p in made]


def render_report(data: ReportData, out_dir: str | os.PathLike[str] | None = None,
                  figure3_callback: Callable[[dict[tuple[float, str], list[Path]], Path], Any] | None = None,
                  ) -> dict[str, Any]:
    """Write ``data`` into ``out_dir`` (created if missing; default ``data.runs_dir``): ``report.md``, its CSVs
    and figures. Arguments and result as :func:`write_report`'s."""
    out = Path(data.runs_dir if out_dir is None else out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = _header_md(data)
    figures: list[str] = []
    for section in data.paper_sections:
        md += _paper_tables_md(section)
        suffix = "" if section.algo == "maddpg" else f"_{section.algo}"
        speed = _fmt_speed(section.speed)
        path = out / f"fig_reward_difference_speed{speed}{suffix}.png"
        _figure2(section.curves, section.seeds, section.algo, path,
                 title=f"Figure 2: team reward difference per round, obstacle max speed {speed} m/s")
        figures.append(str(path))
        md += [f"![Figure 2, speed {speed}]({path.name})", ""]
        md += _claims_md(section)
    for section in data.scenario_sections:
        md += _scenario_tables_md(section)
        suffix = "" if section.algo == "maddpg" else f"_{section.algo}"
        path = out / f"fig_reward_difference_{section.scenario}{suffix}.png"
        first, second = section.teams
        _figure2(section.curves, section.seeds, section.algo, path, ylabel=f"|R_{first} − R_{second}|",
                 title=f"{section.scenario}: team reward difference per round")
        figures.append(str(path))
        md += [f"![Reward difference, {section.scenario}]({path.name})", ""]
    figure3 = _figure3(data, out, figure3_callback)
    for path in figure3:
        md += [f"![Figure 3]({os.path.relpath(path, out)})", ""]
    strength_rows: list[list[str]] = []
    if data.strength is not None:  # the Strength section reads red/blue tournament ratings
        strength_md, strength_rows = render_strength(*data.strength, data.runs_dir)
        md += strength_md
    md += render_live_ratings(data.live_ratings)
    head_md, head_figures = render_head_to_head(data.head_to_head, out)
    md += head_md
    md += render_exploitability(data.exploitability)
    figures += head_figures
    generations_md, generations_figures = render_generations(data.generations, out)
    md += generations_md
    figures += generations_figures
    md += _notes_md(data)
    md.append("")

    report_md = out / "report.md"
    report_md.write_text("\n".join(md), encoding="utf-8")
    tables_csv = out / "report_tables.csv"
    _write_csv(tables_csv, ["obstacle_speed", "algorithm", "seed", "metric", "ours", "paper"],
               [[_fmt_speed(section.speed), section.labels[mode], str(seed), name, _csv_value(ours),
                 _csv_value(theirs)]
                for section in data.paper_sections for mode, seed in section.ran
                for name, (ours, theirs) in section.cells[(mode, seed)].items()])
    scenario_rows = [[section.scenario, section.labels[mode], str(seed), metric, _csv_value(value)]
                     for section in data.scenario_sections for mode, seed in section.ran
                     for metric, value in section.values[(mode, seed)].items()]
    scenario_csv = None
    if scenario_rows:
        scenario_csv = out / "scenario_tables.csv"
        _write_csv(scenario_csv, list(SCENARIO_TABLE_COLUMNS), scenario_rows)
    strength_csv = None
    if strength_rows:
        strength_csv = out / "strength.csv"
        _write_csv(strength_csv, list(STRENGTH_COLUMNS), strength_rows)
    claims = [record for section in data.paper_sections for record in section.claims]
    claims_csv = out / "claims.csv"
    _write_csv(claims_csv, list(CLAIM_COLUMNS), [[_csv_value(record[c]) for c in CLAIM_COLUMNS] for record in claims])
    return {
        "report_md": str(report_md),
        "report_tables_csv": str(tables_csv),
        "claims_csv": str(claims_csv),
        "strength_csv": None if strength_csv is None else str(strength_csv),
        "scenario_tables_csv": None if scenario_csv is None else str(scenario_csv),
        "figures": figures,
        "figure3": figure3,
        "runs": [str(run.path) for run in data.runs],
        "skipped": data.skipped,
        "claims": claims,
    }


def write_report(runs_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None,
                 figure3_callback: Callable[[dict[tuple[float, str], list[Path]], Path], Any] | None = None,
                 generations_episodes: int = 0) -> dict[str, Any]:
    """Scan ``runs_dir`` for run directories and write the report files into ``out_dir``
    (:func:`compute_report`, then :func:`render_report`).

    :param runs_dir: folder searched recursively for run directories (``config.json`` + ``rounds.csv``).
    :param out_dir: where to write (created if missing); default ``runs_dir``.
    :param figure3_callback: if given, called as ``figure3_callback(run_dirs_grouped, out_dir)`` after the
        figures of the report are written, with ``run_dirs_grouped = {(obstacle_speed, mode): [run_dir, ...]}``
        (paths sorted by algo, then seed) and ``out_dir`` a :class:`~pathlib.Path`. Whatever path(s) it returns
        are listed under ``"figure3"`` in the result.
    :param generations_episodes: games a cell of each run's cross-generation matrix (0: no such section).
    :returns: ``{"report_md", "report_tables_csv", "claims_csv": str paths, "strength_csv",
        "scenario_tables_csv": str paths or None, "figures": [str], "figure3": [str], "runs": [str],
        "skipped": [str], "claims": [dict]}`` (each claim dict has the columns of ``claims.csv``).
    :raises FileNotFoundError / NotADirectoryError: if ``runs_dir`` is not a directory.
    :raises ValueError: if no run directory could be loaded.
    """
    return render_report(compute_report(runs_dir, generations_episodes), out_dir, figure3_callback)


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[str]]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    path.write_text(buffer.getvalue(), encoding="utf-8")


# --------------------------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m selfplay.analysis.report",
        description="Compare league runs with the paper's Tables 3-6, claims and Figure 2.")
    parser.add_argument("runs_dir", metavar="RUNS_DIR", help="folder searched recursively for run directories")
    parser.add_argument("--out", metavar="DIR", default=None, help="output folder (default: RUNS_DIR)")
    parser.add_argument("--generations-episodes", metavar="E", type=_episodes, default=2,
                        help="games a cell of each run's cross-generation matrix (default 2; 0: no such section)")
    return parser


def _episodes(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m selfplay.analysis.report RUNS_DIR [--out DIR] [--generations-episodes E]``;
    returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = write_report(args.runs_dir, args.out, generations_episodes=args.generations_episodes)
    except (OSError, ValueError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    for line in result["skipped"]:
        print(f"{parser.prog}: skipped {line}", file=sys.stderr)
    print(result["report_md"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
