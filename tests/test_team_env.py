"""The team view (TeamEnv), frozen opponents, snapshots and the centralized-critic policy on the real env."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from policies import make_model
from selfplay.teamview.opponents import FrozenPolicy, IdleTeam, NoisyTeam, RandomTeam
from selfplay.teamview.snapshots import load_model, load_policy, policy_parameters, save_snapshot
from selfplay.teamview.team_env import TeamEnv, team_layout

TINY = dict(actor_hidden=(16,), critic_hidden=(32,))
SHORT = dict(max_steps=60)


def perturb_actor(model, seed=0, scale=0.3):
    """Move every actor weight by a fixed random amount (the presets start the actor's last layer at zero)."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in model.policy.actor.parameters():
            p.add_(th.randn(p.shape, generator=generator, dtype=p.dtype) * scale)


def tiny_model(env, preset="matd3", seed=0, **overrides):
    n, local, _ = team_layout(env.config)
    merged = {"buffer_size": 5_000, "learning_starts": 20}
    merged.update(overrides)
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=seed, overrides=merged, **TINY)


@pytest.mark.parametrize("team", ["red", "blue"])
@pytest.mark.parametrize("opponent", ["idle", "random"])
def test_env_checkers_pass(team, opponent):
    env = TeamEnv(team, opponent, **SHORT)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)


@pytest.mark.parametrize("team", ["red", "blue"])
def test_observation_layout_is_locals_then_team_state(team):
    env = TeamEnv(team, "random", **SHORT)
    obs, _ = env.reset(seed=3)
    n, local, state = team_layout(env.config)
    assert obs.shape == (n * local + state,) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, 3 * n))
        penv = env.parallel_env
        own = np.flatnonzero(penv.world.team_index == env.team_id)
        for k, i in enumerate(own):  # drone k's slice is its own local observation
            assert np.array_equal(obs[k * local:(k + 1) * local], penv.last_observations[i])
        assert np.allclose(obs[n * local:], penv.world.state(team), atol=1e-6)


def test_team_reward_and_episode_facts():
    env = TeamEnv("red", "idle", p_hit=0.5)
    env.reset(seed=1)
    total, info, done = 0.0, {}, False
    while not done:
        _, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        facts = env.parallel_env.last_facts
        own = env.own_index
        enemy = env.enemy_index
        expected = facts.drone_reward[own].sum() - facts.r_attack[enemy].sum()
        assert reward == pytest.approx(expected)
        total += reward
        done = terminated or truncated
    assert info["episode_reward"] == pytest.approx(total)
    world = env.parallel_env.world
    assert info["kills"] == int((~world.alive[env.enemy_index]).sum())
    assert info["arrivals"] == int(world.reached[env.own_index].sum())
    assert set(info) >= {"position", "blood", "alive", "reached", "hits_dealt", "hits_taken", "r_distance"}


def test_bad_action_and_unknown_opponent_raise():
    env = TeamEnv("blue", "idle", **SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="blue"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(env.action_space.shape, np.nan))
    with pytest.raises(ValueError, match="sideways"):
        TeamEnv("red", "sideways")
    with pytest.raises(ValueError, match="green"):
        TeamEnv("green", "idle")
    with pytest.raises(ValueError, match="does not exist"):
        TeamEnv("red", "/nonexistent/snapshot.zip")


def test_decentralized_actor_and_centralized_critic_on_the_real_env():
    env = TeamEnv("red", "idle", **SHORT)
    model = tiny_model(env, output_init_scale=None)  # a zeroed last layer would hide which inputs reach an action
    n, local, state = team_layout(env.config)
    rng = np.random.default_rng(0)
    obs = th.as_tensor(rng.normal(size=(1, n * local + state)), dtype=th.float32)
    action = th.as_tensor(rng.uniform(-1, 1, (1, 3 * n)), dtype=th.float32)
    with th.no_grad():
        base_action = model.actor(obs)
        base_q = model.critic.q1_forward(obs, action)
        for j in range(n):
            changed = obs.clone()
            changed[0, j * local:(j + 1) * local] += 1.0
            new_action = model.actor(changed)
            for i in range(n):
                same = th.equal(new_action[0, 3 * i:3 * i + 3], base_action[0, 3 * i:3 * i + 3])
                assert same == (i != j), f"drone {i}'s action reacted to drone {j}'s slice" if i != j else ""
            assert not th.equal(model.critic.q1_forward(changed, action), base_q)
        changed = obs.clone()
        changed[0, n * local:] += 1.0  # the global state: actor blind to it, critic not
        assert th.equal(model.actor(changed), base_action)
        assert not th.equal(model.critic.q1_forward(changed, action), base_q)


def _evaluate(model, env, seed):
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
    return total


@pytest.mark.slow
def test_learning_against_idle_raises_the_evaluation_reward():
    # A short-horizon task the untrained policy fails: the idle enemy flies head-on down each red drone's
    # line, and only the collision penalty counts. Fixed seed; the learner must learn to dodge.
    task = dict(n_per_team=2, obstacle_x=(), obstacle_y=(), p_hit=0.0, r_detect=0.0, k_distance=0.0,
                k_collision=1.0, red_start_x=2.5, max_steps=200)
    env = TeamEnv("red", "idle", **task)
    n, local, _ = team_layout(env.config)
    model = make_model("matd3", env, n_agents=n, local_obs_dim=local, seed=2, actor_hidden=(32,),
                       critic_hidden=(64,), overrides={"buffer_size": 20_000, "train_freq": 1, "learning_starts": 300})
    evaluation = TeamEnv("red", "idle", **task)
    before = _evaluate(model, evaluation, seed=100)
    model.learn(3000)
    after = _evaluate(model, evaluation, seed=100)
    assert before < -1.0, f"the untrained policy should collide (reward {before})"
    assert after > before + 1.0, f"training did not help: before {before}, after {after}"


@pytest.mark.slow
def test_frozen_opponent_stays_bit_identical_across_learn_calls():
    red_env = TeamEnv("red", "idle", **SHORT)
    blue_env = TeamEnv("blue", "idle", **SHORT)
    blue = tiny_model(blue_env, seed=1)
    perturb_actor(blue)  # non-zero actions: a zero-output actor (the presets' start) plays alike whatever it is
    red_env.set_opponent(blue)  # a live model is frozen as a private copy
    frozen = red_env.opponent
    frozen_source = copy.deepcopy(blue.policy)  # what blue was when it was frozen
    assert isinstance(frozen, FrozenPolicy) and not frozen.actor.training
    assert all(not p.requires_grad for p in frozen.actor.parameters())
    before = frozen.state_dict()
    red = tiny_model(red_env, seed=0)
    probe = TeamEnv("red", "idle", **SHORT)  # red's observations to act on, off red's training env
    g = np.random.default_rng(0)
    obs = np.stack([probe.reset(seed=0)[0]] + [probe.step(g.uniform(-1, 1, 12))[0] for _ in range(7)])
    for _ in range(3):
        red.learn(150, reset_num_timesteps=False)
        blue.learn(150, reset_num_timesteps=False)  # the source keeps training: the copy must not follow
        after = frozen.state_dict()
        assert all(th.equal(before[k], after[k]) for k in before)
        played = frozen.predict(obs)[0]
        assert np.abs(played).max() > 0.5
        assert np.array_equal(played, frozen_source.predict(obs, deterministic=True)[0])
        assert not np.allclose(played, blue.predict(obs, deterministic=True)[0], rtol=0, atol=1e-4)  # blue moved on
    trained = blue.policy.actor.state_dict()  # the source did change
    assert not all(th.equal(before[k], trained[k]) for k in before)


def test_opponents_draw_nothing_from_the_env_stream():
    states = []
    for opponent in ("idle", "random", NoisyTeam(IdleTeam(12), sigma=0.3, seed=5)):
        env = TeamEnv("red", opponent, **SHORT)
        env.reset(seed=11)
        for _ in range(25):
            env.step(np.zeros(env.action_space.shape))
        states.append(env.parallel_env.np_random.bit_generator.state["state"])
    assert states[0] == states[1] == states[2]


def test_random_opponent_is_seeded_from_the_env_seed():
    def trajectory(seed):
        env = TeamEnv("red", "random", **SHORT)
        env.reset(seed=seed)
        for _ in range(10):
            env.step(np.zeros(env.action_space.shape))
        return env.parallel_env.world.positions.copy()

    assert np.array_equal(trajectory(4), trajectory(4))
    assert not np.array_equal(trajectory(4), trajectory(5))
    assert isinstance(TeamEnv("red", "random").opponent, RandomTeam)


@pytest.mark.parametrize("preset, algo", [("maddpg", DDPG), ("matd3", TD3)])
def test_snapshot_round_trip_is_exact(tmp_path, preset, algo):
    env = TeamEnv("blue", "idle", **SHORT)
    model = tiny_model(env, preset=preset, seed=3)
    model.learn(100)
    obs = np.stack([env.observation_space.sample() for _ in range(16)])
    expected, _ = model.predict(obs, deterministic=True)
    params = policy_parameters(model.policy)

    path = tmp_path / "snap.safetensors"
    save_snapshot(model, path)
    policy = load_policy(path)
    rebuilt = load_model(path, env=TeamEnv("blue", "idle", **SHORT))
    assert type(rebuilt) is algo
    for restored in (policy, rebuilt.policy):
        restored_params = policy_parameters(restored)
        assert restored_params.keys() == params.keys()
        assert all(th.equal(params[k], restored_params[k]) for k in params)
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], expected)
    assert np.array_equal(rebuilt.predict(obs, deterministic=True)[0], expected)
    # a rebuilt model trains (fresh optimizers, empty buffer): past its learning_starts, every actor tensor moves
    assert rebuilt.learning_starts == 20 and rebuilt.replay_buffer.pos == 0 and rebuilt._n_updates == 0
    untrained = {k: v.detach().clone() for k, v in rebuilt.policy.actor.state_dict().items()}
    rebuilt.learn(50)
    assert rebuilt.num_timesteps == 50 and rebuilt._n_updates > 0
    trained = rebuilt.policy.actor.state_dict()
    assert all(not th.equal(untrained[k], trained[k]) for k in untrained), "the rebuilt actor did not train"

    full = tmp_path / "full.zip"
    model.save(full)
    reloaded = algo.load(full)
    assert np.array_equal(reloaded.predict(obs, deterministic=True)[0], expected)
    assert path.stat().st_size < full.stat().st_size  # no optimizer state in the snapshot

    # a snapshot path is an opponent
    red = TeamEnv("red", str(path), **SHORT)
    assert isinstance(red.opponent, FrozenPolicy)
    red.reset(seed=0)
    red.step(np.zeros(red.action_space.shape))
