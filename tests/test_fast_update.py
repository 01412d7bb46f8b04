"""The leaner ``train`` (policies.fast_update) is SB3's ``TD3.train`` bit for bit, and steps aside where it does not fit."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from policies import make_model
from policies.fast_update import CentralCriticDDPG, CentralCriticTD3
from selfplay.league.checkpoint import load_replay_buffer, save_replay_buffer
from selfplay.teamview.opponents import FrozenPolicy, NoisyTeam
from selfplay.teamview.team_env import TeamEnv, team_layout

SHORT = dict(max_steps=30)


def _model(preset: str, env=None, *, paper_nets: bool = False, seed: int = 0, overrides=None, **policy):
    env = TeamEnv("red", "idle", **SHORT) if env is None else env
    config = env.get_attr("config")[0] if hasattr(env, "get_attr") else env.config
    n, local, _ = team_layout(config)
    nets = {} if paper_nets else dict(actor_hidden=(16,), critic_hidden=(32,))
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=seed,
                      overrides={"buffer_size": 500, "learning_starts": 40, **(overrides or {})}, **nets, **policy)


def _fill(model, transitions: int, seed: int = 5) -> None:
    """Random transitions straight into the buffer (some dones, some timeouts), and a logger for train()."""
    from stable_baselines3.common.logger import configure

    rng = np.random.default_rng(seed)
    buffer = model.replay_buffer
    n_envs = buffer.n_envs
    obs_dim, act_dim = model.observation_space.shape[0], model.action_space.shape[0]
    for _ in range(transitions):
        dones = rng.random(n_envs) < 0.1
        infos = [{"TimeLimit.truncated": bool(rng.random() < 0.5)} for _ in range(n_envs)]
        buffer.add(rng.normal(size=(n_envs, obs_dim)).astype(np.float32),
                   rng.normal(size=(n_envs, obs_dim)).astype(np.float32),
                   rng.uniform(-1, 1, (n_envs, act_dim)).astype(np.float32),
                   rng.normal(size=n_envs).astype(np.float32), dones, infos)
    model._logger = configure(None, [""])


def _train(model, sb3_step: bool, calls: int, steps: int, seed: int = 11) -> dict:
    """``calls`` train() calls of ``steps`` gradient steps from one seeded state; what they leave behind."""
    np.random.seed(seed)
    th.manual_seed(seed)
    for _ in range(calls):
        if sb3_step:
            TD3.train(model, gradient_steps=steps, batch_size=model.batch_size)
        else:
            model.train(gradient_steps=steps, batch_size=model.batch_size)
    return dict(numpy_rng=np.random.get_state()[1].copy(), torch_rng=th.get_rng_state().clone(),
                logged=dict(model.logger.name_to_value), n_updates=model._n_updates)


def _assert_same(a, b, after_a: dict, after_b: dict) -> None:
    state_a, state_b = a.policy.state_dict(), b.policy.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:  # actor, critic and both targets
        assert th.equal(state_a[key], state_b[key]), key
        assert (state_a[key].view(-1).view(th.int32) == state_b[key].view(-1).view(th.int32)).all(), key  # +0 / -0
    for part in ("actor", "critic"):
        opt_a, opt_b = getattr(a, part).optimizer.state_dict(), getattr(b, part).optimizer.state_dict()
        assert opt_a["state"].keys() == opt_b["state"].keys()
        for index, entry in opt_a["state"].items():
            for name, value in entry.items():
                assert th.equal(value, opt_b["state"][index][name]), (part, index, name)
    np.testing.assert_array_equal(after_a["numpy_rng"], after_b["numpy_rng"])
    assert th.equal(after_a["torch_rng"], after_b["torch_rng"])
    assert after_a["logged"] == after_b["logged"] and after_a["n_updates"] == after_b["n_updates"]


def _pair(preset, **kwargs):
    return _model(preset, **kwargs), _model(preset, **kwargs)


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_fast_step_equals_sb3_step_bit_for_bit_paper_nets(preset):
    fast, sb3 = _pair(preset, paper_nets=True)
    assert type(fast) is (CentralCriticDDPG if preset == "maddpg" else CentralCriticTD3)
    for model in (fast, sb3):
        _fill(model, 300)
    after_fast = _train(fast, sb3_step=False, calls=3, steps=7)
    after_sb3 = _train(sb3, sb3_step=True, calls=3, steps=7)
    assert after_fast["n_updates"] == 21
    _assert_same(fast, sb3, after_fast, after_sb3)
    assert fast.actor.optimizer.state[fast.actor.optimizer.param_groups[0]["params"][0]]["step"].item() == (
        21 if preset == "maddpg" else 10)


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
@pytest.mark.parametrize("variant", [
    dict(policy=dict(share_actor_weights=False)),  # BatchedLinear actor
    dict(policy=dict(critic_uses_local_obs=False)),
    dict(overrides=dict(optimize_memory_usage=True, replay_buffer_kwargs=dict(handle_timeout_termination=False)),
         fill=600),  # next observations from the next row; the buffer wraps
    dict(fill=700),  # a full buffer that wrapped (buffer_size 500)
    dict(overrides=dict(preactivation_penalty=0.0, output_init_scale=None)),
    dict(n_envs=3),  # env indices drawn per sample
])
@pytest.mark.slow
def test_fast_step_equals_sb3_step_in_every_variant(preset, variant):
    def build():
        env = None
        if variant.get("n_envs"):
            env = DummyVecEnv([lambda: TeamEnv("red", "idle", **SHORT) for _ in range(variant["n_envs"])])
        return _model(preset, env, overrides=variant.get("overrides"), **variant.get("policy", {}))
    fast, sb3 = build(), build()
    for model in (fast, sb3):
        _fill(model, variant.get("fill", 200))
    _assert_same(fast, sb3, _train(fast, False, calls=2, steps=9), _train(sb3, True, calls=2, steps=9))


def _learned(preset: str, fast_update: bool, steps: int, n_envs: int = 0, **kwargs):
    """A preset model built and trained (``learn``) against a frozen, noisy opponent; its random streams after."""
    def env():
        team = TeamEnv("red", "idle", shaping_gamma=0.95, **SHORT)
        other = _model("maddpg", TeamEnv("blue", "idle", **SHORT), seed=3, overrides=dict(output_init_scale=None))
        team.set_opponent(NoisyTeam(FrozenPolicy.from_model(other), 0.3, seed=3))
        return team
    model = _model(preset, DummyVecEnv([lambda: Monitor(env())] * n_envs) if n_envs else env(), seed=4, **kwargs,
                   overrides={"fast_update": fast_update, "batch_size": 16,
                              "replay_buffer_kwargs": {"handle_timeout_termination": True}})
    model.learn(steps)
    return model, dict(numpy_rng=np.random.get_state()[1].copy(), torch_rng=th.get_rng_state().clone())


def _assert_same_run(a, b, after_a: dict, after_b: dict) -> None:
    buffer_a, buffer_b = a.replay_buffer, b.replay_buffer
    assert (buffer_a.pos, buffer_a.full) == (buffer_b.pos, buffer_b.full)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        array_a, array_b = getattr(buffer_a, name), getattr(buffer_b, name)
        assert array_a.dtype == array_b.dtype and array_a.tobytes() == array_b.tobytes(), name
    state_a, state_b = a.policy.state_dict(), b.policy.state_dict()
    for key in state_a:
        assert state_a[key].numpy().tobytes() == state_b[key].numpy().tobytes(), key
    for part in ("actor", "critic"):
        opt_a, opt_b = getattr(a, part).optimizer.state_dict(), getattr(b, part).optimizer.state_dict()
        for index, entry in opt_a["state"].items():
            for name, value in entry.items():
                assert th.equal(value, opt_b["state"][index][name]), (part, index, name)
    np.testing.assert_array_equal(after_a["numpy_rng"], after_b["numpy_rng"])
    assert th.equal(after_a["torch_rng"], after_b["torch_rng"])
    assert a.num_timesteps == b.num_timesteps and a._n_updates == b._n_updates and a._episode_num == b._episode_num
    episodes_a = [(e["r"], e["l"]) for e in a.ep_info_buffer]
    assert episodes_a == [(e["r"], e["l"]) for e in b.ep_info_buffer] and episodes_a


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
@pytest.mark.parametrize("variant", [
    dict(paper_nets=True),
    dict(share_actor_weights=False),
    dict(n_envs=3),  # three arenas: env indices drawn per sample
])
@pytest.mark.slow
def test_learn_with_the_fast_step_equals_learn_with_sb3s(preset, variant):
    # each built and trained in turn: building seeds numpy's and torch's global generators
    fast, after_fast = _learned(preset, True, 160, **variant)
    sb3, after_sb3 = _learned(preset, False, 160, **variant)
    assert fast.fast_update_applies() and not sb3.fast_update_applies()
    assert fast._n_updates >= 8 and fast._episode_num >= 3  # warm-up, policy steps, episode ends, updates
    assert fast.replay_buffer.timeouts[: fast.replay_buffer.pos].any()  # truncations stored as timeouts
    _assert_same_run(fast, sb3, after_fast, after_sb3)


def test_a_replaced_buffer_and_a_reloaded_model_are_picked_up(tmp_path):
    fast, sb3 = _pair("maddpg")
    for model in (fast, sb3):
        _fill(model, 150)
    after = [_train(fast, False, 1, 5), _train(sb3, True, 1, 5)]
    _assert_same(fast, sb3, *after)
    # a buffer restored from disk replaces the arrays the fast step gathers from
    other = _model("maddpg", seed=9)
    _fill(other, 260, seed=8)
    save_replay_buffer(other.replay_buffer, tmp_path / "buffer.npz")
    for model in (fast, sb3):
        load_replay_buffer(model.replay_buffer, tmp_path / "buffer.npz")
    _assert_same(fast, sb3, _train(fast, False, 1, 5), _train(sb3, True, 1, 5))
    # save / load: the class, the option and the arithmetic survive
    fast.save(tmp_path / "fast.zip")
    sb3.save(tmp_path / "sb3.zip")
    loaded_fast = CentralCriticDDPG.load(tmp_path / "fast.zip", env=TeamEnv("red", "idle", **SHORT))
    loaded_sb3 = CentralCriticDDPG.load(tmp_path / "sb3.zip", env=TeamEnv("red", "idle", **SHORT))
    assert type(loaded_fast) is CentralCriticDDPG and isinstance(loaded_fast, DDPG) and loaded_fast.fast_update
    assert DDPG.load(tmp_path / "fast.zip").fast_update  # SB3's own class loads it too
    for model in (loaded_fast, loaded_sb3):
        load_replay_buffer(model.replay_buffer, tmp_path / "buffer.npz")
        model._logger = fast.logger
    _assert_same(loaded_fast, loaded_sb3, _train(loaded_fast, False, 2, 4), _train(loaded_sb3, True, 2, 4))


def test_what_the_fast_step_cannot_take_falls_back_to_sb3s():
    # n-step returns (SB3's NStepReplayBuffer) and VecNormalize: SB3's own train() runs, with its results
    n_step = dict(replay_buffer_class=NStepReplayBuffer, replay_buffer_kwargs=dict(n_steps=3, gamma=0.95))
    fast, sb3 = _pair("matd3", overrides=n_step)
    assert _model("matd3").fast_update_applies() and not fast.fast_update_applies()
    for model in (fast, sb3):
        _fill(model, 120)
    _assert_same(fast, sb3, _train(fast, False, 1, 6), _train(sb3, True, 1, 6))
    normalized = _model("maddpg", VecNormalize(DummyVecEnv([lambda: TeamEnv("red", "idle", **SHORT)])))
    assert normalized.get_vec_normalize_env() is not None and not normalized.fast_update_applies()
    normalized.learn(80)
    assert normalized._n_updates > 0
    assert not _model("maddpg", overrides=dict(fast_update=False)).fast_update_applies()


def test_the_fast_step_computes_no_critic_gradient_from_the_actor_loss():
    """What it leaves out: SB3's actor-loss backward also fills the critic's .grad; the fast one does not
    (the critic's gradients are those of the critic loss)."""
    fast, sb3 = _pair("maddpg")
    for model in (fast, sb3):
        _fill(model, 150)
    _train(fast, False, 1, 1)
    _train(sb3, True, 1, 1)
    critic_loss_grads = [p.grad for p in fast.critic.parameters()]
    assert all(g is not None for g in critic_loss_grads)
    assert any(not th.equal(a, b.grad) for a, b in zip(critic_loss_grads, sb3.critic.parameters()))


def test_another_optimizer_trains_with_the_fast_step_and_sb3s_results():
    fast = _model("maddpg", optimizer_class=th.optim.SGD, optimizer_kwargs={})
    sb3 = _model("maddpg", optimizer_class=th.optim.SGD, optimizer_kwargs={})
    assert type(fast.actor.optimizer) is th.optim.SGD and fast.fast_update_applies()
    for model in (fast, sb3):
        _fill(model, 100)
    _assert_same(fast, sb3, _train(fast, False, 2, 4), _train(sb3, True, 2, 4))


def test_fast_update_must_be_a_bool():
    with pytest.raises(ValueError, match="fast_update"):
        _model("maddpg", overrides=dict(fast_update="yes"))
