"""Evaluation matches between two teams over fixed seeds, with confidence intervals.

:func:`evaluate_matchup` plays one episode per seed with :func:`selfplay.teamview.match.play_match` (both teams
with evaluation noise ``noise``, as the league's evaluation plays them, docs/environment.md#training-protocol) and :func:`summarize_matches`
turns the episodes into the figures a learning curve needs: the red − blue margin with a 95 % Student-t
interval, red's win rate with a 95 % Wilson interval (a tie is no win), kills per episode with a 95 % Student-t
interval, losses per episode, and
the share of saturated actions (``|a| > 0.95`` before the noise) when red is an :class:`ActionRecorder`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy import stats

from envs.config import UAVConfig

SATURATION = 0.95
"""An action entry with ``|a|`` above this counts as saturated."""


class ActionRecorder:
    """Wraps a player and counts the share of its deterministic action entries with ``|a| > SATURATION``."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.entries = 0
        self.saturated = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.inner.predict(observation, state, episode_start, deterministic=True)
        magnitude = np.abs(np.asarray(action))
        self.entries += magnitude.size
        self.saturated += int(np.count_nonzero(magnitude > SATURATION))
        return action, state

    @property
    def saturated_share(self) -> float:
        """Share of the recorded action entries that were saturated (NaN before any)."""
        return self.saturated / self.entries if self.entries else float("nan")


def evaluate_matchup(red: Any, blue: Any, config: UAVConfig, seeds: Sequence[int], noise: float) -> list[dict]:
    """One episode per seed: red against blue, both with Gaussian action noise ``noise``.

    :return: per episode ``margin`` (red − blue team cumulative reward), ``red_reward``, ``blue_reward``,
        ``winner``, ``red_kills``, ``blue_kills``, ``steps`` and ``seed``.
    """
    from selfplay.teamview.match import play_match

    rows = []
    for seed in seeds:
        result = play_match(red, blue, config, seed=int(seed), noise=noise)
        rewards = result.rewards
        rows.append({"seed": int(seed), "red_reward": rewards["red"], "blue_reward": rewards["blue"],
                     "margin": result.margin, "winner": result.winner,
                     "red_kills": result.facts["red_kills"], "blue_kills": result.facts["blue_kills"],
                     "steps": result.steps})
    return rows


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): a Student-t interval of the mean (``low = high = mean`` for one value)."""
    array = np.asarray(values, dtype=np.float64)
    mean = float(array.mean())
    if array.size < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + confidence / 2.0, array.size - 1) * array.std(ddof=1) / np.sqrt(array.size))
    return mean, mean - half, mean + half


def paired_interval(values: Sequence[float], baseline: Sequence[float],
                    confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of ``values[k] - baseline[k]``: two sets of episodes paired item by item (the same
    evaluation seeds), with :func:`mean_interval`'s Student-t interval.

    :raises ValueError: when the two have different lengths.
    """
    return mean_interval([a - b for a, b in zip(values, baseline, strict=True)], confidence)


def win_rate_interval(wins: int, games: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """(rate, low, high): the Wilson score interval of a win rate (``scipy.stats.binomtest``)."""
    if games < 1:
        raise ValueError(f"games must be >= 1, got {games!r}")
    interval = stats.binomtest(int(wins), int(games)).proportion_ci(confidence_level=confidence, method="wilson")
    return wins / games, float(interval.low), float(interval.high)


def episode_margins(rows: Sequence[dict], team: str = "red") -> list[float]:
    """Each episode's own − enemy team cumulative reward from ``team``'s side, in the rows' order.

    :raises ValueError: for an unknown team.
    """
    if team not in ("red", "blue"):
        raise ValueError(f"team must be 'red' or 'blue', got {team!r}")
    enemy = "blue" if team == "red" else "red"
    return [row[f"{team}_reward"] - row[f"{enemy}_reward"] for row in rows]


def episode_kills(rows: Sequence[dict], team: str = "red") -> list[int]:
    """Each episode's enemy drones destroyed by ``team``, in the rows' order.

    :raises ValueError: for an unknown team.
    """
    if team not in ("red", "blue"):
        raise ValueError(f"team must be 'red' or 'blue', got {team!r}")
    return [int(row[f"{team}_kills"]) for row in rows]


def summarize_matches(rows: Sequence[dict], recorder: ActionRecorder | None = None,
                      team: str = "red") -> dict[str, Any]:
    """The figures of a set of evaluation episodes (see the module docstring), from ``team``'s side.

    :param team: ``"red"`` (margin red − blue, red's wins) or ``"blue"`` (margin blue − red, blue's wins);
        ``kills`` are the team's kills, ``losses`` its drones destroyed, ``own_reward`` its mean reward.
    :raises ValueError: for no rows or an unknown team.
    """
    if not rows:
        raise ValueError("no evaluation episodes to summarize")
    if team not in ("red", "blue"):
        raise ValueError(f"team must be 'red' or 'blue', got {team!r}")
    enemy = "blue" if team == "red" else "red"
    margin = mean_interval(episode_margins(rows, team))
    kills = mean_interval(episode_kills(rows, team))
    wins = sum(r["winner"] == team for r in rows)
    rate = win_rate_interval(wins, len(rows))
    out = {
        "episodes": len(rows),
        "margin": margin[0], "margin_low": margin[1], "margin_high": margin[2],
        "win_rate": rate[0], "win_rate_low": rate[1], "win_rate_high": rate[2],
        "ties": sum(r["winner"] == "tie" for r in rows),
        "kills": kills[0], "kills_low": kills[1], "kills_high": kills[2],
        "losses": float(np.mean([r[f"{enemy}_kills"] for r in rows])),
        "red_reward": float(np.mean([r["red_reward"] for r in rows])),
        "own_reward": float(np.mean([r[f"{team}_reward"] for r in rows])),
    }
    if recorder is not None:
        out["saturated_share"] = recorder.saturated_share
    return out


__all__ = ["SATURATION", "ActionRecorder", "episode_kills", "episode_margins", "evaluate_matchup", "mean_interval",
           "paired_interval", "summarize_matches", "win_rate_interval"]
