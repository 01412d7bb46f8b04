"""The one OpenSkill update: a game between two players is a two-team Plackett–Luce game
(``openskill.models.PlackettLuce``, μ = 25, σ = 25 / 3 at the start) ranked by its outcome (a tie ranks both
equal)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["model", "rank_pair", "rate_against_fixed", "update_pair"]


def model() -> Any:
    """The rating model: OpenSkill's Plackett–Luce with its defaults."""
    from openskill.models import PlackettLuce

    return PlackettLuce()


def rank_pair(outcome: float) -> list[int]:
    """OpenSkill ranks of (the player, its opponent) for the player's outcome (1, ½ or 0): 0 is first.

    :raises ValueError: for another outcome.
    """
    if outcome == 1.0:
        return [0, 1]
    if outcome == 0.5:
        return [0, 0]
    if outcome == 0.0:
        return [1, 0]
    raise ValueError(f"a game's outcome is 1, 0.5 or 0, got {outcome!r}")


def update_pair(rating_model: Any, player: Any, opponent: Any, outcome: float) -> tuple[Any, Any]:
    """(player, opponent) ratings after one game with the player's ``outcome``."""
    (new_player,), (new_opponent,) = rating_model.rate([[player], [opponent]], ranks=rank_pair(outcome))
    return new_player, new_opponent


def rate_against_fixed(games: Iterable[tuple[tuple[float, float], float]]) -> tuple[float, float]:
    """(μ, σ) of a player that starts at the prior and plays ``games`` in the order given, each
    ``((opponent μ, opponent σ), outcome)``, the opponents' ratings held fixed."""
    rating_model = model()
    rating = rating_model.rating()
    for (mu, sigma), outcome in games:
        rating, _ = update_pair(rating_model, rating, rating_model.rating(mu=mu, sigma=sigma), outcome)
    return float(rating.mu), float(rating.sigma)
