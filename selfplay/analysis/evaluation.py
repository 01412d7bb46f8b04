"""Evaluation matches between two teams over fixed seeds, with confidence intervals.

:func:`evaluate_matchup` plays one game per seed through the measurement core (:func:`selfplay.measure.play_games`,
both teams with evaluation noise ``noise``, as the league's evaluation plays them,
docs/environment.md#training-protocol) and :func:`summarize_matches` turns the games into the figures a learning
curve needs, each with the core's 95 % Student-t interval over the episodes (``None`` bounds for one episode): the
margin, the win share ``win_rate`` (a win 1, a tie ½, a loss 0: docs/guide.md#how-games-are-scored), kills per
episode, losses per episode, and
the share of saturated actions (``|a| > 0.95`` before the noise) when red is an :class:`ActionRecorder`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from envs.config import UAVConfig
from selfplay.measure import outcome, play_games, t_interval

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
    """One game per seed: red against blue, both with Gaussian action noise ``noise``
    (:func:`selfplay.measure.play_games`, red's seat).

    :return: per episode ``margin`` (red − blue team cumulative reward), ``red_reward``, ``blue_reward``,
        ``winner``, ``outcome`` (red's: 1, ½ for a tie, 0), ``red_kills``, ``blue_kills``, ``steps`` and ``seed``.
    """
    games = play_games(red, blue, [int(seed) for seed in seeds], seats=["red"], noise=noise, env_config=config)
    return [{"seed": g.seed, "red_reward": g.own_reward, "blue_reward": g.other_reward, "margin": g.margin,
             "winner": g.winner, "outcome": g.outcome, "red_kills": g.facts["red_kills"],
             "blue_kills": g.facts["blue_kills"], "steps": g.steps} for g in games]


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


def _interval(values: Sequence[float]) -> tuple[float, float | None, float | None]:
    mean = float(np.mean(values))
    interval = t_interval(values)
    return (mean, None, None) if interval is None else interval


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
    margin = _interval(episode_margins(rows, team))
    kills = _interval(episode_kills(rows, team))
    rate = _interval([outcome(r["winner"], team) for r in rows])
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


__all__ = ["SATURATION", "ActionRecorder", "episode_kills", "episode_margins", "evaluate_matchup", "summarize_matches"]
