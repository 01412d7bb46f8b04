"""Search as the league's teacher (``--training teacher=search``): behaviour cloning of a planner's actions."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch as th

import selfplay.teamview.teacher as teacher_module
from envs.config import UAVConfig
from selfplay.league import LeagueConfig, main, run_league
from selfplay.league.config import PURPOSE
from selfplay.league.training import make_team_env, make_team_model, seed_training, teacher_phase, train_team
from selfplay.teamview.search import SearchConfig
from selfplay.teamview.seeding import derive_seed
from selfplay.teamview.teacher import ActorTeacher, find_teacher, residual_target
from selfplay.teamview.training import TrainingConfig, make_training_env, training_config

TINY_ENV = {"max_steps": 40}
TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}
TEACHER = {"teacher": "search"}


@pytest.fixture(autouse=True)
def tiny_search(monkeypatch):
    """A tiny planner for the teacher (the default one plans 32 candidates over 20 steps)."""
    monkeypatch.setattr(teacher_module, "TEACHER_SEARCH", SearchConfig(candidates=4, horizon=5, replan_every=5))


def tiny(rounds=2, training=None, **kw):
    return LeagueConfig(mode="semi-static", rounds=rounds, seed=kw.pop("seed", 3), env=dict(TINY_ENV),
                        preset_overrides=dict(TINY_PRESET), training_overrides=dict(training or {}), quiet=True,
                        **kw)


def rows_of(out: Path):
    with open(out / "rounds.csv") as handle:
        return [{k: v for k, v in r.items() if k not in ("train_seconds", "eval_seconds")}
                for r in csv.DictReader(handle)]


def _train(training, steps=80):
    return train_team("red", "intercept", steps=steps, seed=5, preset=dict(TINY_PRESET), training=training,
                      env=dict(TINY_ENV))


# ---------------------------------------------------------------------------------------------- (1) it teaches
def test_teacher_changes_the_actor_and_its_loss_falls_on_the_labels():
    taught, plain = _train(TEACHER), _train({})
    teacher = find_teacher(taught.get_env())
    assert teacher is not None and find_teacher(plain.get_env()) is None
    assert len(teacher.labels) == 80 // 5 + 1  # steps 0, 5, ..., 40 of each 40-step episode, none at its end
    observations, targets = teacher.labels.arrays()
    assert observations.shape[1:] == taught.observation_space.shape and targets.shape[1:] == taught.action_space.shape
    assert np.all(np.abs(targets) <= 1.0)
    taught_actor, plain_actor = taught.policy.actor.state_dict(), plain.policy.actor.state_dict()
    assert any(not th.equal(taught_actor[k], plain_actor[k]) for k in taught_actor)

    # a few actor updates with the behaviour-cloning gradient alone: its loss falls on the labelled states
    actor = taught.policy.actor
    with ActorTeacher(taught, teacher) as bc:
        for _ in range(5):
            actor.optimizer.zero_grad(set_to_none=True)
            actor.optimizer.step()
    assert len(bc.losses) == 5
    assert all(later < earlier for earlier, later in zip(bc.losses, bc.losses[1:])), bc.losses


def test_the_target_inverts_the_residual_composition():
    prior = np.array([0.5, -0.2, 0.9, 0.0])
    flown = np.array([0.6, -0.2, 1.0, -1.0])
    target = residual_target(flown, prior, 0.25)
    np.testing.assert_allclose(target, [0.4, 0.0, 0.4, -1.0], atol=1e-6)  # 0.9 + 0.25 * 0.4 = 1: the bound
    assert np.allclose(np.clip(prior + 0.25 * target, -1, 1)[:3], flown[:3], atol=1e-6)
    np.testing.assert_array_equal(residual_target(flown, None, 1.0), flown.astype(np.float32))


# ---------------------------------------------------------------------------------------------- (2) own streams
def test_labels_never_read_the_env_hit_stream_and_the_planner_is_seeded_from_run_round_team():
    training = training_config(overrides=TEACHER)
    env = make_training_env("red", training, gamma=0.95, env_config=UAVConfig(max_steps=40), opponent="intercept")
    teacher = find_teacher(env)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    hits = env.unwrapped.game.parallel_env
    teacher.start_round(7, 8)
    before = hits.np_random.bit_generator.state
    first = teacher.label_of(obs)
    assert hits.np_random.bit_generator.state == before  # nothing drawn from the env's generator
    hits.np_random = np.random.default_rng(12345)  # the same state, another hit stream
    teacher.start_round(7, 8)
    np.testing.assert_array_equal(teacher.label_of(obs), first)

    config = tiny(training=TEACHER)
    league_env = make_team_env(config, "blue")
    model = make_team_model(config, "blue", league_env)
    seed_training(model, 0)
    seeds = set()
    for round_index in (1, 2):
        with teacher_phase(config, model, round_index, "blue"):
            search = find_teacher(model.get_env()).search
            assert search.config.seed == derive_seed(config.seed, PURPOSE["teacher"], round_index, 1, 0)
            seeds.add(search.config.seed)
    assert len(seeds) == 2 and derive_seed(config.seed, PURPOSE["teacher"], 1, 0, 0) not in seeds


# ---------------------------------------------------------------------------------------------- (3) off by default
def test_no_teacher_by_default_and_teacher_none_is_the_same_run(tmp_path):
    assert training_config().teacher is None
    assert find_teacher(make_team_env(tiny(), "red")) is None  # no wrapper, so no hook and no labels
    run_league(tiny(), tmp_path / "absent")
    run_league(tiny(training={"teacher": "none"}), tmp_path / "none")
    assert rows_of(tmp_path / "absent") == rows_of(tmp_path / "none")
    recorded = json.loads((tmp_path / "absent" / "config.json").read_text())["training_resolved"]
    assert not any(key.startswith("teacher") for key in recorded)  # the record is what it was before
    run_league(tiny(training={**TEACHER, "teacher_weight": 0.5}), tmp_path / "on")
    recorded = json.loads((tmp_path / "on" / "config.json").read_text())["training_resolved"]
    assert (recorded["teacher"], recorded["teacher_weight"], recorded["teacher_every"]) == ("search", 0.5, None)
    assert rows_of(tmp_path / "on") != rows_of(tmp_path / "absent")  # the comparison sees a teacher


# ---------------------------------------------------------------------------------------------- (4) bad settings
@pytest.mark.parametrize("settings, field", [
    ({"teacher": "mcts"}, "teacher"),
    ({"teacher": "search", "teacher_weight": 0.0}, "teacher_weight"),
    ({"teacher": "search", "teacher_weight": -1.0}, "teacher_weight"),
    ({"teacher": "search", "teacher_weight": math.nan}, "teacher_weight"),
    ({"teacher": "search", "teacher_weight": True}, "teacher_weight"),
    ({"teacher": "search", "teacher_every": 0}, "teacher_every"),
    ({"teacher": "search", "teacher_every": 2.5}, "teacher_every"),
    ({"teacher_weight": 2.0}, "teacher_weight"),
])
def test_bad_teacher_settings_are_refused_naming_the_field(settings, field):
    with pytest.raises(ValueError, match=field):
        TrainingConfig(**settings)


@pytest.mark.parametrize("args, message", [
    (["--training", "teacher=mcts"], "teacher"),
    (["--training", "teacher=search", "--training", "teacher_weight=0"], "teacher_weight"),
    (["--training", "teacher=search", "--n-envs", "2"], "n-envs"),
    (["--training", "teacher=search", "--algo", "mappo"], "mappo"),
])
def test_bad_teacher_flags_exit_2_with_one_line(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert main(["--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


# ---------------------------------------------------------------------------------------------- (5) resume
@pytest.mark.slow
def test_a_league_with_a_teacher_resumes_as_a_straight_one(tmp_path):
    straight = run_league(tiny(rounds=3, training=TEACHER), tmp_path / "straight")
    run_league(tiny(rounds=2, training=TEACHER), tmp_path / "resumed")
    resumed = run_league(tiny(rounds=3, training=TEACHER), tmp_path / "resumed", resume=True)
    assert len(straight) == len(resumed) == 3
    assert rows_of(tmp_path / "straight") == rows_of(tmp_path / "resumed")
    from selfplay.teamview.snapshots import load_policy

    for team in ("red", "blue"):
        a = load_policy(tmp_path / "straight" / "snapshots" / team / "round_003.safetensors").actor.state_dict()
        b = load_policy(tmp_path / "resumed" / "snapshots" / team / "round_003.safetensors").actor.state_dict()
        assert all(th.equal(a[k], b[k]) for k in a), team
