"""The league with ``--n-envs``: with 1 arena it gives the rounds.csv it gave before arenas existed (the files in
tests/data/rounds_one_arena were written by commit e5a9eb1 with the same arguments, 2 torch threads);
with several it trains from a TeamVecEnv, resumes, and rejects bad values."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch as th

from selfplay.league import League, LeagueConfig, LeagueError, main
from selfplay.teamview.opponents import FrozenPolicy

DATA = Path(__file__).parent / "data" / "rounds_one_arena"
TIMING = ("train_seconds", "eval_seconds")
TINY = ["--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[32]", "--preset", "learning_starts=100",
        "--preset", "batch_size=8", "--preset", "preactivation_penalty=1.0", "--training", "potential_shaping=false",
        "--training", "action_prior=null", "--training", "zero_sum=false",
        "--rate-every", "0"]  # the learner's values of commit e5a9eb1, pinned against later changes of the defaults
BEFORE = {
    "semi_maddpg": ["--mode", "semi-static", "--algo", "maddpg", "--seed", "3", "--rounds", "6"],
    "simul_matd3": ["--mode", "simultaneous", "--algo", "matd3", "--seed", "2", "--rounds", "3",
                    "--episodes-per-round", "2"],
    "semi_shaped": ["--mode", "semi-static", "--algo", "maddpg", "--seed", "5", "--rounds", "4", "--eval-episodes", "2",
                    "--training", "potential_shaping=true"],
}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


@pytest.fixture
def two_threads():
    threads = th.get_num_threads()
    th.set_num_threads(2)
    yield
    th.set_num_threads(threads)


@pytest.mark.parametrize("name", sorted(BEFORE))
@pytest.mark.slow
def test_one_arena_gives_the_rounds_csv_of_before(name, tmp_path, two_threads, matches_fixture):
    out = tmp_path / name
    assert main(TINY + BEFORE[name] + ["--n-envs", "1", "--out", str(out)]) == 0
    expected = _rows(DATA / f"{name}.csv")
    assert any(int(row["gradient_steps"]) for row in expected)  # the runs train, not only warm up
    matches_fixture(_rows(out / "rounds.csv"), expected)


@pytest.mark.slow
def test_several_arenas_train_and_resume(tmp_path):
    out = tmp_path / "run"
    args = ["--seed", "4", "--n-envs", "3"] + TINY
    assert main(args + ["--rounds", "1", "--out", str(out)]) == 0
    rows = _rows(out / "rounds.csv")
    assert json.loads((out / "config.json").read_text())["n_envs"] == 3
    # round 1 trains both teams, each until 3 episodes ended (about 300 steps each), 3 transitions a step
    assert int(rows[0]["env_steps"]) >= 2 * 3 * 300 and int(rows[0]["gradient_steps"]) > 0
    assert main(args + ["--rounds", "2", "--out", str(out), "--resume"]) == 0
    resumed = _rows(out / "rounds.csv")
    assert resumed[:1] == rows and len(resumed) == 2
    fresh = tmp_path / "fresh"
    assert main(args + ["--rounds", "2", "--out", str(fresh)]) == 0
    assert _rows(fresh / "rounds.csv") == resumed  # a resumed run replays exactly
    # the arena count is part of what a run computes
    assert main(["--seed", "4", "--n-envs", "2"] + TINY + ["--rounds", "4", "--out", str(out), "--resume"]) == 2


@pytest.mark.slow
def test_stop_counts_episodes_over_all_arenas(tmp_path):
    config = LeagueConfig(seed=1, n_envs=4, episodes_per_round=2, quiet=True,
                          preset_overrides={"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 50})
    league = League(config, tmp_path)
    model = league.models["red"]
    steps, updates = league.train_team("red", 1, FrozenPolicy.from_model(league.models["blue"]))
    assert league.train_envs["red"].num_envs == 4 and model.replay_buffer.n_envs == 4
    assert steps == model.num_timesteps and steps % 4 == 0  # arena steps: 4 transitions a step
    assert model._episode_num >= 8  # 4 arenas x 2 episodes in all
    assert updates > 0
    league.close()


@pytest.mark.parametrize("value", ["0", "-2"])
def test_bad_n_envs_exits_2(value, tmp_path, capsys):
    assert main(["--n-envs", value, "--out", str(tmp_path / "x")]) == 2
    assert "n-envs must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    with pytest.raises(LeagueError, match="n-envs"):
        LeagueConfig(n_envs=int(value))
