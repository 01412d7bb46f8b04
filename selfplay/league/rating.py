"""Live strength: each team's rating against a fixed panel of scripted anchors, while the league trains.

Every ``rate_every`` rounds (and in round 1) both teams' current policies play the anchor panel: each team from its
own seat against every anchor of its scenario (:attr:`selfplay.scenarios.Scenario.anchors`; the drones'
:data:`UAV_ANCHORS`),
:data:`RATING_EPISODES` episodes each, with the league's evaluation noise, on seeds that no run's training or
evaluation draws and that are the same in every run (``derive_seed(0, RATING_PURPOSE, k)``: common random
numbers), played and scored by the measurement core (:func:`selfplay.measure.play_games`; a tie is ½). The team's
OpenSkill Plackett–Luce rating starts at the model's prior (μ = 25, σ = 25/3) and is updated
after each episode in a fixed order, while the anchors' ratings stay fixed: so a rating means the same in every
round and every run of one scenario and env config. The anchors' own ratings come from a round robin among them
on the same seeds (:func:`anchor_ratings`), computed once per league; it depends on the env config and the noise
alone.

``rounds.csv`` gains ``<team>_rating`` (μ) and ``<team>_rating_sigma`` (σ), empty in rounds that are not rated.
The ratings read the policies and play their own seeded episodes: they draw from no stream training uses, so a run
trains the same with or without them, and a resumed run rates as a straight one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from selfplay import scenarios
from selfplay.measure import play_games, rate_against_fixed
from selfplay.measure.skill import model, update_pair
from selfplay.teamview.opponents import flies
from selfplay.teamview.seeding import derive_seed

__all__ = ["GENERIC_ANCHORS", "RATING_EPISODES", "RATING_PURPOSE", "UAV_ANCHORS", "Panel", "anchor_ratings",
           "make_panel", "rate", "rated_round"]

UAV_ANCHORS = scenarios.get(scenarios.DEFAULT_SCENARIO).anchors
"""The drones' anchors (the scenario's ``anchors``): the flow field, the scripted interceptor and a chaser."""
GENERIC_ANCHORS = scenarios.GENERIC_SCRIPTED
"""The anchors of a scenario that names none."""
RATING_EPISODES = 1
"""Episodes per anchor and rating (both the round robin's pairs and each team's games)."""
RATING_PURPOSE = 300
"""The seed purpose of the rating episodes (the league's own purposes are below 10, the tools' 100 and 200)."""


def rated_round(round_index: int, rate_every: int) -> bool:
    """Whether a round is rated: round 1 and every ``rate_every``-th round (never with ``rate_every`` 0)."""
    return rate_every > 0 and (round_index == 1 or round_index % rate_every == 0)


def _seeds(episodes: int) -> list[int]:
    return [derive_seed(0, RATING_PURPOSE, k) for k in range(episodes)]


@dataclass(frozen=True)
class Panel:
    """The anchor panel of one scenario and env config: its anchors and their fixed ratings."""

    scenario: scenarios.Scenario
    env_config: Any
    noise: float
    anchors: tuple[str, ...]
    ratings: dict[str, tuple[float, float]]
    """Each anchor's (μ, σ)."""


def anchor_ratings(scenario: scenarios.Scenario, env_config: Any, anchors: tuple[str, ...],
                   noise: float) -> dict[str, tuple[float, float]]:
    """The anchors' (μ, σ) from a round robin among them: every ordered pair (both seats, where each flies its
    seat: a scenario's own scripted team may fly one team only),
    :data:`RATING_EPISODES` episodes each, in a fixed order, on the rating seeds."""
    rating_model = model()
    ratings = {name: rating_model.rating(name=name) for name in anchors}
    first_team, second_team = scenario.teams
    for first in anchors:
        for second in anchors:
            if first == second or not (flies(first, first_team, scenario) and flies(second, second_team, scenario)):
                continue
            for game in play_games(first, second, _seeds(RATING_EPISODES), seats=[first_team], noise=noise,
                                   env_config=env_config, scenario=scenario):
                ratings[first], ratings[second] = update_pair(rating_model, ratings[first], ratings[second],
                                                              game.outcome)
    return {name: (float(r.mu), float(r.sigma)) for name, r in ratings.items()}


def make_panel(scenario: str | scenarios.Scenario, env_config: Any, noise: float) -> Panel:
    """The scenario's anchor panel with its anchors rated (:func:`anchor_ratings`)."""
    scenario = scenarios.get(scenario)
    anchors = scenario.anchors
    return Panel(scenario, env_config, float(noise), anchors, anchor_ratings(scenario, env_config, anchors, noise))


def rate(player: Any, team: str, panel: Panel) -> tuple[float, float]:
    """(μ, σ) of ``player`` flying ``team`` against every anchor of ``panel`` that flies the other team (the
    anchors' ratings fixed)."""
    games = []
    other = panel.scenario.teams[1 - panel.scenario.teams.index(team)]
    for anchor in panel.anchors:
        if not flies(anchor, other, panel.scenario):
            continue  # an anchor of the scenario's that flies the rated team's side only
        for game in play_games(player, anchor, _seeds(RATING_EPISODES), seats=[team], noise=panel.noise,
                               env_config=panel.env_config, scenario=panel.scenario):
            games.append((panel.ratings[anchor], game.outcome))
    return rate_against_fixed(games)
