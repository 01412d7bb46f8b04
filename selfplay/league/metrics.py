"""Per-run metrics of a league run (docs/environment.md#metrics); their intervals are :mod:`selfplay.measure.intervals`.

A run directory holds ``rounds.csv``, one row per round::

    round,red_reward,blue_reward,winner,trained,train_seconds,eval_seconds,env_steps,gradient_steps,
    red_kills,blue_kills,red_arrivals,blue_arrivals

That is the UAV scenario's. For any scenario with teams ``(a, b)`` the columns are ``round``, ``a_reward``,
``b_reward``, ``winner`` (``a``, ``b`` or ``tie``), ``trained`` (``a+b``, ``a``, ``b``), the timing and step
columns, then the scenario's fact columns (numbers; ``touches`` for ``mpe2_simple_tag``). The teams are read
from the header (the two ``*_reward`` columns, in order), so every function here works on any scenario's rows.

:func:`read_rounds` parses it into typed rows, :func:`window_rounds` gives the two windows of the paper,
:func:`compute_metrics` the metrics of one window and :func:`summarize` everything the league writes to
``summary.json``.

Windows
-------
``"all"`` is rounds 1..R. ``"late"`` is the last 40 % of the rounds: rounds ``r > floor(0.6 R)``, i.e.
``floor(0.6 R) + 1 .. R`` (integer arithmetic, ``3 R // 5``). For the paper's R = 100 that is 61..100, its
"61–100" window; for R = 3 it is 2..3, for R = 1 it is 1..1.

Metric definitions (per window)
-------------------------------
* ``r_wins`` / ``b_wins`` / ``ties``: rounds whose evaluation red / blue won / nobody won (a tie counts for
  neither team). Other teams: ``<team>_wins``; likewise ``avg_<team>_reward``, ``<team>_trained_rounds``,
  and the totals of the scenario's fact columns (the UAVs: kills and arrivals).
* ``conversions``: rounds ``r`` of the window with ``r > first round of the window`` whose winner differs
  from round ``r - 1``'s. The first round of a window is never a conversion, so the late window does not
  count the change from round 60 to 61. A tie is an outcome of its own: red → tie, tie → blue and
  red → blue are conversions, tie → tie is not.
* ``optimal_reward``: the highest team cumulative reward of either team in any round of the window (rewards
  are usually negative: the least negative one).
* ``avg_reward_diff``: mean over the window of ``|R_red - R_blue|``.
* ``avg_train_seconds`` / ``avg_eval_seconds``: mean wall seconds per round spent training / evaluating.
* ``env_steps`` / ``gradient_steps``: totals over the window.

Averages of an empty window are ``None``. Every value is a plain ``int``, ``float``, ``str`` or ``None``
so the result goes straight into :func:`json.dumps`.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, TypedDict

import numpy as np

__all__ = [
    "ROUNDS_COLUMNS",
    "WINNERS",
    "RoundRecord",
    "read_rounds",
    "window_rounds",
    "compute_metrics",
    "summarize",
]

ROUNDS_COLUMNS: tuple[str, ...] = (
    "round", "red_reward", "blue_reward", "winner", "trained", "train_seconds", "eval_seconds",
    "env_steps", "gradient_steps", "red_kills", "blue_kills", "red_arrivals", "blue_arrivals",
)
"""Columns of ``rounds.csv``, in the order the league writes them."""

WINNERS: frozenset[str] = frozenset({"red", "blue", "tie"})
"""Legal values of the ``winner`` column (UAV teams)."""

UAV_TEAMS: tuple[str, str] = ("red", "blue")
UAV_FACTS: tuple[str, ...] = ("red_kills", "blue_kills", "red_arrivals", "blue_arrivals")
BASE_COLUMNS: tuple[str, ...] = ("round", "winner", "trained", "train_seconds", "eval_seconds", "env_steps",
                                 "gradient_steps")
"""The columns every scenario's ``rounds.csv`` has besides ``<team>_reward`` and its fact columns."""


def teams_of(columns: Iterable[str]) -> tuple[str, str]:
    """The two teams of a ``rounds.csv`` header (or row keys): its ``*_reward`` columns, in order.

    :raises ValueError: unless there are exactly two.
    """
    teams = tuple(c[: -len("_reward")] for c in columns if c.endswith("_reward") and not c.startswith("avg_"))
    if len(teams) != 2:
        raise ValueError(f"rounds.csv needs exactly two <team>_reward columns, got {list(teams)}")
    return teams  # type: ignore[return-value]


def wins_key(team: str) -> str:
    """The metric key of a team's wins: docs/environment.md#metrics's ``r_wins`` / ``b_wins`` for the UAVs, else ``<team>_wins``."""
    return {"red": "r_wins", "blue": "b_wins"}.get(team, f"{team}_wins")


LEAGUE_TEAM_COLUMNS = ("reward", "opponents", "rating", "rating_sigma")
"""The league's own per-team columns of rounds.csv (``<team>_<column>``): never scenario facts."""


def fact_columns(columns: Iterable[str]) -> tuple[str, ...]:
    """The scenario fact columns of a header or row: for the UAVs their kills and arrivals (rows without them
    count 0; other extra columns stay text), for other teams every column that is not a base or reward column."""
    columns = list(columns)
    teams = teams_of(columns)
    if teams == UAV_TEAMS:
        return UAV_FACTS
    own = {*BASE_COLUMNS, *(f"{t}_{column}" for t in teams for column in LEAGUE_TEAM_COLUMNS)}
    return tuple(c for c in columns if c not in own)

_INT_COLUMNS = ("round", "env_steps", "gradient_steps", "red_kills", "blue_kills", "red_arrivals",
                "blue_arrivals")
_FLOAT_COLUMNS = ("red_reward", "blue_reward", "train_seconds", "eval_seconds")
LATE_FRACTION_NUM, LATE_FRACTION_DEN = 3, 5  # the late window starts after floor(3/5 R) rounds


class RoundRecord(TypedDict):
    """One typed row of ``rounds.csv``."""

    round: int
    red_reward: float
    blue_reward: float
    winner: str
    trained: str
    train_seconds: float
    eval_seconds: float
    env_steps: int
    gradient_steps: int
    red_kills: int
    blue_kills: int
    red_arrivals: int
    blue_arrivals: int


# --------------------------------------------------------------------------------------------- reading

def _parse_int(text: str, column: str, line: int) -> int:
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"rounds.csv line {line}: column {column!r} is not an integer: {text!r}") from None
    if not math.isfinite(value) or value != int(value):
        raise ValueError(f"rounds.csv line {line}: column {column!r} is not an integer: {text!r}")
    return int(value)


def _parse_float(text: str, column: str, line: int) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise ValueError(f"rounds.csv line {line}: column {column!r} is not a number: {text!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"rounds.csv line {line}: column {column!r} is not finite: {text!r}")
    return value


def read_rounds(path: str | os.PathLike[str]) -> list[RoundRecord]:
    """Read a league ``rounds.csv`` into typed rows sorted by round.

    :param path: the CSV file (or a run directory holding ``rounds.csv``).
    :returns: one :class:`RoundRecord` (a plain ``dict``) per round; extra columns are kept as strings.
    :raises FileNotFoundError: if the file does not exist.
    :raises ValueError: on a missing column, a value that does not parse, a non-finite number, an unknown
        ``winner``/``trained`` value, or round numbers that are not exactly ``1..R``.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "rounds.csv")
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        header = reader.fieldnames or []
        try:
            teams = teams_of(header)
        except ValueError as exc:
            raise ValueError(f"{path}: rounds.csv lacks its columns: {exc}") from None
        required = ROUNDS_COLUMNS if teams == UAV_TEAMS else (*BASE_COLUMNS, *(f"{t}_reward" for t in teams))
        missing = [c for c in required if c not in header]
        if missing:
            raise ValueError(f"{path}: rounds.csv lacks column(s) {', '.join(missing)}")
        int_columns = set(_INT_COLUMNS)
        float_columns = {*_FLOAT_COLUMNS, *(f"{t}_reward" for t in teams)}
        numeric_facts = set() if teams == UAV_TEAMS else set(fact_columns(header))
        winners = {*teams, "tie"}
        trained_values = {"", teams[0], teams[1], f"{teams[0]}+{teams[1]}"}
        rows: list[dict[str, Any]] = []
        for line, raw in enumerate(reader, start=2):
            if None in raw:
                raise ValueError(f"{path} line {line}: more fields than the header has")
            row: dict[str, Any] = {}
            for column, text in raw.items():
                text = "" if text is None else text
                if column in int_columns:
                    row[column] = _parse_int(text, column, line)
                elif column in float_columns:
                    row[column] = _parse_float(text, column, line)
                elif column in numeric_facts:
                    number = _parse_float(text, column, line)
                    row[column] = int(number) if number == int(number) else number
                else:
                    row[column] = text.strip()
            if row["winner"] not in winners:
                raise ValueError(f"{path} line {line}: winner must be {teams[0]}, {teams[1]} or tie, "
                                 f"got {row['winner']!r}")
            if row["trained"] not in trained_values:
                raise ValueError(f"{path} line {line}: trained must be {teams[0]}+{teams[1]}, {teams[0]}, "
                                 f"{teams[1]} or empty, got {row['trained']!r}")
            rows.append(row)
    rows.sort(key=lambda r: r["round"])
    numbers = [r["round"] for r in rows]
    if numbers != list(range(1, len(rows) + 1)):
        raise ValueError(f"{path}: rounds must be numbered 1..{len(rows)} without gaps or repeats")
    return rows  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------- windows

def window_rounds(n_rounds: int) -> dict[str, range]:
    """The two windows of a run of ``n_rounds`` rounds.

    ``"all"`` = rounds ``1..R``; ``"late"`` = the last 40 %: rounds ``r > floor(0.6 R)``
    (computed exactly as ``3 R // 5``). R = 100 gives 61..100, R = 10 gives 7..10, R = 3 gives 2..3,
    R = 1 gives 1..1 and R = 0 two empty ranges.

    :param n_rounds: number of rounds R (≥ 0).
    :returns: ``{"all": range(1, R + 1), "late": range(3 R // 5 + 1, R + 1)}``.
    """
    if isinstance(n_rounds, bool) or not isinstance(n_rounds, int) or n_rounds < 0:
        raise ValueError(f"n_rounds must be an int >= 0, got {n_rounds!r}")
    late_start = (LATE_FRACTION_NUM * n_rounds) // LATE_FRACTION_DEN + 1
    return {"all": range(1, n_rounds + 1), "late": range(late_start, n_rounds + 1)}


def _bounds(window: range) -> dict[str, int | None]:
    if len(window) == 0:
        return {"first": None, "last": None}
    return {"first": window[0], "last": window[-1]}


# --------------------------------------------------------------------------------------------- metrics

def _mean(values: Sequence[float]) -> float | None:
    return float(math.fsum(values) / len(values)) if values else None


def compute_metrics(rows: Iterable[Mapping[str, Any]], window: range | str = "all",
                    teams: tuple[str, str] | None = None) -> dict[str, Any]:
    """docs/environment.md#metrics metrics of the rounds of ``rows`` that fall in ``window``.

    :param rows: typed rounds (from :func:`read_rounds`); only ``round``, ``red_reward``, ``blue_reward``
        and ``winner`` are required, ``train_seconds``, ``eval_seconds``, ``env_steps``, ``gradient_steps``
        and the kill/arrival counts are used when present (missing ones count as 0).
    :param window: a ``range`` of round numbers, or ``"all"`` / ``"late"`` (resolved with
        :func:`window_rounds` on the number of rows).
    :returns: ``first_round``, ``last_round``, ``n_rounds``, ``r_wins``, ``b_wins``, ``ties``,
        ``conversions``, ``optimal_reward``, ``avg_reward_diff``, ``avg_red_reward``,
        ``avg_blue_reward``, ``avg_train_seconds``, ``avg_eval_seconds``, ``total_train_seconds``,
        ``total_eval_seconds``, ``env_steps``, ``gradient_steps``, ``red_trained_rounds``,
        ``blue_trained_rounds``, ``red_kills``, ``blue_kills``, ``red_arrivals``, ``blue_arrivals``.
        Conversions compare round ``r`` with round ``r - 1`` for every ``r > first round of the window``
        (a tie is an outcome of its own); averages are ``None`` for an empty window.
        Other scenarios' teams ``(a, b)`` give ``wins_key(a)``, ``avg_a_reward``, ``a_trained_rounds`` ...
        and the totals of their fact columns instead of the red/blue ones.
    :param teams: the two teams; ``None`` reads them from the rows' ``*_reward`` keys (red/blue for no rows).
    :raises ValueError: on repeated round numbers, an unknown window name or an unknown winner.
    """
    rows = list(rows)
    if teams is None:
        teams = teams_of(rows[0]) if rows else UAV_TEAMS
    facts = fact_columns(rows[0]) if rows else (UAV_FACTS if tuple(teams) == UAV_TEAMS else ())
    first_team, second_team = teams
    winners_allowed = {first_team, second_team, "tie"}
    by_round: dict[int, Mapping[str, Any]] = {}
    for row in rows:
        number = int(row["round"])
        if number in by_round:
            raise ValueError(f"round {number} appears twice")
        if row["winner"] not in winners_allowed:
            raise ValueError(f"round {number}: winner must be {first_team}, {second_team} or tie, "
                             f"got {row['winner']!r}")
        by_round[number] = row
    if isinstance(window, str):
        windows = window_rounds(len(rows))
        if window not in windows:
            raise ValueError(f"window must be 'all', 'late' or a range, got {window!r}")
        window = windows[window]
    selected = [by_round[r] for r in window if r in by_round]
    first = selected[0]["round"] if selected else None

    winners = [row["winner"] for row in selected]
    conversions = 0
    for row in selected:
        number = int(row["round"])
        previous = by_round.get(number - 1)
        if number > first and previous is not None and previous["winner"] != row["winner"]:
            conversions += 1

    red = [float(row[f"{first_team}_reward"]) for row in selected]
    blue = [float(row[f"{second_team}_reward"]) for row in selected]
    train = [float(row.get("train_seconds", 0.0)) for row in selected]
    evals = [float(row.get("eval_seconds", 0.0)) for row in selected]
    trained = [str(row.get("trained", "")).split("+") for row in selected]

    def total(column: str) -> int | float:
        values = [row.get(column, 0) for row in selected]
        if all(isinstance(v, (int, np.integer)) or float(v) == int(float(v)) for v in values):
            return int(sum(int(float(v)) for v in values))
        return float(math.fsum(float(v) for v in values))

    return {
        "first_round": int(first) if first is not None else None,
        "last_round": int(selected[-1]["round"]) if selected else None,
        "n_rounds": len(selected),
        wins_key(first_team): winners.count(first_team),
        wins_key(second_team): winners.count(second_team),
        "ties": winners.count("tie"),
        "conversions": conversions,
        "optimal_reward": float(max(max(red), max(blue))) if selected else None,
        "avg_reward_diff": _mean([abs(r - b) for r, b in zip(red, blue)]),
        f"avg_{first_team}_reward": _mean(red),
        f"avg_{second_team}_reward": _mean(blue),
        "avg_train_seconds": _mean(train),
        "avg_eval_seconds": _mean(evals),
        "total_train_seconds": float(math.fsum(train)),
        "total_eval_seconds": float(math.fsum(evals)),
        "env_steps": total("env_steps"),
        "gradient_steps": total("gradient_steps"),
        f"{first_team}_trained_rounds": sum(1 for t in trained if first_team in t),
        f"{second_team}_trained_rounds": sum(1 for t in trained if second_team in t),
        **{column: total(column) for column in facts},
    }


def summarize(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Everything ``summary.json`` holds for one run.

    :param rows: typed rounds numbered ``1..R`` (from :func:`read_rounds`).
    :returns: ``{"rounds": R, "windows": {"all": {"first", "last"}, "late": {...}}, "all": {...},
        "late": {...}, "conversion_share": conv(late) / conv(all)}``; the share is ``None`` when
        ``conv(all) == 0``. Plain JSON types only.
    :raises ValueError: if the rounds are not numbered exactly ``1..R``.
    """
    rows = sorted(rows, key=lambda r: int(r["round"]))
    n_rounds = len(rows)
    if [int(r["round"]) for r in rows] != list(range(1, n_rounds + 1)):
        raise ValueError(f"rounds must be numbered 1..{n_rounds} without gaps or repeats")
    windows = window_rounds(n_rounds)
    metrics = {name: compute_metrics(rows, window) for name, window in windows.items()}
    conv_all = metrics["all"]["conversions"]
    return {
        "rounds": n_rounds,
        "windows": {name: _bounds(window) for name, window in windows.items()},
        "all": metrics["all"],
        "late": metrics["late"],
        "conversion_share": float(metrics["late"]["conversions"] / conv_all) if conv_all else None,
    }
