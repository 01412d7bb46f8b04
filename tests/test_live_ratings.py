"""Live ratings: both teams rated against a fixed anchor panel every ``rate_every`` rounds, on one scale.

The ratings are recorded in rounds.csv and TensorBoard, cost no training stream (the other columns are those of an
unrated run), resume exactly, and rank a strong player above a weak one against the same fixed anchors.
"""

from __future__ import annotations

import csv
import math

import pytest

from selfplay.league import LeagueConfig, LeagueError, main, run_league
from selfplay.league.rating import GENERIC_ANCHORS, UAV_ANCHORS, make_panel, rate, rated_round

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}
TINY_ENV = {"max_steps": 40}
TIMING = ("train_seconds", "eval_seconds")


def tiny(**kw) -> LeagueConfig:
    return LeagueConfig(seed=kw.pop("seed", 2), env=dict(TINY_ENV), preset_overrides=dict(TINY_PRESET), quiet=True,
                        **kw)


def rows_of(path):
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


def test_rated_rounds_are_round_one_and_every_kth():
    assert [r for r in range(1, 11) if rated_round(r, 4)] == [1, 4, 8]
    assert not any(rated_round(r, 0) for r in range(1, 11))


@pytest.mark.slow
def test_ratings_are_recorded_cost_no_training_stream_and_resume_exactly(tmp_path):
    rated = run_league(tiny(rounds=4, rate_every=2), tmp_path / "rated")
    plain = run_league(tiny(rounds=4, rate_every=0), tmp_path / "plain")
    for row in rated:
        assert (row["red_rating"] != "") == (row["round"] in (1, 2, 4))
    for row in (r for r in rated if r["red_rating"] != ""):
        for team in ("red", "blue"):
            assert math.isfinite(row[f"{team}_rating"]) and 0 < row[f"{team}_rating_sigma"] < 25 / 3
    shared = [k for k in plain[0] if k not in TIMING]
    assert [{k: r[k] for k in shared} for r in rated] == [{k: r[k] for k in shared} for r in plain]
    header = (tmp_path / "rated" / "rounds.csv").read_text().splitlines()[0].split(",")
    assert header[-4:] == ["red_rating", "red_rating_sigma", "blue_rating", "blue_rating_sigma"]
    assert "red_rating" not in (tmp_path / "plain" / "rounds.csv").read_text().splitlines()[0]
    # a run stopped after round 2 and resumed rates rounds 3-4 as the straight run did
    run_league(tiny(rounds=2, rate_every=2), tmp_path / "resumed")
    run_league(tiny(rounds=4, rate_every=2), tmp_path / "resumed", resume=True)
    assert rows_of(tmp_path / "resumed" / "rounds.csv") == rows_of(tmp_path / "rated" / "rounds.csv")
    events = list((tmp_path / "rated" / "tensorboard" / "league").glob("events.*"))
    assert events and b"league/red_rating" in events[0].read_bytes()


@pytest.mark.slow
def test_a_stronger_player_rates_higher_against_the_same_anchors():
    from envs.config import UAVConfig

    config = UAVConfig(max_steps=120)
    panel = make_panel("uav_confrontation_v0", config, noise=0.1)
    assert panel.anchors == UAV_ANCHORS and set(panel.ratings) == set(UAV_ANCHORS)
    # the panel depends on the env config and the noise alone: the same scale in every run
    assert make_panel("uav_confrontation_v0", config, noise=0.1).ratings == panel.ratings
    anchors_before = dict(panel.ratings)
    strong, _ = rate("intercept", "red", panel)
    weak, _ = rate("random", "red", panel)
    assert strong > weak
    assert panel.ratings == anchors_before  # rating a player never moves the anchors


def test_other_scenarios_rate_against_their_own_anchors():
    panel = make_panel("mpe2_simple_tag", {"max_cycles": 10}, noise=0.0)
    assert panel.anchors == ("idle", "random", "chaser", "fleer") and set(GENERIC_ANCHORS) <= set(panel.anchors)
    # the round robin pairs only anchors that fly their seats: the chaser hunts, the fleer runs
    assert panel.ratings["chaser"][0] > panel.ratings["random"][0]
    mu, sigma = rate("random", "good", panel)
    assert math.isfinite(mu) and sigma < 25 / 3
    generic = make_panel("mpe2_simple_tag", {"max_cycles": 10}, noise=0.0)
    assert generic.ratings == panel.ratings


def test_bad_rate_every_is_refused(tmp_path, capsys):
    with pytest.raises(LeagueError, match="rate-every"):
        tiny(rate_every=-1)
    assert main(["--rate-every", "-2", "--out", str(tmp_path / "x")]) == 2
    assert "rate-every must be an integer >= 0" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def _fake_run(mode, seed, ratings, episodes=1, steps=100):
    from types import SimpleNamespace

    rows = []
    for r in range(1, 5):
        value = ratings.get(r, "")
        rows.append({"round": r, "gradient_steps": steps, "red_rating": value,
                     "blue_rating": value if value == "" else value + 2.0})
    return SimpleNamespace(rows=rows, config={"episodes_per_round": episodes}, obstacle_speed=0.05, algo="maddpg",
                           mode=mode, seed=seed)


def test_the_report_section_sets_the_modes_side_by_side_per_round_and_gradient_step():
    from selfplay.analysis.live_ratings import live_rating_results, render

    runs = [_fake_run("semi-static", 1, {1: 20.0, 4: 26.0}), _fake_run("semi-static", 2, {1: 20.0, 4: 24.0}),
            _fake_run("simultaneous", 1, {1: 20.0, 4: 21.0}, steps=200),
            _fake_run("simultaneous", 2, {1: 20.0, 4: 23.0}, steps=200)]
    results = live_rating_results(runs)
    semi, simul = results
    assert (semi["mode"], simul["mode"]) == ("semi-static", "simultaneous")
    assert [row["round"] for row in semi["rounds"]] == [1, 4]
    assert semi["rounds"][1]["rating"][0] == pytest.approx(26.0)  # mean of (27, 25): the teams' mean, then runs
    assert semi["gain"][0] == pytest.approx(5.0) and semi["per_round"][0] == pytest.approx(5.0 / 3)
    assert semi["per_gradient_steps"][0] == pytest.approx(5.0 / (300 / 10_000))
    assert simul["per_gradient_steps"][0] == pytest.approx(2.0 / (600 / 10_000))
    text = "\n".join(render(results))
    assert "## Live ratings" in text and "| 0.05 | maddpg | 1 episode a round | 1 episode a round | 4 | 2 | +3.00" in text
    assert live_rating_results([_fake_run("semi-static", 1, {})]) == [] and render([]) == []
