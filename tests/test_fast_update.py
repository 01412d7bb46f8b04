"""The fast gradient step (policies.fast_update) is SB3's step bit for bit; the opt-in fused Adam trains."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from policies import make_model
from policies.fast_update import CentralCriticDDPG, CentralCriticTD3
from selfplay.league.checkpoint import load_replay_buffer, save_replay_buffer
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
    # first train() call creates Adam's state through optimizer.step(); the later ones take the lean path
    after_fast = _train(fast, sb3_step=False, calls=3, steps=7)
    after_sb3 = _train(sb3, sb3_step=True, calls=3, steps=7)
    assert after_fast["n_updates"] == 21
    _assert_same(fast, sb3, after_fast, after_sb3)
    assert fast.actor.optimizer.state[fast.actor.optimizer.param_groups[0]["params"][0]]["step"].item() == (
        21 if preset == "maddpg" else 10)


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
@pytest.mark.parametrize("variant", [
    dict(policy=dict(share_actor_weights=False)),  # BatchedLinear actor, called as modules
    dict(policy=dict(critic_uses_local_obs=False)),
    dict(overrides=dict(optimize_memory_usage=True, replay_buffer_kwargs=dict(handle_timeout_termination=False)),
         fill=600),  # next observations from the next row; the buffer wraps
    dict(fill=700),  # a full buffer that wrapped (buffer_size 500)
    dict(overrides=dict(preactivation_penalty=0.0, output_init_scale=None)),
    dict(n_envs=3),  # env indices drawn per sample
])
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


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_learn_with_the_fast_step_equals_learn_with_sb3s(preset):
    # each built and trained in turn: building seeds numpy's and torch's global generators
    fast = _model(preset, seed=4)
    fast.learn(260)
    sb3 = _model(preset, seed=4, overrides=dict(fast_update=False))
    sb3.learn(260)
    assert fast.fast_update and not sb3.fast_update
    assert fast._n_updates == sb3._n_updates > 30
    for key, value in fast.policy.state_dict().items():
        assert th.equal(value, sb3.policy.state_dict()[key]), key
    np.testing.assert_array_equal(fast.replay_buffer.observations, sb3.replay_buffer.observations)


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
    # save / load: the class, the option and the arithmetic survive; the fast step's cache is not saved
    fast.save(tmp_path / "fast.zip")
    sb3.save(tmp_path / "sb3.zip")
    loaded_fast = CentralCriticDDPG.load(tmp_path / "fast.zip", env=TeamEnv("red", "idle", **SHORT))
    loaded_sb3 = CentralCriticDDPG.load(tmp_path / "sb3.zip", env=TeamEnv("red", "idle", **SHORT))
    assert type(loaded_fast) is CentralCriticDDPG and isinstance(loaded_fast, DDPG) and loaded_fast.fast_update
    assert "_fast_update_cache" not in loaded_fast.__dict__
    for model in (loaded_fast, loaded_sb3):
        load_replay_buffer(model.replay_buffer, tmp_path / "buffer.npz")
        model._logger = fast.logger
    _assert_same(loaded_fast, loaded_sb3, _train(loaded_fast, False, 2, 4), _train(loaded_sb3, True, 2, 4))


def test_what_the_fast_step_cannot_take_falls_back_to_sb3s():
    # n-step returns (SB3's NStepReplayBuffer) and VecNormalize: SB3's own train() runs, with its results
    fast, sb3 = _pair("matd3", overrides=dict(n_steps=3))
    assert not fast._fast_update_applies()
    for model in (fast, sb3):
        _fill(model, 120)
    _assert_same(fast, sb3, _train(fast, False, 1, 6), _train(sb3, True, 1, 6))
    normalized = _model("maddpg", VecNormalize(DummyVecEnv([lambda: TeamEnv("red", "idle", **SHORT)])))
    assert normalized._vec_normalize_env is not None and not normalized._fast_update_applies()
    normalized.learn(80)
    assert normalized._n_updates > 0


def test_an_optimizer_hook_or_another_optimizer_takes_the_optimizers_own_step():
    from policies.fast_update import _LeanAdam

    model = _model("maddpg")
    assert _LeanAdam.applies(model.actor.optimizer)
    calls = []
    handle = model.actor.optimizer.register_step_post_hook(lambda *_: calls.append(1))
    assert not _LeanAdam.applies(model.actor.optimizer)
    _fill(model, 100)
    model.train(gradient_steps=4, batch_size=8)
    assert len(calls) == 4  # the hook ran on every step: optimizer.step() was called
    handle.remove()
    sgd = _model("maddpg", optimizer_class=th.optim.SGD, optimizer_kwargs={})
    assert not _LeanAdam.applies(sgd.actor.optimizer)


def test_fast_update_must_be_a_bool():
    with pytest.raises(ValueError, match="fast_update"):
        _model("maddpg", overrides=dict(fast_update="yes"))


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_opt_in_fused_adam_trains(preset):
    model = _model(preset, overrides=dict(adam_fused=True))
    for part in ("actor", "critic"):
        group = getattr(model, part).optimizer.param_groups[0]
        assert group["fused"] is True and not group["foreach"]
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(200)
    after = model.policy.state_dict()
    assert model._n_updates > 30
    assert all(th.isfinite(v).all() for v in after.values())
    assert any(not th.equal(before[k], after[k]) for k in after if k.startswith("critic."))
    assert any(not th.equal(before[k], after[k]) for k in after if k.startswith("actor."))


@pytest.mark.parametrize("value", ["true", 1, None])
def test_adam_fused_must_be_a_bool(value):
    with pytest.raises(ValueError, match="adam_fused"):
        _model("maddpg", overrides=dict(adam_fused=value))


def test_fused_adam_is_not_the_same_arithmetic():
    """Why it is opt-in; and the comparison above can tell two updates apart."""
    fused, sb3 = _model("maddpg", overrides=dict(adam_fused=True)), _model("maddpg")
    for model in (fused, sb3):
        _fill(model, 200)
    after_fused, after_sb3 = _train(fused, False, 2, 9), _train(sb3, True, 2, 9)
    with pytest.raises(AssertionError):
        _assert_same(fused, sb3, after_fused, after_sb3)
    np.testing.assert_array_equal(after_fused["numpy_rng"], after_sb3["numpy_rng"])  # the same minibatches
