"""The league over other scenarios: a short mpe2_simple_tag league runs, resumes and reports, and a
user-registered tiny scenario runs through the league."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from selfplay import scenarios
from selfplay.analysis.report import write_report
from selfplay.league import LeagueConfig, LeagueError, main, run_league
from selfplay.league.metrics import read_rounds
from selfplay.teamview.snapshots import load_policy
from selfplay.teamview.team_env import TeamEnv

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 2000,
               "output_init_scale": None}


def rows_of(path: Path):
    with open(path / "rounds.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def without_times(rows):
    return [{k: v for k, v in r.items() if k not in ("train_seconds", "eval_seconds")} for r in rows]


@pytest.mark.slow
def test_a_short_simple_tag_league_runs_resumes_and_reports(tmp_path):
    def config(rounds):
        return LeagueConfig(scenario="mpe2_simple_tag", mode="simultaneous", rounds=rounds, seed=2, episodes_per_round=1,
                            preset_overrides=dict(TINY_PRESET), quiet=True)

    run_league(config(2), tmp_path / "run")
    first = rows_of(tmp_path / "run")
    assert list(first[0]) == ["round", "adversary_reward", "good_reward", "winner", "trained", "train_seconds",
                              "eval_seconds", "env_steps", "gradient_steps", "touches", "adversary_rating",
                              "adversary_rating_sigma", "good_rating", "good_rating_sigma"]
    assert first[0]["good_rating"] != "" and first[1]["good_rating"] == ""  # round 1 is rated, round 2 is not
    assert [r["trained"] for r in first] == ["adversary+good"] * 2
    assert all(int(r["env_steps"]) == 50 for r in first)  # one 25-step episode per team
    # teams of different sizes get models of different sizes
    adversary = load_policy(tmp_path / "run" / "snapshots" / "adversary" / "round_002.safetensors")
    good = load_policy(tmp_path / "run" / "snapshots" / "good" / "round_002.safetensors")
    assert (adversary.n_agents, adversary.local_obs_dim, good.n_agents, good.local_obs_dim) == (3, 16, 1, 14)
    assert adversary.action_space.shape == (15,) and good.action_space.shape == (5,)
    # a snapshot file is an opponent where it fits the enemy's side, and refused where it does not
    adversary_file = tmp_path / "run" / "snapshots" / "adversary" / "round_002.safetensors"
    prey = TeamEnv("good", adversary_file, scenario="mpe2_simple_tag")
    prey.reset(seed=0)
    prey.step(prey.action_space.sample())
    with pytest.raises(ValueError, match="shape"):
        TeamEnv("adversary", adversary_file, scenario="mpe2_simple_tag")
    run_league(config(4), tmp_path / "run", resume=True)
    resumed = rows_of(tmp_path / "run")
    run_league(config(4), tmp_path / "straight")
    assert without_times(resumed) == without_times(rows_of(tmp_path / "straight"))
    assert without_times(resumed[:2]) == without_times(first)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["all"]["adversary_wins"] + summary["all"]["good_wins"] + summary["all"]["ties"] == 4
    assert summary["all"]["touches"] == sum(int(r["touches"]) for r in resumed)
    written = write_report(tmp_path / "run")
    text = Path(written["report_md"]).read_text()
    assert "mpe2_simple_tag" in text


def test_league_refuses_bad_scenario_input(tmp_path):
    with pytest.raises(LeagueError, match="unknown scenario"):
        LeagueConfig(scenario="nope")
    with pytest.raises(LeagueError, match="--obstacle-speed applies to the UAV scenario only"):
        LeagueConfig(scenario="mpe2_simple_tag", obstacle_speed=0.1)
    with pytest.raises(LeagueError, match="--env"):
        LeagueConfig(scenario="mpe2_simple_tag", env={"no_such_keyword": 1})
    with pytest.raises(LeagueError, match="potential_shaping"):
        LeagueConfig(scenario="mpe2_simple_tag", training_overrides={"potential_shaping": True})
    assert main(["--scenario", "nope", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


class CatsAndMice(ParallelEnv):
    """Two cats chase one mouse on a line: each agent moves by its action, cats earn -distance to the mouse,
    the mouse earns its distance to the nearest cat; 12 steps."""

    metadata = {"name": "cats_and_mice_v0"}

    def __init__(self, steps: int = 12):
        self.possible_agents = ["cat_0", "cat_1", "mouse_0"]
        self.steps = steps
        self._obs = {a: spaces.Box(-10.0, 10.0, (2 if a.startswith("cat") else 3,), np.float32)
                     for a in self.possible_agents}
        self._act = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def observation_space(self, agent):
        return self._obs[agent]

    def action_space(self, agent):
        return self._act

    def _observe(self):
        x = self.x
        return {"cat_0": np.array([x[0], x[2] - x[0]], np.float32), "cat_1": np.array([x[1], x[2] - x[1]], np.float32),
                "mouse_0": np.array([x[2], x[0] - x[2], x[1] - x[2]], np.float32)}

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self.x = rng.uniform(-3, 3, 3)
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions):
        for k, agent in enumerate(self.possible_agents):
            self.x[k] = np.clip(self.x[k] + 0.3 * float(np.asarray(actions[agent])[0]), -9, 9)
        self.t += 1
        gap = min(abs(self.x[0] - self.x[2]), abs(self.x[1] - self.x[2]))
        rewards = {"cat_0": -gap, "cat_1": -gap, "mouse_0": gap}
        done = self.t >= self.steps
        obs = self._observe()
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, {a: {} for a in obs}


@pytest.fixture
def cats_and_mice():
    scenario = scenarios.register(scenarios.Scenario(
        name="test_cats_and_mice", teams=("cats", "mice"), make_env=CatsAndMice,
        team_of=lambda agent: "cats" if agent.startswith("cat") else "mice", fact_columns=("close_steps",),
        step_facts=lambda env, rewards: {"close_steps": int(rewards["mouse_0"] < 0.5)}))
    yield scenario
    scenarios.unregister("test_cats_and_mice")


def test_a_registered_user_scenario_runs_through_the_league(tmp_path, cats_and_mice):
    assert "test_cats_and_mice" in scenarios.names()
    config = LeagueConfig(scenario="test_cats_and_mice", rounds=3, seed=4, preset_overrides=dict(TINY_PRESET),
                          quiet=True, env={"steps": 12})
    rows = run_league(config, tmp_path / "run")
    assert [r["round"] for r in rows] == [1, 2, 3]
    assert rows[0]["trained"] == "cats+mice"
    for previous, row in zip(rows, rows[1:]):  # semi-static: the last loser trains
        assert row["trained"] == {"cats": "mice", "mice": "cats", "tie": "cats+mice"}[previous["winner"]]
    typed = read_rounds(tmp_path / "run")
    assert set(typed[0]) >= {"cats_reward", "mice_reward", "close_steps"}
    assert all(0 <= r["close_steps"] <= 12 for r in typed)
    # the mouse's reward is the cats' loss, shared: the evaluation totals show it
    for row in rows:
        assert row["mice_reward"] == pytest.approx(-row["cats_reward"] / 2)
    cats = load_policy(tmp_path / "run" / "snapshots" / "cats" / "round_003.safetensors")
    mice = load_policy(tmp_path / "run" / "snapshots" / "mice" / "round_003.safetensors")
    assert (cats.n_agents, cats.local_obs_dim, mice.n_agents, mice.local_obs_dim) == (2, 2, 1, 3)
    state = json.loads((tmp_path / "run" / "config.json").read_text())
    assert state["scenario"] == "test_cats_and_mice" and state["run_name"].startswith("test_cats_and_mice_")
