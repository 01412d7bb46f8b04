"""The Python front door: ``selfplay.train_team``, ``selfplay.play_match``, ``run_league``, ``load_snapshot``.

``train_team`` builds the env and the model through the league's own functions, so for the same seed, preset and
opponent it gives the league's model bit for bit; ``make_model`` refuses training settings the env does not apply;
``play_match`` plays the league's evaluation episode; a ``MatchResult`` is keyed by the scenario's team names.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import selfplay
from envs.config import UAVConfig
from envs.observations import EXTENDED_ALIVE, EXTENDED_DONE, obs_dim
from policies.presets import applied_training, make_model
from selfplay.league import League, LeagueConfig, run_league
from selfplay.league.config import PURPOSE
from selfplay.league.training import make_team_env, make_team_model, seed_training
from selfplay.teamview.match import MatchResult, play_episode
from selfplay.teamview.opponents import FrozenPolicy, IdleTeam, InterceptTeam, NoisyTeam
from selfplay.teamview.seeding import derive_seed
from selfplay.teamview.team_env import TeamEnv
from selfplay.teamview.training import TrainingConfig, make_training_env, training_config

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 2000}
TINY_ENV = {"max_steps": 40}


def parameters(model) -> dict[str, th.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def assert_same_parameters(a, b) -> None:
    first, second = parameters(a), parameters(b)
    assert first.keys() == second.keys()
    for key in first:
        assert th.equal(first[key], second[key]), key


def test_train_team_is_the_leagues_model_and_training_bit_for_bit(tmp_path):
    config = LeagueConfig(seed=5, env=dict(TINY_ENV), preset_overrides=dict(TINY_PRESET), quiet=True)
    league = League(config, tmp_path / "run")
    untrained = selfplay.train_team("red", opponent="intercept", steps=0, seed=5, preset=TINY_PRESET, env=TINY_ENV)
    assert_same_parameters(untrained, league.models["red"])
    assert untrained.policy.action_prior == "intercept" and untrained.policy.action_prior_scale == 0.25

    trained = selfplay.train_team("red", opponent="intercept", steps=60, seed=5, preset=TINY_PRESET, env=TINY_ENV)
    env = make_team_env(config, "red")
    env.unwrapped.set_opponent("intercept")
    model = make_team_model(config, "red", env)
    seed_training(model, derive_seed(5, PURPOSE["train"], 1, 0))
    model.learn(60, reset_num_timesteps=False)
    assert_same_parameters(trained, model)
    assert trained.num_timesteps == 60 and trained._n_updates > 0
    assert not all(th.equal(a, b) for a, b in zip(parameters(trained).values(), parameters(untrained).values()))


def test_train_team_refuses_bad_input():
    with pytest.raises(ValueError, match="team must be one of"):
        selfplay.train_team("green", steps=0)
    with pytest.raises(ValueError, match="steps"):
        selfplay.train_team("red", steps=-1)
    with pytest.raises(ValueError, match="unknown training field"):
        selfplay.train_team("red", steps=0, training={"attack_bonus": 1.0})


def test_make_model_refuses_training_settings_the_env_does_not_apply():
    training = LeagueConfig().training()
    bare = TeamEnv("red", "idle", max_steps=20)
    with pytest.raises(ValueError, match="action_prior"):
        make_model(LeagueConfig().preset(), bare, training=training)
    shaped_only = TeamEnv("red", "idle", max_steps=20, shaping_gamma=0.95)
    with pytest.raises(ValueError, match="zero_sum"):
        make_model("maddpg", shaped_only, training={"zero_sum": True})
    with pytest.raises(ValueError, match="gamma"):
        make_model(LeagueConfig(preset_overrides={"gamma": 0.9}).preset(), shaped_only)
    # built by the one function, the env applies what the model is told, and the policy records the prior
    env = make_training_env("red", training, gamma=0.95, env_config={"max_steps": 20})
    assert applied_training(env) == {**training.to_dict(), "shaping_gamma": 0.95}
    model = make_model("maddpg", env, training=training, actor_hidden=(8,), critic_hidden=(8,))
    assert model.policy.action_prior == "intercept" and model.policy.action_prior_scale == 0.25
    # a bare env gives a bare policy: the model cannot train one task and play another
    assert make_model("maddpg", bare, actor_hidden=(8,), critic_hidden=(8,)).policy.action_prior is None


def test_training_config_validates_and_resolves_the_scenario_defaults():
    assert training_config() == TrainingConfig("intercept", 0.25, True, True)
    assert training_config(overrides={"action_prior": None}) == TrainingConfig(None, 1.0, True, True)
    assert training_config("mpe2_simple_tag").potential_shaping is False
    with pytest.raises(ValueError, match="action_prior_scale"):
        TrainingConfig(action_prior_scale=0.5)
    with pytest.raises(ValueError, match="zero_sum"):
        TrainingConfig(zero_sum="yes")
    with pytest.raises(ValueError, match="flies drones"):
        training_config("mpe2_simple_tag", {"action_prior": "intercept"})


def test_play_match_plays_the_leagues_evaluation_episode(tmp_path):
    config = LeagueConfig(seed=4, rounds=2, env=dict(TINY_ENV), preset_overrides=dict(TINY_PRESET), quiet=True)
    rows = run_league(config, tmp_path / "run")
    sigma = config.resolved_eval_noise
    for row in rows:
        r = row["round"]
        red = selfplay.load_snapshot(tmp_path / "run", "red", round=r)
        blue = selfplay.load_snapshot(tmp_path / "run", "blue", round=r)
        result = selfplay.play_match(red, blue, seed=derive_seed(4, PURPOSE["eval"], r, 0), noise=sigma,
                                     noise_seeds=(derive_seed(4, PURPOSE["noise"], r, 0, 0),
                                                  derive_seed(4, PURPOSE["noise"], r, 0, 1)))
        assert isinstance(result, MatchResult)
        assert result.rewards == {"red": row["red_reward"], "blue": row["blue_reward"]}
        assert result.winner == row["winner"]
        assert {k: result.facts[k] for k in ("red_kills", "blue_kills")} == {k: row[k] for k in ("red_kills",
                                                                                               "blue_kills")}
    # the env config came from the snapshots (40 steps), not the defaults (a 40-step episode at most)
    assert result.steps <= TINY_ENV["max_steps"]
    # the latest snapshot and the listing
    entries = selfplay.list_snapshots(tmp_path / "run")
    assert [(e.team, e.round) for e in entries if e.team == "red"] == [("red", 1), ("red", 2)]
    latest = selfplay.load_snapshot(tmp_path / "run", "red")
    assert latest.snapshot.round == 2


def test_play_match_refuses_snapshots_of_two_configs(tmp_path):
    for name, steps in (("a", 30), ("b", 40)):
        run_league(LeagueConfig(rounds=1, env={"max_steps": steps}, preset_overrides=dict(TINY_PRESET), quiet=True),
                   tmp_path / name)
    red = tmp_path / "a" / "snapshots" / "red" / "round_001.safetensors"
    blue = tmp_path / "b" / "snapshots" / "blue" / "round_001.safetensors"
    with pytest.raises(ValueError, match="different env configs"):
        selfplay.play_match(str(red), str(blue), seed=1)
    played = selfplay.play_match(str(red), str(blue), {"max_steps": 30}, seed=1)  # the caller says which
    assert played.steps <= 30
    with pytest.raises(ValueError, match="noise"):
        selfplay.play_match("idle", "idle", noise=-1.0)
    with pytest.raises(ValueError, match="does not exist"):
        selfplay.play_match(str(tmp_path / "missing.safetensors"), "idle")


def test_play_match_of_mpe_tag_is_keyed_by_its_own_teams():
    result = selfplay.play_match("random", "idle", {"max_cycles": 15}, seed=2, scenario="mpe2_simple_tag")
    assert result.teams == ("adversary", "good")
    assert set(result.rewards) == {"adversary", "good"} and "red" not in result.rewards
    assert result.winner in ("adversary", "good", "tie") and result.steps == 15
    assert "touches" in result.facts
    with pytest.raises(ValueError, match="flies drones"):
        selfplay.play_match("intercept", "idle", scenario="mpe2_simple_tag")


def test_play_episode_is_the_one_loop_and_seeds_reproduce():
    env = TeamEnv("red", "idle", max_steps=30)
    first = play_episode(env, NoisyTeam(IdleTeam(12), 0.2, seed=1), "intercept", 7)
    again = play_episode(env, NoisyTeam(IdleTeam(12), 0.2, seed=1), "intercept", 7)
    assert first == again
    assert first.margin == first.rewards["red"] - first.rewards["blue"]
    steps = []
    play_episode(env, IdleTeam(12), "idle", 3,
                 on_step=lambda env, action, done: steps.append((action is None, done)))
    assert steps[0] == (True, False) and steps[-1][1] is True and not any(d for _, d in steps[:-1])


def perturb_actor(model, seed=0, scale=0.3):
    """Move every actor weight by a fixed random amount: the presets start the actor's last layer at zero (every
    residual 0), under which a policy flown over its prior and the prior alone cannot be told apart."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in model.policy.actor.parameters():
            p.add_(th.randn(p.shape, generator=generator, dtype=p.dtype) * scale)


def steering_observations(team: str, rows: int = 8) -> np.ndarray:
    """``rows`` team observations of the tiny scenario's start in which every drone has a live enemy ahead of it
    within the intercept radius (so the prior turns it), each at its own random place and drone velocity."""
    config = UAVConfig(**TINY_ENV)
    n, local = config.n_per_team, obs_dim(config.obs_mode)
    start, _ = TeamEnv(team, "idle", **TINY_ENV).reset(seed=0)
    batch = np.repeat(start[None], rows, axis=0)
    g = np.random.default_rng(0)
    for b in range(rows):
        for k in range(n):
            drone = batch[b, k * local:(k + 1) * local]  # a view: the edits land in the batch
            assert drone[EXTENDED_ALIVE] == 1.0 and drone[EXTENDED_DONE] == 0.0
            heading = drone[0:2] / np.linalg.norm(drone[0:2])  # toward the drone's target
            turn = g.uniform(-1.0, 1.0)
            rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
            drone[12:14] = g.uniform(0.4, 1.2) * rotation @ heading  # the nearest enemy, < 1.5 m and ahead
            drone[14] = g.uniform(-0.3, 0.3)
            drone[9:12] = g.uniform(0.05, 0.3) * np.array([*(rotation.T @ heading), g.uniform(-0.3, 0.3)])
    return batch


def test_frozen_policy_of_a_model_plays_its_prior(tmp_path):
    """A model trained over the intercept prior is played over it: the frozen policy flies
    ``clip(intercept(obs) + 0.25 * residual, -1, 1)``, the residual being the model's own deterministic action."""
    model = selfplay.train_team("blue", opponent="idle", steps=0, seed=1, preset=TINY_PRESET, env=TINY_ENV)
    assert (model.policy.action_prior, model.policy.action_prior_scale) == ("intercept", 0.25)
    obs = steering_observations("blue")
    # the intercept rule alone, from a fresh memory (as a fresh frozen policy's prior starts)
    prior = InterceptTeam(UAVConfig(**TINY_ENV)).actions(obs).reshape(len(obs), -1)
    assert np.abs(prior).max() > 0.5  # the rule turns the drones
    # the untrained residual is 0: the frozen policy flies the prior itself
    assert not model.predict(obs, deterministic=True)[0].any()
    np.testing.assert_array_equal(FrozenPolicy.from_model(model).predict(obs)[0], prior.astype(np.float32))
    # a non-zero residual is added over the prior at the policy's scale
    perturb_actor(model)
    residual = model.predict(obs, deterministic=True)[0]
    assert np.abs(residual).max() > 0.5
    played = FrozenPolicy.from_model(model).predict(obs)[0]
    np.testing.assert_allclose(played, np.clip(prior + 0.25 * residual.astype(np.float64), -1.0, 1.0),
                               rtol=0, atol=1e-6)
    assert np.abs(played - prior).max() > 0.1 and np.abs(played - residual).max() > 0.1

    # a bare model plays its own actor: its (non-zero) action, bit for bit
    bare = selfplay.train_team("blue", opponent="idle", steps=0, seed=1, preset=TINY_PRESET, env=TINY_ENV,
                               training={"action_prior": None})
    assert FrozenPolicy.from_model(bare).prior is None
    perturb_actor(bare)
    expected = bare.predict(obs, deterministic=True)[0]
    assert np.abs(expected).max() > 0.5
    np.testing.assert_array_equal(FrozenPolicy.from_model(bare).predict(obs)[0], expected)
    for row in obs[:2]:  # one observation at a time too
        np.testing.assert_array_equal(FrozenPolicy.from_model(bare).predict(row)[0],
                                      bare.predict(row, deterministic=True)[0])
