"""Scenarios' own scripted teams, rating anchors, outcome and defaults (predator-prey and physical deception)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import selfplay
from selfplay import scenarios
from selfplay.analysis.ratings import run_tournament
from selfplay.league import LeagueConfig, run_league
from selfplay.league.rating import make_panel
from selfplay.measure import play_games
from selfplay.teamview.opponents import flies, scripted_names

TAG, DECEPTION = "mpe2_simple_tag", "mpe2_simple_adversary"
SEEDS = list(range(6))


def _touches(adversaries: str, good: str) -> float:
    games = play_games(adversaries, good, SEEDS, seats=["adversary"], scenario=TAG)
    return float(np.mean([g.facts["touches"] for g in games]))


def test_the_chaser_catches_an_idle_prey_more_than_random_adversaries_and_the_fleer_escapes_more():
    assert _touches("chaser", "idle") > _touches("random", "idle") + 2.0
    assert _touches("chaser", "fleer") < _touches("chaser", "idle") - 2.0


def test_the_splitter_hides_the_goal_from_the_guesser():
    def adversary_share(good: str) -> float:
        return float(np.mean([g.outcome for g in play_games("guesser", good, SEEDS, seats=["adversary"],
                                                             scenario=DECEPTION)]))

    assert adversary_share("splitter") < adversary_share("idle")


def test_scripted_teams_play_by_name_in_play_match_and_ratings(tmp_path):
    result = selfplay.play_match("chaser", "fleer", seed=1, scenario=TAG)
    assert result.teams == ("adversary", "good") and "touches" in result.facts
    assert result.winner == ("adversary" if result.facts["touches"] > 0 else "good")  # the scenario's outcome
    assert scripted_names(TAG) == ("idle", "random", "chaser", "fleer")
    assert flies("chaser", "adversary", TAG) and not flies("chaser", "good", TAG) and flies("idle", "good", TAG)
    assert make_panel(TAG, {}, noise=0.0).anchors == ("idle", "random", "chaser", "fleer")
    out = run_tournament([], tmp_path / "t", scripted=["chaser", "fleer", "idle"], episodes=1, noise=0.0,
                         plots=False, scenario=TAG)
    pairs = {(m["adversary"], m["good"]) for m in out["matches"]}
    assert pairs == {("chaser", "fleer"), ("chaser", "idle"), ("idle", "fleer")}  # each flies its own side only


def test_an_unknown_scripted_name_is_one_error_listing_the_scenarios_names():
    with pytest.raises(ValueError, match="unknown player 'hunter'.*mpe2_simple_tag \\(idle, random, chaser, fleer\\)"):
        selfplay.play_match("hunter", "idle", seed=0, scenario=TAG)
    with pytest.raises(ValueError, match="flies adversary, not 'good'"):
        selfplay.play_match("idle", "chaser", seed=0, scenario=TAG)
    from selfplay.analysis.ratings import RatingsError, scripted_players

    with pytest.raises(RatingsError, match="'splitter'.*idle, random, chaser, fleer"):
        scripted_players(["splitter"], TAG)


def test_the_outcome_is_the_games():
    tag = scenarios.get(TAG)
    assert tag.winner({"adversary": 0.0, "good": -30.0}, {"touches": 0}) == "good"  # a boundary penalty is no catch
    assert tag.winner({"adversary": 10.0, "good": -10.0}, {"touches": 1}) == "adversary"
    deception = scenarios.get(DECEPTION)
    facts = {"good_goal_distance": 0.2, "adversary_goal_distance": 0.5}
    assert deception.winner({"adversary": 5.0, "good": -5.0}, facts) == "good"
    assert scenarios.get("uav_confrontation_v0").winner({"red": -1.0, "blue": -2.0}) == "red"
    with pytest.raises(ValueError, match="anchors"):
        tag.replace(anchors=("idle", "hunter"))
    with pytest.raises(ValueError, match="built in"):
        tag.replace(scripted_teams={"idle": lambda *a: None})


def _rows(path):
    with open(path, newline="") as handle:
        return [{k: v for k, v in r.items() if not k.endswith("_seconds")} for r in csv.DictReader(handle)]


@pytest.mark.slow
def test_scenario_defaults_are_recorded_and_a_resumed_run_equals_a_straight_one(tmp_path):
    def config(rounds):
        return LeagueConfig(scenario=TAG, rounds=rounds, seed=4, env={"max_cycles": 5}, rate_every=2, quiet=True,
                            preset_overrides={"learning_starts": 20, "batch_size": 16})

    run_league(config(2), tmp_path / "straight")
    run_league(config(1), tmp_path / "resumed")
    run_league(config(2), tmp_path / "resumed", resume=True)
    recorded = json.loads((tmp_path / "straight" / "config.json").read_text())
    assert recorded["episodes_per_round"] == 20 and recorded["eval_episodes"] == 5 and recorded["eval_noise"] == 0.1
    assert recorded["preset_resolved"]["action_noise_sigma"] == 0.3
    assert recorded["preset_resolved"]["actor_hidden"] == [64, 64]
    assert recorded["preset_resolved"]["critic_hidden"] == [64, 64]
    assert recorded["preset_resolved"]["batch_size"] == 16  # the user's override over the scenario's 256
    straight, resumed = _rows(tmp_path / "straight" / "rounds.csv"), _rows(tmp_path / "resumed" / "rounds.csv")
    assert straight == resumed
    assert all(row["winner"] == ("adversary" if int(row["touches"]) > 0 else "good") for row in straight)
    assert any(int(row["gradient_steps"]) > 0 for row in straight)
