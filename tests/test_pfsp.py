"""Prioritized fictitious self-play (``--opponents pfsp``): the weights, the draws over many episodes, the standing
scripted members, each training episode's outcome, the run's records and an exact resume."""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from selfplay.league import League, LeagueConfig, main
from selfplay.league.config import PURPOSE
from selfplay.league.pfsp import (OUTCOME_MEMORY, draw_opponents, outcome, pfsp_weights, pool_members, win_rates)
from selfplay.teamview.team_env import TeamEnv

TIMING = ("train_seconds", "eval_seconds")
TINY = ["--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[32]",
        "--preset", "learning_starts=10", "--preset", "buffer_size=5000", "--rate-every", "0"]
STANDING = ("idle", "intercept", "pursuit")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


def test_outcome_and_win_rates():
    assert (outcome(3.0, 1.0), outcome(1.0, 1.0), outcome(-2.0, 1.0)) == (1.0, 0.5, 0.0)
    history = [("5", 1.0), ("5", 1.0), ("5", 0.0), ("idle", 0.5)]
    rates = win_rates(history, ["5", "idle", "intercept"])
    assert rates == pytest.approx([(2 + 1) / (3 + 2), (0.5 + 1) / (1 + 2), 0.5])  # never met: an even match
    # only the last OUTCOME_MEMORY episodes against a member count
    old_losses = [("7", 0.0)] * 50 + [("7", 1.0)] * OUTCOME_MEMORY
    assert win_rates(old_losses, ["7"])[0] == pytest.approx((OUTCOME_MEMORY + 1) / (OUTCOME_MEMORY + 2))


def test_pfsp_weights_favour_the_members_that_still_win():
    weights = pfsp_weights(np.array([0.9, 0.5, 0.1]))
    expected = np.array([0.1, 0.5, 0.9]) ** 2
    assert weights == pytest.approx(expected / expected.sum())
    assert pfsp_weights(np.array([1.0, 1.0])) == pytest.approx([0.5, 0.5])  # all beaten: uniform
    for bad in (np.array([]), np.array([1.2]), np.array([np.nan])):
        with pytest.raises(ValueError):
            pfsp_weights(bad)


def test_pool_members_hold_the_window_and_the_standing_teams():
    assert pool_members(1, 10, STANDING) == list(STANDING)  # round 1: no snapshot yet
    assert pool_members(30, 3, STANDING) == ["27", "28", "29", *STANDING]


def test_pfsp_draws_follow_their_weights():
    n = 40000
    history = ([("27", 1.0)] * 18 + [("27", 0.0)] * 2 + [("28", 0.0)] * 10 + [("idle", 1.0)] * 20
               + [("intercept", 0.0)] * 20)
    members = pool_members(30, 3, STANDING)
    probabilities = pfsp_weights(win_rates(history, members))
    draws = draw_opponents(7, PURPOSE["opponents"], 30, 0, n, 3, 0.0, STANDING, history)
    assert draws == draw_opponents(7, PURPOSE["opponents"], 30, 0, n, 3, 0.0, STANDING, history)  # the seed alone
    assert draws != draw_opponents(7, PURPOSE["opponents"], 30, 1, n, 3, 0.0, STANDING, history)
    counts = Counter(draws)
    assert set(counts) <= set(members)
    observed = np.array([counts[m] for m in members], dtype=float)
    expected = probabilities * n
    chi_square = float(((observed - expected) ** 2 / expected).sum())
    assert chi_square < 20.5  # 5 degrees of freedom: p = 0.001
    assert counts["intercept"] > counts["29"] > counts["idle"]  # lost to, unknown, beaten
    # with latest_ratio the latest comes up that often on top of its own PFSP share
    mixed = Counter(draw_opponents(3, PURPOSE["opponents"], 30, 0, n, 3, 0.4, STANDING, history))
    assert mixed["29"] / n == pytest.approx(0.4 + 0.6 * probabilities[members.index("29")], abs=0.015)


def test_team_env_reports_both_episode_rewards():
    env = TeamEnv("red", "intercept", max_steps=25)
    env.reset(seed=4)
    own = enemy = 0.0
    while True:
        _, _, terminated, truncated, info = env.step(env.action_space.sample() * 0)
        own += env.last_team_rewards["red"]
        enemy += env.last_team_rewards["blue"]
        if terminated or truncated:
            break
    assert info["episode_reward"] == pytest.approx(own) and info["enemy_episode_reward"] == pytest.approx(enemy)


def test_a_training_episode_meets_a_standing_member(tmp_path):
    config = LeagueConfig(episodes_per_round=2, env={"max_steps": 30}, opponents="pfsp", quiet=True, rate_every=0,
                          preset_overrides={"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 10})
    league = League(config, tmp_path)
    steps, _, outcomes = league.train_team("red", 1, ["intercept", "idle"])
    assert steps == 60 and len(outcomes) == 2 and set(outcomes) <= {0.0, 0.5, 1.0}
    league.close()


@pytest.mark.slow
def test_pfsp_league_records_draws_and_outcomes_and_resumes_exactly(tmp_path):
    args = ["--mode", "simultaneous", "--seed", "2", "--episodes-per-round", "3", "--opponents", "pfsp",
            "--window", "2", "--latest-ratio", "0.2"] + TINY
    out = tmp_path / "run"
    assert main(args + ["--rounds", "3", "--out", str(out)]) == 0
    assert main(args + ["--rounds", "5", "--out", str(out), "--resume"]) == 0
    straight = tmp_path / "straight"
    assert main(args + ["--rounds", "5", "--out", str(straight)]) == 0
    rows = _rows(out / "rounds.csv")
    assert rows == _rows(straight / "rounds.csv")
    config = json.loads((out / "config.json").read_text())
    assert (config["opponents"], config["window"], config["latest_ratio"]) == ("pfsp", 2, 0.2)
    history = {"red": [], "blue": []}
    for row in rows:
        r = int(row["round"])
        for index, team in enumerate(("red", "blue")):
            keys, results = row[f"{team}_opponents"].split(), row[f"{team}_outcomes"].split()
            assert len(keys) == len(results) == 3 and set(results) <= {"0", "0.5", "1"}
            assert keys == draw_opponents(2, PURPOSE["opponents"], r, index, 3, 2, 0.2, STANDING, history[team])
            history[team].extend(zip(keys, map(float, results)))
    met = {key for row in rows for team in ("red", "blue") for key in row[f"{team}_opponents"].split()}
    assert met & set(STANDING)  # the scripted teams are met


@pytest.mark.parametrize("flags, message", [
    (["--opponents", "pfsp", "--n-envs", "2"], "--opponents pfsp needs --n-envs 1"),
    (["--opponents", "pfsp", "--latest-ratio", "-0.1"], "latest-ratio must be a number in [0, 1]"),
    (["--opponents", "pfsp", "--window", "0"], "window must be an integer >= 1"),
])
def test_bad_pfsp_flags_exit_2(tmp_path, capsys, flags, message):
    out = tmp_path / "run"
    assert main(["--rounds", "1", "--out", str(out)] + flags + TINY) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()
