"""Opponent sampling for training (``--opponents pool --window K --latest-ratio p``): the draws follow the
ratio and the window, the league trains each episode against its draw and records it, resumes exactly,
and the default ``latest`` leaves rounds.csv as it was (the fixtures of tests/data/rounds_one_arena)."""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch as th

from selfplay.league import League, LeagueConfig, main
from selfplay.league.controller import draw_opponent_rounds

DATA = Path(__file__).parent / "data" / "rounds_one_arena"
TIMING = ("train_seconds", "eval_seconds")
TINY = ["--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[32]",
        "--preset", "learning_starts=10", "--preset", "buffer_size=5000", "--rate-every", "0"]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


@pytest.mark.parametrize("ratio, window", [(0.3, 5), (0.8, 10), (0.0, 3)])
def test_pool_draws_follow_ratio_and_window(ratio, window):
    n = 20000
    draws = draw_opponent_rounds(7, 30, 0, n, window, ratio)
    assert draws == draw_opponent_rounds(7, 30, 0, n, window, ratio)  # from the seed alone
    assert draws != draw_opponent_rounds(7, 30, 1, n, window, ratio)
    counts = Counter(draws)
    assert set(counts) == set(range(30 - window, 30))  # the last `window` snapshots, nothing older
    latest_share = ratio + (1.0 - ratio) / window  # the window holds the latest snapshot too
    assert counts[29] / n == pytest.approx(latest_share, abs=0.015)
    for r in range(30 - window, 29):
        assert counts[r] / n == pytest.approx((1.0 - ratio) / window, abs=0.015)


def test_pool_draws_at_the_start_of_a_run():
    assert draw_opponent_rounds(1, 1, 0, 50, 4, 0.0) == [0] * 50  # round 1: only the initial policy
    assert set(draw_opponent_rounds(1, 3, 0, 500, 10, 0.0)) == {1, 2}
    assert draw_opponent_rounds(1, 9, 1, 100, 4, 1.0) == [8] * 100


class CountingTeam:
    def __init__(self):
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.zeros(12, dtype=np.float32), state


def test_each_training_episode_meets_its_own_opponent(tmp_path):
    config = LeagueConfig(episodes_per_round=3, env={"max_steps": 40}, opponents="pool", quiet=True,
                          preset_overrides={"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 10})
    league = League(config, tmp_path)
    teams = [CountingTeam() for _ in range(3)]
    steps, _ = league.train_team("red", 1, teams)
    assert steps == 120 and [t.calls for t in teams] == [40, 40, 40]  # three 40-step episodes, one each
    league.close()


@pytest.mark.slow
def test_pool_league_records_its_draws_and_resumes_exactly(tmp_path):
    args = ["--mode", "simultaneous", "--seed", "2", "--episodes-per-round", "2", "--opponents", "pool",
            "--window", "2", "--latest-ratio", "0.25"] + TINY
    out = tmp_path / "run"
    assert main(args + ["--rounds", "2", "--out", str(out)]) == 0
    assert main(args + ["--rounds", "4", "--out", str(out), "--resume"]) == 0
    straight = tmp_path / "straight"
    assert main(args + ["--rounds", "4", "--out", str(straight)]) == 0
    rows = _rows(out / "rounds.csv")
    assert rows == _rows(straight / "rounds.csv")
    config = json.loads((out / "config.json").read_text())
    assert (config["opponents"], config["window"], config["latest_ratio"]) == ("pool", 2, 0.25)
    for row in rows:
        r = int(row["round"])
        for team in ("red", "blue"):
            assert row[f"{team}_opponents"] == " ".join(map(str, draw_opponent_rounds(2, r, ("red", "blue").index(team), 2, 2, 0.25)))
    assert any(int(x) < int(row["round"]) - 1 for row in rows for x in row["red_opponents"].split())  # an old one
    # the sampling is part of what a run computes
    assert main(args[:-len(TINY) - 2] + ["--latest-ratio", "0.5"] + TINY + ["--rounds", "5", "--out", str(out),
                                                                             "--resume"]) == 2


@pytest.mark.slow
def test_latest_is_the_default_and_leaves_rounds_csv_unchanged(tmp_path, matches_fixture):
    threads = th.get_num_threads()
    th.set_num_threads(2)  # the fixture's thread count
    try:
        out = tmp_path / "run"
        assert main(["--mode", "semi-static", "--algo", "maddpg", "--seed", "3", "--rounds", "6", "--preset",
                     "actor_hidden=[16]", "--preset", "critic_hidden=[32]", "--preset", "learning_starts=100",
                     "--preset", "batch_size=8", "--preset", "preactivation_penalty=1.0", "--training",
                     "potential_shaping=false", "--training", "action_prior=null", "--training", "zero_sum=false",
                     # the fixture's learner values (commit e5a9eb1)
                     "--rate-every", "0", "--opponents", "latest", "--out", str(out)]) == 0
    finally:
        th.set_num_threads(threads)
    assert (out / "rounds.csv").read_text().splitlines()[0] == (DATA / "semi_maddpg.csv").read_text().splitlines()[0]
    matches_fixture(_rows(out / "rounds.csv"), _rows(DATA / "semi_maddpg.csv"))
    assert json.loads((out / "config.json").read_text())["opponents"] == "latest"


@pytest.mark.parametrize("flags, message", [
    (["--opponents", "league"], "unknown opponents 'league'"),
    (["--opponents", "pool", "--window", "0"], "window must be an integer >= 1"),
    (["--opponents", "pool", "--latest-ratio", "1.5"], "latest-ratio must be a number in [0, 1]"),
    (["--opponents", "pool", "--n-envs", "2"], "--opponents pool needs --n-envs 1"),
])
def test_bad_pool_flags_exit_2(tmp_path, capsys, flags, message):
    out = tmp_path / "run"
    assert main(["--rounds", "1", "--out", str(out)] + flags + TINY) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()
