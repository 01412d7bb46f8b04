"""Opponent sampling of the league's ``pool`` and ``pfsp`` modes (``docs/guide.md#the-opponent-pool``).

Both draw, for each training episode of a team in round r, the opponent it meets: with probability
``latest_ratio`` the other team as it stood at the round's start (the snapshot of round r − 1, "0" in round 1),
otherwise a member of the pool.

- ``pool`` (Unity ML-Agents' ghost trainer): the pool is the other team's last ``window`` snapshots (rounds
  r − window .. r − 1), drawn uniformly.
- ``pfsp`` (prioritized fictitious self-play, AlphaStar, Vinyals et al. 2019): the pool is those snapshots plus
  the scenario's scripted teams as standing members (the drones: ``idle``, ``intercept``, ``pursuit``), so a team
  keeps meeting the strategies it could forget. A member is drawn with weight ``(1 − x)²`` (AlphaStar's
  ``f_hard``), where x is the team's win rate against it over its last :data:`OUTCOME_MEMORY` training
  episodes against that member, ``(wins + ties / 2 + 1) / (episodes + 2)``: members the team still loses to
  come up most often, a member never met counts as an even match.

An opponent is named by a key: the snapshot's round as a string (``"12"``; ``"0"`` is the untrained policy of
round 1) or a scripted team's name. ``rounds.csv`` records the keys each training episode met
(``<team>_opponents``) and, for ``pfsp``, each episode's outcome for the team (``<team>_outcomes``: 1 won,
0.5 tie, 0 lost, by the episode's summed team rewards), from which the win rates are rebuilt: a resumed run draws
as a straight one.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Iterable, Sequence

import numpy as np

from selfplay.teamview.seeding import derive_seed

__all__ = ["OUTCOME_MEMORY", "PFSP_EXPONENT", "draw_opponents", "outcome", "pfsp_weights", "pool_members",
           "win_rates"]

PFSP_EXPONENT = 2.0
"""p of AlphaStar's ``f_hard(x) = (1 − x)^p``."""
OUTCOME_MEMORY = 20
"""Training episodes per member that its win rate remembers (the team changes; older games say less)."""


def outcome(own_reward: float, enemy_reward: float) -> float:
    """A training episode's outcome for the team: 1 won, 0.5 tie, 0 lost (by the summed team rewards)."""
    if own_reward == enemy_reward:
        return 0.5
    return 1.0 if own_reward > enemy_reward else 0.0


def pool_members(round_index: int, window: int, standing: Sequence[str] = ()) -> list[str]:
    """The pool's keys in round ``round_index``: the other team's snapshots of rounds ``max(1, r − window) ..
    r − 1`` (none in round 1), then the standing members."""
    return [str(r) for r in range(max(1, round_index - window), round_index)] + list(standing)


def win_rates(history: Iterable[tuple[str, float]], members: Sequence[str],
              memory: int = OUTCOME_MEMORY) -> np.ndarray:
    """Each member's win rate ``(wins + ties / 2 + 1) / (n + 2)`` over the team's last ``memory`` training
    episodes against it; ``history`` is the team's (key, outcome) pairs, oldest first."""
    games: dict[str, list[float]] = defaultdict(list)
    for key, result in history:
        games[key].append(float(result))
    rates = []
    for key in members:
        recent = games[key][-memory:]
        rates.append((sum(recent) + 1.0) / (len(recent) + 2.0))
    return np.asarray(rates, dtype=np.float64)


def pfsp_weights(rates: np.ndarray, exponent: float = PFSP_EXPONENT) -> np.ndarray:
    """Draw probabilities ``(1 − x)^p`` normalised; uniform if every weight is zero.

    :raises ValueError: for no members, or a rate outside [0, 1].
    """
    rates = np.asarray(rates, dtype=np.float64)
    if rates.size == 0:
        raise ValueError("PFSP needs at least one pool member")
    if np.any(~np.isfinite(rates)) or np.any(rates < 0.0) or np.any(rates > 1.0):
        raise ValueError(f"win rates must lie in [0, 1], got {rates.tolist()}")
    weights = (1.0 - rates) ** exponent
    total = weights.sum()
    if total <= 0.0:
        return np.full(rates.size, 1.0 / rates.size)
    return weights / total


def draw_opponents(seed: int, purpose: int, round_index: int, team_index: int, episodes: int, window: int,
                   latest_ratio: float, standing: Sequence[str] = (),
                   history: Iterable[tuple[str, float]] | None = None) -> list[str]:
    """The key of the opponent each of a team's ``episodes`` training episodes meets in ``round_index``.

    With ``history`` None (``pool``) the pool is drawn uniformly; with a history (``pfsp``) by
    :func:`pfsp_weights` of :func:`win_rates`. ``team_index`` is the team's index in its scenario's teams;
    the draws come from ``derive_seed(seed, purpose, round_index, team_index)`` alone.
    """
    rng = np.random.default_rng(derive_seed(seed, purpose, round_index, int(team_index)))
    latest = str(round_index - 1)
    members = pool_members(round_index, window, standing)
    probabilities = None
    if history is not None and members:
        probabilities = pfsp_weights(win_rates(history, members))
    draws = []
    for _ in range(episodes):
        use_latest = rng.random() < latest_ratio
        if probabilities is None:
            pick = int(rng.integers(len(members))) if members else 0
        else:
            pick = int(rng.choice(len(members), p=probabilities))
        draws.append(latest if use_latest or not members else members[pick])
    return draws
