"""The scripted ``intercept`` team (its memory of the last offset, its episode reset, batches) and the action
prior that lets a learner fly a residual over it (:mod:`selfplay.teamview.action_prior`)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th

from envs.config import UAVConfig
from envs.observations import EXTENDED_STEPS_LEFT
from selfplay.analysis.replay import record_match
from selfplay.teamview.action_prior import ACTION_PRIORS, PriorActionEnv, make_prior
from selfplay.teamview.opponents import SCRIPTED_TEAMS, IdleTeam, InterceptTeam, PriorTeam, make_opponent
from selfplay.teamview.team_env import TeamEnv

ONE = UAVConfig(n_per_team=1)


def _one_drone_obs(enemy, velocity=(0.2, 0.0, 0.0), steps_left=0.5) -> np.ndarray:
    local = np.zeros(31)
    local[0:3] = (5.0, 0.0, 0.0)     # the target ahead (+x)
    local[9:12] = velocity
    local[12:15] = enemy
    local[EXTENDED_STEPS_LEFT] = steps_left
    local[29] = 1.0                  # alive
    return np.concatenate([local, np.zeros(90)])


def test_intercept_is_a_named_scripted_team():
    assert "intercept" in SCRIPTED_TEAMS and "intercept" in ACTION_PRIORS
    assert isinstance(make_opponent("intercept", 12), InterceptTeam)
    assert isinstance(TeamEnv("blue", "intercept").opponent, InterceptTeam)
    with pytest.raises(ValueError, match="intercept_radius"):
        InterceptTeam(UAVConfig(), intercept_radius=0.0)
    with pytest.raises(ValueError, match="unknown action prior 'chase'"):
        make_prior("chase", UAVConfig())


def test_intercept_turns_onto_an_enemy_ahead_within_its_radius_only():
    team = InterceptTeam(ONE)
    ahead = team.predict(_one_drone_obs((0.5, 0.5, 0.0)))[0]
    assert ahead[1] == 1.0 and ahead[0] == 0.0  # 45° to the left: the full 15° yaw offset
    for enemy in ((2.0, 0.5, 0.0), (-0.5, 0.3, 0.0)):  # beyond 1.5 m; behind the drone
        assert np.all(InterceptTeam(ONE).predict(_one_drone_obs(enemy))[0] == 0.0)


def test_intercept_subtracts_its_last_offset_and_forgets_it_at_a_new_episode():
    team = InterceptTeam(ONE)
    yaw_step = np.deg2rad(ONE.max_yaw_step_deg)
    small = (np.cos(0.1), np.sin(0.1), 0.0)  # the enemy 0.1 rad to the left of the velocity
    first = team.predict(_one_drone_obs(small))[0]
    assert first[1] == pytest.approx(0.1 / yaw_step, rel=1e-6)
    # the velocity now points at the enemy, flown with that offset: the flow lies 0.1 rad to the right
    turned = (0.2 * np.cos(0.1), 0.2 * np.sin(0.1), 0.0)
    second = team.predict(_one_drone_obs(small, velocity=turned))[0]
    assert second[1] == pytest.approx(first[1], rel=1e-5)
    fresh = team.predict(_one_drone_obs(small, velocity=turned, steps_left=1.0))[0]
    assert fresh[1] == pytest.approx(0.0, abs=1e-6)  # a new episode: no offset remembered
    team.remember(np.array([0.0, 0.5, 0.0]))
    told = team.predict(_one_drone_obs(small, velocity=turned))[0]
    assert told[1] == pytest.approx(0.5 + 0.1 / yaw_step - 0.1 / yaw_step, rel=1e-5)


def test_intercept_batches_keep_one_memory_per_row():
    env = TeamEnv("red", "idle")
    obs_a, _ = env.reset(seed=3)
    single_a, single_b, batch = InterceptTeam(UAVConfig()), InterceptTeam(UAVConfig()), InterceptTeam(UAVConfig())
    other = TeamEnv("red", "idle")
    obs_b, _ = other.reset(seed=4)
    steered = 0
    for _ in range(150):  # both episodes run longer
        a, b = single_a.predict(obs_a)[0], single_b.predict(obs_b)[0]
        both = batch.predict(np.stack([obs_a, obs_b]))[0]
        assert np.array_equal(both, np.stack([a, b]))
        steered += np.count_nonzero(both)
        obs_a, *_ = env.step(a)
        obs_b, *_ = other.step(b)
    assert steered > 0


def test_a_zero_residual_over_the_prior_flies_the_intercept_team():
    config = UAVConfig()
    env = PriorActionEnv(TeamEnv("red", "idle", config=config), "intercept")
    obs, _ = env.reset(seed=7)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(np.zeros(12))
        total += reward
        done = terminated or truncated
    zero_policy = PriorTeam(IdleTeam(12), make_prior("intercept", config))
    over = record_match(zero_policy, "idle", config, seed=7, noise=0.0, record=False)
    assert total == over["rewards"]["red"]  # training's env and play's PriorTeam fly alike, bit for bit
    # the team alone remembers its float64 offsets, the prior the float32 joint action flown: the last bits
    alone = record_match("intercept", "idle", config, seed=7, noise=0.0, record=False)
    assert total == pytest.approx(alone["rewards"]["red"], rel=1e-9)


def test_the_prior_env_adds_and_clips_and_needs_a_reset():
    env = PriorActionEnv(TeamEnv("red", "idle"), "intercept")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(12))
    plain = TeamEnv("red", "idle")
    obs, _ = env.reset(seed=0)
    assert np.array_equal(obs, plain.reset(seed=0)[0])
    prior = InterceptTeam(UAVConfig())
    for _ in range(120):  # until the drones meet: the prior steers, and the sum clips
        action = np.full(12, 0.75, dtype=np.float32)
        flown = np.clip(prior.actions(obs).reshape(-1) + action, -1.0, 1.0).astype(np.float32)
        prior.remember(flown)
        obs, reward, *_ = env.step(action)
        plain_obs, plain_reward, *_ = plain.step(flown)
        assert np.array_equal(obs, plain_obs) and reward == plain_reward
    assert env.observation_space == env.env.observation_space and env.action_space == env.env.action_space


def _tiny_model(env, prior):
    from policies.presets import make_model

    from selfplay.teamview.team_env import team_layout

    n, local, _ = team_layout(UAVConfig())
    return make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(8,), critic_hidden=(8,),
                      overrides={"buffer_size": 100}, training={"action_prior": prior})


def test_a_policy_records_its_prior_and_frozen_copies_fly_over_it(tmp_path):
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.snapshots import save_snapshot

    config = UAVConfig()
    env = PriorActionEnv(TeamEnv("red", "idle", config=config), "intercept")
    model = _tiny_model(env, "intercept")
    assert model.policy.action_prior == "intercept"
    frozen = FrozenPolicy.from_model(model)
    bare_env = TeamEnv("red", "idle", config=config)
    assert isinstance(frozen.prior, InterceptTeam) and FrozenPolicy.from_model(_tiny_model(bare_env, None)).prior is None
    obs, _ = env.reset(seed=5)
    for _ in range(120):
        obs, *_ = env.step(np.zeros(12))
    scripted = InterceptTeam(config)
    # the zero-initialised actor (action 0) over the prior acts as the intercept team, in float32
    assert np.array_equal(frozen.predict(obs)[0], scripted.predict(obs)[0])
    path = tmp_path / "red.safetensors"
    save_snapshot(model, path, ("actor",))
    loaded = FrozenPolicy.load(path)
    assert isinstance(loaded.prior, InterceptTeam)
    batch = np.stack([obs, obs])
    assert np.array_equal(loaded.predict(batch)[0], frozen.predict(batch)[0])
    over = record_match(str(path), "idle", config, seed=2, noise=0.1, record=False)
    again = record_match(PriorTeam(IdleTeam(12), make_prior("intercept", config)), "idle", config, seed=2, noise=0.1,
                       record=False)
    assert over["rewards"] == again["rewards"]


def test_a_bad_prior_is_refused_by_name():
    from selfplay.teamview.training import TrainingConfig

    with pytest.raises(ValueError, match="action_prior"):
        TrainingConfig(action_prior="chase")
    with pytest.raises(ValueError, match="unknown action prior 'chase'"):
        PriorActionEnv(TeamEnv("red", "idle"), "chase")
    env = TeamEnv("red", "idle")
    with pytest.raises(ValueError, match="action_prior"):  # the env flies no prior: the model refuses to record one
        _tiny_model(env, "intercept")


def test_a_league_trains_residuals_over_the_prior_and_its_snapshots_fly_it(tmp_path):
    from selfplay.league import LeagueConfig, LeagueError, run_league
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.snapshots import snapshot_path

    preset = {"actor_hidden": [8], "critic_hidden": [8], "learning_starts": 20, "buffer_size": 500}
    training = {"action_prior": "intercept", "action_prior_scale": 0.5}
    config = LeagueConfig(mode="simultaneous", rounds=2, seed=3, env={"max_steps": 40}, preset_overrides=preset,
                          training_overrides=training, quiet=True)
    rows = run_league(config, tmp_path / "run")
    assert len(rows) == 2 and all(int(r["gradient_steps"]) > 0 for r in rows[1:])
    snapshot = FrozenPolicy.load(snapshot_path(tmp_path / "run", "red", 2))
    assert isinstance(snapshot.prior, InterceptTeam) and snapshot.prior.config.max_steps == 40
    assert snapshot.prior.residual_scale == 0.5  # the league trained and saved the scaled residual
    with pytest.raises(LeagueError, match="action_prior"):
        LeagueConfig(mode="simultaneous", rounds=1, training_overrides=training, quiet=True,
                     scenario="mpe2_simple_tag", env={})


# short episodes in a short arena, as tests/test_team_vec_env.py: episode ends and auto-resets within the test
SHORT = dict(arena_x=4.0, obstacle_x=(2.0, 1.5, 2.5), p_hit=0.9, max_steps=70)


def test_the_vectorized_prior_env_matches_single_prior_envs_through_auto_resets():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from selfplay.teamview.action_prior import PriorActionVecEnv
    from selfplay.teamview.team_vec_env import TeamVecEnv

    config = UAVConfig(**SHORT)
    vec = PriorActionVecEnv(TeamVecEnv("red", "random", num_envs=3, config=config, zero_sum=True), "intercept",
                            scale=0.25)
    dummy = DummyVecEnv([lambda: PriorActionEnv(TeamEnv("red", "random", config=config, zero_sum=True), "intercept",
                                                scale=0.25) for _ in range(3)])
    vec.seed(5)
    dummy.seed(5)
    np.testing.assert_array_equal(vec.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    ended = steered = 0
    for _ in range(200):
        actions = rng.uniform(-1, 1, (3, 12)).astype(np.float32)
        steered += np.count_nonzero(copy.deepcopy(vec.prior).actions(vec._obs))  # a copy: actions() remembers
        obs_v, rew_v, done_v, info_v = vec.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        np.testing.assert_array_equal(obs_v, obs_d)
        np.testing.assert_array_equal(rew_v, rew_d)
        np.testing.assert_array_equal(done_v, done_d)
        for iv, id_ in zip(info_v, info_d):
            if "terminal_observation" in id_:
                np.testing.assert_array_equal(iv["terminal_observation"], id_["terminal_observation"])
                ended += 1
    assert ended >= 6 and steered > 0  # several episodes ended in every arena, and the prior steered
    with pytest.raises(RuntimeError, match="reset"):
        PriorActionVecEnv(TeamVecEnv("red", num_envs=2, config=config), "intercept").step_async(np.zeros((2, 12)))


def test_the_uav_league_trains_over_the_prior_by_default():
    from selfplay.league import LeagueConfig
    from selfplay.scenarios.uav import UAV_BARE_LEARNER, UAV_TRAINING_DEFAULTS

    training = LeagueConfig().training()
    assert (training.action_prior, training.action_prior_scale, training.zero_sum) == ("intercept", 0.25, True)
    assert UAV_TRAINING_DEFAULTS == {"action_prior": "intercept", "action_prior_scale": 0.25, "zero_sum": True}
    bare = LeagueConfig(training_overrides=dict(UAV_BARE_LEARNER)).training()
    assert (bare.action_prior, bare.action_prior_scale, bare.zero_sum) == (None, 1.0, False)  # the scale drops
    assert LeagueConfig(training_overrides={"action_prior_scale": 0.5}).training().action_prior_scale == 0.5
    other = LeagueConfig(scenario="mpe2_simple_tag").training()  # the defaults are the scenario's
    assert (other.action_prior, other.zero_sum) == (None, False)


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.slow
def test_a_fresh_default_league_team_is_the_intercept_team_and_trains_over_it(tmp_path, n_envs):
    from selfplay.league import League, LeagueConfig
    from selfplay.teamview.action_prior import PriorActionVecEnv
    from selfplay.teamview.opponents import FrozenPolicy

    config = LeagueConfig(rounds=2, seed=4, n_envs=n_envs, env=dict(SHORT), quiet=True,
                          preset_overrides={"actor_hidden": [8], "critic_hidden": [8], "learning_starts": 20,
                                            "buffer_size": 2000})
    league = League(config, tmp_path)
    wrapper = league.train_envs["red"] if n_envs == 1 else league.train_envs["red"].venv
    assert isinstance(wrapper, PriorActionEnv if n_envs == 1 else PriorActionVecEnv)
    assert wrapper.prior.residual_scale == 0.25 and league.train_envs["red"].unwrapped.zero_sum
    env = TeamEnv("red", "random", **SHORT)
    obs, _ = env.reset(seed=1)
    fresh, intercept = FrozenPolicy.from_model(league.models["red"]), make_prior("intercept", UAVConfig(**SHORT), 0.25)
    steered = 0
    for _ in range(60):  # the presets' zero-initialised actor: a fresh team flies the prior (a zero residual)
        action = fresh.predict(obs)[0]
        expected = intercept.over(obs, np.zeros(12))
        np.testing.assert_array_equal(action, expected)
        steered += np.count_nonzero(expected)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert steered > 0
    rows = [league.play_round(r) for r in (1, 2)]
    assert sum(row["gradient_steps"] for row in rows) > 0
    league.close()


def test_a_scaled_residual_flies_prior_plus_scale_times_action_in_training_and_play(tmp_path):
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.snapshots import save_snapshot

    config = UAVConfig()
    env = PriorActionEnv(TeamEnv("red", "idle", config=config), "intercept", scale=0.5)
    plain = TeamEnv("red", "idle", config=config)
    obs, _ = env.reset(seed=0)
    plain.reset(seed=0)
    prior = InterceptTeam(config)
    for _ in range(120):  # the env flies clip(prior + 0.5 action): a 0.75 residual moves the prior by 0.375
        action = np.full(12, 0.75, dtype=np.float32)
        flown = np.clip(prior.actions(obs).reshape(-1) + 0.5 * action.astype(np.float64), -1.0, 1.0).astype(np.float32)
        prior.remember(flown)
        obs, reward, *_ = env.step(action)
        plain_obs, plain_reward, *_ = plain.step(flown)
        assert np.array_equal(obs, plain_obs) and reward == plain_reward
    # the policy records the scale; frozen and loaded copies fly it
    from policies.presets import make_model
    from selfplay.teamview.team_env import team_layout

    n, local, _ = team_layout(config)
    model = make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(8,), critic_hidden=(8,),
                       overrides={"buffer_size": 100}, training={"action_prior": "intercept", "action_prior_scale": 0.5})
    assert model.policy.action_prior_scale == 0.5
    with th.no_grad():  # a non-zero actor, so the scale shows
        for parameter in model.policy.actor.parameters():
            parameter.add_(0.05)
    frozen = FrozenPolicy.from_model(model)
    assert frozen.prior.residual_scale == 0.5
    residual = model.policy.predict(obs, deterministic=True)[0]
    assert np.abs(residual).max() > 0.01
    expected = make_prior("intercept", config, 0.5).over(obs, residual)
    assert np.array_equal(frozen.predict(obs)[0], expected)
    path = tmp_path / "red.safetensors"
    save_snapshot(model, path, ("actor",))
    loaded = FrozenPolicy.load(path)
    assert loaded.prior.residual_scale == 0.5 and np.array_equal(loaded.predict(obs)[0], expected)
    unscaled = make_prior("intercept", config).over(obs, residual)
    assert not np.array_equal(unscaled, expected)


def test_a_bad_residual_scale_is_refused_by_name():
    from selfplay.teamview.training import TrainingConfig

    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "half"):
        with pytest.raises(ValueError, match="action_prior_scale"):
            TrainingConfig(action_prior="intercept", action_prior_scale=bad)
    with pytest.raises(ValueError, match="action_prior_scale=0.5 needs an action_prior"):
        TrainingConfig(action_prior_scale=0.5)
    with pytest.raises(ValueError, match="residual_scale"):
        make_prior("intercept", UAVConfig(), 0.0)
    assert TrainingConfig(action_prior="intercept", action_prior_scale=0.5).action_prior_scale == 0.5


def test_a_run_of_the_bare_actor_resumes_only_with_its_flags(tmp_path, capsys):
    from selfplay.league import main

    tiny = ["--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[8]", "--preset", "learning_starts=20",
            "--env", "max_steps=30", "--seed", "2"]
    bare = ["--training", "action_prior=null", "--training", "zero_sum=false"]
    out = tmp_path / "run"
    assert main(tiny + bare + ["--rounds", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(tiny + ["--rounds", "2", "--out", str(out), "--resume"]) == 2  # today's defaults: another learner
    message = capsys.readouterr().err
    assert "training fields: action_prior, action_prior_scale, zero_sum" in message
    assert main(tiny + bare + ["--rounds", "2", "--out", str(out), "--resume"]) == 0



def _plain_rule():
    """``plain_intercept_actions`` of ``benchmarks/bench_throughput.py`` (the rule written plainly, as it was
    before the lean one: the benchmark's baseline)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "bench_throughput", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_throughput.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.plain_intercept_actions

@pytest.mark.slow
def test_the_lean_intercept_rule_gives_the_plain_rules_bits():
    plain_rule = _plain_rule()
    config = UAVConfig()
    steered = 0
    batch = []
    for seed in range(6):
        env = TeamEnv("red", "random", config=config)
        obs, _ = env.reset(seed=seed)
        prior = make_prior("intercept", config, 0.25)
        rng = np.random.default_rng(seed)
        for _ in range(400):
            last = None if prior._last is None else prior._last.copy()
            expected = plain_rule(prior, obs, last)
            got = prior.actions(obs)
            assert np.array_equal(got, expected)
            steered += np.count_nonzero(got)
            prior.remember(np.clip(got.reshape(-1) + 0.25 * rng.uniform(-1, 1, 12), -1, 1))
            batch.append(obs)
            obs, _, terminated, truncated, _ = env.step(prior._last.reshape(-1).astype(np.float32))
            if terminated or truncated:
                break
    assert steered > 20  # the rule turned drones often enough to test the angles
    rows = np.stack(batch[:200])
    assert np.array_equal(InterceptTeam(config).actions(rows), plain_rule(InterceptTeam(config), rows, None))
