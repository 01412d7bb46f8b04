"""The batched team view: ``TeamVecEnv`` is an SB3 ``VecEnv`` that agrees with B ``TeamEnv`` in SB3's
``DummyVecEnv`` (same seeds) through episode ends and auto-resets, and off-policy ``learn()`` runs on it."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecEnv, VecMonitor

from policies import make_model
from selfplay.teamview.opponents import FrozenPolicy
from selfplay.teamview.team_env import TeamEnv, team_layout
from selfplay.teamview.team_vec_env import TeamVecEnv

# short episodes in a short arena: terminations and truncations both occur within a few hundred steps
SHORT = dict(arena_x=4.0, obstacle_x=(2.0, 1.5, 2.5), p_hit=0.9, max_steps=70)
END_KEYS = ("kills", "losses", "arrivals", "enemy_arrivals", "episode_reward", "TimeLimit.truncated")


def _pair(team, opponent, n_envs, seed, drone_facts=False, **kwargs):
    vec = TeamVecEnv(team, opponent, num_envs=n_envs, drone_facts=drone_facts, **SHORT, **kwargs)
    dummy = DummyVecEnv([lambda: TeamEnv(team, opponent, **SHORT, **kwargs) for _ in range(n_envs)])
    vec.seed(seed)
    dummy.seed(seed)
    return vec, dummy


def _assert_same_run(vec, dummy, steps, action_seed=3, drone_facts=False):
    obs_v, obs_d = vec.reset(), dummy.reset()
    assert obs_v.dtype == obs_d.dtype == np.float32
    np.testing.assert_array_equal(obs_v, obs_d)
    g = np.random.default_rng(action_seed)
    ended = truncated = 0
    for _ in range(steps):
        actions = g.uniform(-1, 1, (vec.num_envs,) + vec.action_space.shape).astype(np.float32)
        obs_v, rew_v, done_v, info_v = vec.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        np.testing.assert_array_equal(obs_v, obs_d)
        np.testing.assert_array_equal(rew_v, rew_d)
        np.testing.assert_array_equal(done_v, done_d)
        assert rew_v.dtype == rew_d.dtype and done_v.dtype == done_d.dtype
        for iv, id_ in zip(info_v, info_d):
            assert iv["paper_reward"] == id_["paper_reward"]
            assert iv["TimeLimit.truncated"] == id_["TimeLimit.truncated"]
            assert ("terminal_observation" in iv) == ("terminal_observation" in id_)
            if "terminal_observation" in id_:
                np.testing.assert_array_equal(iv["terminal_observation"], id_["terminal_observation"])
                for key in END_KEYS:
                    assert iv[key] == id_[key], key
                ended += 1
                truncated += id_["TimeLimit.truncated"]
            if drone_facts:
                for key in ("position", "blood", "alive", "r_collision", "r_distance", "collided", "hits_taken"):
                    np.testing.assert_array_equal(iv[key], id_[key])
    return ended, truncated


@pytest.mark.parametrize("team,opponent,kwargs", [
    ("red", "random", {}),
    ("blue", "idle", {"shaping_gamma": 0.95}),
    ("red", "random", {"shaping_gamma": 0.9, "zero_sum": True}),
])
@pytest.mark.slow
def test_team_vec_env_matches_dummy_vec_env_of_team_envs(team, opponent, kwargs):
    vec, dummy = _pair(team, opponent, 3, seed=21, **kwargs)
    ended, truncated = _assert_same_run(vec, dummy, steps=240)
    assert ended >= 4 and 1 <= truncated < ended, "the run must cross terminations and truncations"
    # a second reset without a new seed: the generators carry on in both
    _assert_same_run(vec, dummy, steps=80, action_seed=4)


def test_drone_facts_match_team_env_infos():
    vec, dummy = _pair("blue", "random", 2, seed=5, drone_facts=True)
    _assert_same_run(vec, dummy, steps=90, drone_facts=True)


def _tiny_model(env, seed=0, **overrides):
    n, local, _ = team_layout(env.config if hasattr(env, "config") else env.get_attr("config")[0])
    return make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=seed, actor_hidden=(8,),
                      critic_hidden=(16,), overrides={"learning_starts": 20, "batch_size": 8, "verbose": 0,
                                                      **overrides})


def perturb_actor(model, seed=0, scale=0.3):
    """Move every actor weight by a fixed random amount: the presets start the actor's last layer at zero, and an
    actor whose every action is 0 agrees with any other way of computing it."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for p in model.policy.actor.parameters():
            p.add_(th.randn(p.shape, generator=generator, dtype=p.dtype) * scale)


def test_frozen_policy_opponent_acts_in_one_batched_pass():
    """One forward pass for the B arenas; it agrees with B one-row passes to float32 rounding, and is the same
    bit for bit at B = 1."""
    source = _tiny_model(TeamEnv("red", "idle"))
    perturb_actor(source)
    frozen = FrozenPolicy.from_model(source)
    calls = []
    original = frozen.actor.actions_from_features  # the actor's inference after its identity features extractor

    def counting_play(obs, *args, **kwargs):
        calls.append(obs.shape[0])
        return original(obs, *args, **kwargs)

    frozen.actor.actions_from_features = counting_play
    vec = TeamVecEnv("blue", frozen, num_envs=4)
    vec.seed(0)
    vec.reset()
    g = np.random.default_rng(1)
    for _ in range(20):  # the arenas start alike: random steps make every arena's observation its own
        vec.step(g.uniform(-1, 1, (4,) + vec.action_space.shape).astype(np.float32))
    assert np.ptp(vec._opponent_obs, axis=0).max() > 0.1
    calls.clear()
    batched = vec._opponent_actions().reshape(4, -1)
    assert calls == [4]
    one_by_one = np.stack([frozen.predict(o)[0] for o in vec._opponent_obs])
    assert np.abs(one_by_one).max() > 0.5  # a non-zero actor ...
    assert np.ptp(one_by_one, axis=0).max() > 1e-3  # ... acting differently in each arena
    np.testing.assert_allclose(batched, one_by_one, rtol=0, atol=1e-5)
    # B = 1 runs exactly as one TeamEnv
    vec1, dummy1 = _pair("blue", frozen, 1, seed=8)
    _assert_same_run(vec1, dummy1, steps=100)


def test_vec_env_checks():
    """SB3's VecEnv contract: a VecEnv, wrappable by VecCheckNan (raising) and VecMonitor, spaces of one arena,
    observations inside them, infos a list of dicts, a bad action rejected with a message."""
    vec = TeamVecEnv("red", "random", num_envs=3, **SHORT)
    assert isinstance(vec, VecEnv) and vec.num_envs == 3
    assert vec.observation_space.shape == TeamEnv("red", **SHORT).observation_space.shape
    wrapped = VecMonitor(VecCheckNan(vec, raise_exception=True))
    wrapped.seed(1)
    obs = wrapped.reset()
    assert obs.shape == (3,) + vec.observation_space.shape
    episodes = 0
    for _ in range(150):
        obs, rewards, dones, infos = wrapped.step(np.stack([vec.action_space.sample() for _ in range(3)]))
        assert all(vec.observation_space.contains(o) for o in obs)
        assert isinstance(infos, list) and len(infos) == 3 and rewards.shape == dones.shape == (3,)
        episodes += sum("episode" in info for info in infos)  # VecMonitor's record at each episode end
    assert episodes >= 3
    assert vec.get_attr("team") == ["red"] * 3 and vec.env_is_wrapped(VecMonitor) == [False] * 3
    vec.env_method("set_opponent", "idle")
    assert type(vec.opponent).__name__ == "IdleTeam"
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 12), dtype=np.float32))
    bad = np.zeros((3, 12), dtype=np.float32)
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match=r"NaN or inf \(arenas \[2\]\)"):
        vec.step(bad)
    with pytest.raises(ValueError, match="team"):
        TeamVecEnv("green", num_envs=2)
    with pytest.raises(ValueError, match="num_envs"):
        TeamVecEnv("red", num_envs=0)
    with pytest.raises(ValueError, match="shaping_gamma"):
        TeamVecEnv("red", num_envs=2, shaping_gamma=1.0)


@pytest.mark.parametrize("algo", ["maddpg", "matd3"])
def test_off_policy_learn_runs_with_several_envs(algo):
    vec = TeamVecEnv("red", "random", num_envs=4, **SHORT)
    n, local, _ = team_layout(vec.config)
    model = make_model(algo, vec, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(8,), critic_hidden=(16,),
                       overrides={"learning_starts": 40, "batch_size": 16, "verbose": 0,
                                  "replay_buffer_kwargs": {"handle_timeout_termination": True},
                                  "optimize_memory_usage": False})
    before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(total_timesteps=400)
    assert model.num_timesteps == 400 and model.replay_buffer.n_envs == 4
    assert model.replay_buffer.pos == 100  # 400 transitions, 4 a row
    assert model._n_updates > 0
    assert any(not np.array_equal(b.numpy(), a.detach().numpy()) for b, a in zip(before, model.actor.parameters()))
    # timeouts were stored as such (SB3 reads TimeLimit.truncated)
    assert model.replay_buffer.timeouts[:model.replay_buffer.pos].any()
