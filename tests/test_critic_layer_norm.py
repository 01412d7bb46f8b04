"""The critic's LayerNorm (preset ``critic_layer_norm``): where the norms sit, the linear layers keep their
initial draws, the fast step (autograd's backward here) keeps SB3's arithmetic, save / load round-trips, and a
bad value is refused."""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from policies import make_model
from policies.presets import AlgoPreset
from selfplay.teamview.team_env import TeamEnv, team_layout
from tests.test_fast_update import _assert_same, _fill, _train


def _model(preset: str = "maddpg", critic_hidden=(32, 24), **overrides):
    env = TeamEnv("red", "idle", max_steps=30)
    n, local, _ = team_layout(env.config)
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(16,),
                      critic_hidden=critic_hidden, overrides={"buffer_size": 500, "learning_starts": 40, **overrides})


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_a_layer_norm_follows_each_hidden_layer_and_the_linear_layers_keep_their_draws(preset):
    normed, plain = _model(preset, critic_layer_norm=True), _model(preset)
    for critic in (normed.critic, normed.critic_target):
        for q_net in critic.q_networks:
            kinds = [type(m) for m in q_net]
            assert kinds == [nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear, nn.LayerNorm, nn.ReLU, nn.Linear]
            assert [m.normalized_shape for m in q_net if isinstance(m, nn.LayerNorm)] == [(32,), (24,)]
    linear = [m for q in normed.critic.q_networks for m in q if isinstance(m, nn.Linear)]
    linear_plain = [m for q in plain.critic.q_networks for m in q if isinstance(m, nn.Linear)]
    for a, b in zip(linear, linear_plain, strict=True):
        assert th.equal(a.weight, b.weight) and th.equal(a.bias, b.bias)
    for a, b in zip(normed.actor.parameters(), plain.actor.parameters(), strict=True):
        assert th.equal(a, b)  # the norms draw nothing: the actor is built from the same stream
    # the optimizer trains the norms' gain and bias too
    optimized = {id(p) for group in normed.critic.optimizer.param_groups for p in group["params"]}
    assert all(id(p) in optimized for p in normed.critic.parameters())
    assert len(list(normed.critic.parameters())) == len(list(plain.critic.parameters())) + 4 * len(normed.critic.q_networks)


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_the_fast_step_keeps_sb3_arithmetic_with_layer_norm(preset):
    fast, sb3 = _model(preset, critic_layer_norm=True), _model(preset, critic_layer_norm=True)
    for model in (fast, sb3):
        _fill(model, 120)
    _assert_same(fast, sb3, _train(fast, sb3_step=False, calls=3, steps=4), _train(sb3, sb3_step=True, calls=3, steps=4))
    assert any(not th.equal(m.weight, th.ones_like(m.weight))
               for q in fast.critic.q_networks for m in q if isinstance(m, nn.LayerNorm))  # the norms learn


def test_layer_norm_survives_save_and_load(tmp_path):
    model = _model(critic_layer_norm=True)
    _fill(model, 120)
    _train(model, sb3_step=False, calls=1, steps=3)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip", env=model.get_env())
    assert loaded.policy.critic_layer_norm is True
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key


@pytest.mark.parametrize("bad", [1, "yes", None])
def test_a_bad_layer_norm_flag_is_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="critic_layer_norm"):
        AlgoPreset(name="x", algorithm="DDPG", critic_layer_norm=bad)
