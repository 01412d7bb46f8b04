"""The hand-written backward pass (policies.manual_step) gives SB3's step bit for bit, wherever it runs."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch import nn

from policies.manual_step import ManualStep
from tests.test_fast_update import _assert_same, _fill, _model, _train


@pytest.fixture
def manual_calls(monkeypatch):
    """How many critic gradients the manual step computed (0: autograd ran)."""
    calls = []
    original = ManualStep.critic_loss_and_grads

    def counted(self, *args):
        calls.append(1)
        return original(self, *args)
    monkeypatch.setattr(ManualStep, "critic_loss_and_grads", counted)
    return calls


SMALL = dict(actor_hidden=(16,), critic_hidden=(32,))


def _compare(preset, calls=2, steps=9, fill=200, overrides=None, **policy):
    overrides = {**SMALL, **(overrides or {})}  # hidden sizes through the preset's fields
    fast = _model(preset, paper_nets=True, overrides=overrides, **policy)
    sb3 = _model(preset, paper_nets=True, overrides=overrides, **policy)
    assert [m.out_features for m in fast.critic.q_networks[0] if isinstance(m, nn.Linear)][:-1] == list(
        overrides["critic_hidden"])
    for model in (fast, sb3):
        _fill(model, fill)
    _assert_same(fast, sb3, _train(fast, False, calls=calls, steps=steps), _train(sb3, True, calls=calls, steps=steps))
    return fast


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
@pytest.mark.parametrize("nets, share", [
    (dict(actor_hidden=(16, 8), critic_hidden=(32, 24)), True),  # two hidden layers each
    (dict(actor_hidden=(16, 8, 8), critic_hidden=(12,)), False),
    (dict(actor_hidden=(16,), critic_hidden=(32, 16)), False),
])
def test_manual_step_equals_sb3_step_with_more_hidden_layers(preset, nets, share, manual_calls):
    _compare(preset, overrides=nets, share_actor_weights=share)
    assert len(manual_calls) == 18  # every step (the first one's Adam update is optimizer.step())


@pytest.mark.parametrize("overrides", [
    dict(preactivation_penalty=0.0),
    dict(preactivation_penalty=0.37, output_init_scale=0.05),
    dict(batch_size=2),
    dict(batch_size=7, gamma=0.5, tau=0.3),
])
@pytest.mark.parametrize("share", [True, False])
def test_manual_step_equals_sb3_step_with_other_settings(overrides, share, manual_calls):
    _compare("matd3", overrides=overrides, share_actor_weights=share)
    assert manual_calls


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_the_opt_in_fused_adam_is_fused_adams_step_bit_for_bit(preset, manual_calls):
    """The lean fused update is ``Adam(fused=True).step()``: the opt-in's arithmetic, not a third one."""
    fast = _compare(preset, overrides=dict(adam_fused=True))
    assert manual_calls and fast.actor.optimizer.param_groups[0]["fused"] is True


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_manual_backward_false_runs_autograd_with_the_same_result(preset, manual_calls):
    fast = _compare(preset, overrides=dict(manual_backward=False))
    assert not fast.manual_backward and not manual_calls


def test_what_the_manual_step_does_not_write_out_takes_autograd(manual_calls):
    # batch 1 (autograd lays out a one-row gradient differently), another activation, a module hook
    _compare("maddpg", overrides=dict(batch_size=1))
    _compare("maddpg", activation_fn=nn.Tanh)
    assert not manual_calls
    hooked = _model("matd3")
    assert ManualStep.applies(hooked.actor, hooked.actor_target, hooked.critic, hooked.critic_target, 32)
    handle = hooked.critic.q_networks[1][0].register_forward_hook(lambda *_: None)
    assert not ManualStep.applies(hooked.actor, hooked.actor_target, hooked.critic, hooked.critic_target, 32)
    handle.remove()
    assert not ManualStep.applies(hooked.actor, hooked.actor_target, hooked.critic, hooked.critic_target, 1)


def test_manual_backward_must_be_a_bool():
    with pytest.raises(ValueError, match="manual_backward"):
        _model("maddpg", overrides=dict(manual_backward=1))


def test_the_manual_gradients_are_autograds_for_one_loss():
    """The gradients themselves (not only the parameters after Adam) against ``backward()``."""
    model = _model("matd3", paper_nets=True, overrides=dict(actor_hidden=(16, 8), critic_hidden=(32, 24)),
                   share_actor_weights=False)
    assert len(model.actor.mu) == 6
    step = ManualStep(model.actor, model.actor_target, model.critic, model.critic_target)
    generator = th.Generator().manual_seed(3)
    obs = th.randn(6, model.observation_space.shape[0], generator=generator)
    actions = th.rand(6, model.action_space.shape[0], generator=generator) * 2 - 1
    target = th.randn(6, 1, generator=generator)
    with th.no_grad():
        critic_loss, critic_grads = step.critic_loss_and_grads(obs, actions, target)
        actor_loss, actor_grads = step.actor_loss_and_grads(obs)
    q = model.critic.q_values_from_features(obs, actions)
    loss = th.nn.functional.mse_loss(q[0], target) + th.nn.functional.mse_loss(q[1], target)
    assert th.equal(loss.detach(), critic_loss)
    assert all(th.equal(a, b) for a, b in zip(th.autograd.grad(loss, list(model.critic.parameters())), critic_grads))
    loss = -model.critic.q1_from_features(obs, model.actor.actions_from_features(obs)).mean()
    assert th.equal(loss.detach(), actor_loss)
    assert all(th.equal(a, b) for a, b in zip(th.autograd.grad(loss, list(model.actor.parameters())), actor_grads))


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_the_opt_in_fused_adam_stays_close_to_sb3s_step_and_learns(preset):
    """``adam_fused`` (opt-in, not SB3's bits): over 200 steps the parameters stay within a tight tolerance of
    SB3's foreach step on the same minibatches, and the critic's loss goes down."""
    fused = _model(preset, overrides=dict(adam_fused=True))
    sb3 = _model(preset)
    for model in (fused, sb3):
        _fill(model, 300)
    losses = []
    for model, sb3_step in ((fused, False), (sb3, True)):
        th.manual_seed(2)
        np.random.seed(2)
        first = None
        for call in range(20):
            _train(model, sb3_step, calls=1, steps=10, seed=100 + call)
            loss = model.logger.name_to_value["train/critic_loss"]
            first = loss if first is None else first
        losses.append((first, loss))
    for key, value in fused.policy.state_dict().items():
        reference = sb3.policy.state_dict()[key]
        assert th.allclose(value, reference, rtol=1e-4, atol=1e-5), (key, (value - reference).abs().max())
    assert not all(th.equal(v, sb3.policy.state_dict()[k]) for k, v in fused.policy.state_dict().items())
    assert losses[0][1] < 0.7 * losses[0][0]  # the critic fits the (fixed) replay buffer
