"""The opt-in ``fast_arithmetic`` gradient step: SB3's algorithm within rounding, not its bits, and it learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from policies.fast_update import _polyak, _polyak_lerp
from policies.manual_step import ManualStep
from tests.test_fast_update import _fill, _model, _train


@pytest.mark.parametrize("share", [True, False])
@pytest.mark.parametrize("critic_hidden", [(32,), (32, 24)])
def test_the_action_columns_gradient_is_the_full_one_within_rounding(share, critic_hidden):
    model = _model("matd3", overrides=dict(actor_hidden=(16, 8), critic_hidden=critic_hidden),
                   share_actor_weights=share)
    step = ManualStep(model.actor, model.actor_target, model.critic, model.critic_target)
    obs = th.randn(9, model.observation_space.shape[0], generator=th.Generator().manual_seed(4))
    with th.no_grad():
        loss, grads = step.actor_loss_and_grads(obs)
        loss_columns, grads_columns = step.actor_loss_and_grads(obs, action_columns_only=True)
    assert th.equal(loss, loss_columns)  # the forward pass is the same
    assert len(grads) == len(grads_columns) == len(list(model.actor.parameters()))
    for exact, fast, param in zip(grads, grads_columns, model.actor.parameters()):
        assert fast.shape == param.shape
        assert th.allclose(fast, exact, rtol=1e-5, atol=1e-7), (fast - exact).abs().max()
    # and against autograd itself
    actor_loss = -model.critic.q1_from_features(obs, model.actor.actions_from_features(obs)).mean()
    for fast, reference in zip(grads_columns, th.autograd.grad(actor_loss, list(model.actor.parameters()))):
        assert th.allclose(fast, reference, rtol=1e-5, atol=1e-7)


def test_the_lerp_polyak_update_is_the_average_within_rounding():
    generator = th.Generator().manual_seed(1)
    params = [th.randn(64, 31, generator=generator), th.randn(64, generator=generator)]
    targets = [th.randn(64, 31, generator=generator), th.randn(64, generator=generator)]
    exact = [t.clone() for t in targets]
    _polyak(params, exact, 0.01)
    _polyak_lerp(params, targets, 0.01)
    for fast, reference in zip(targets, exact):
        assert th.allclose(fast, reference, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
@pytest.mark.parametrize("manual_backward", [True, False])
def test_fast_arithmetic_stays_close_to_sb3s_step_and_learns(preset, manual_backward, monkeypatch):
    """Over 200 steps on the same minibatches the parameters stay within a tight tolerance of SB3's step, they
    differ from it (other bits: why it is opt-in), and the critic fits the fixed buffer."""
    columns = []
    original = ManualStep.actor_loss_and_grads

    def recorded(self, observations, action_columns_only=False):
        columns.append(action_columns_only)
        return original(self, observations, action_columns_only)
    monkeypatch.setattr(ManualStep, "actor_loss_and_grads", recorded)
    fast = _model(preset, overrides=dict(fast_arithmetic=True, manual_backward=manual_backward))
    sb3 = _model(preset)
    assert fast.fast_arithmetic and not sb3.fast_arithmetic
    for part in ("actor", "critic"):  # the preset's fast_arithmetic picks the fused Adam
        assert getattr(fast, part).optimizer.param_groups[0]["fused"] is True
    for model in (fast, sb3):
        _fill(model, 300)
    losses = []
    for model, sb3_step in ((fast, False), (sb3, True)):
        first = loss = None
        for call in range(20):
            after = _train(model, sb3_step, calls=1, steps=10, seed=100 + call)
            loss = after["logged"]["train/critic_loss"]
            first = loss if first is None else first
        losses.append((first, loss))
    if manual_backward:
        assert columns and all(columns)
    else:  # autograd's backward (every input column), with the one-call Polyak update
        assert not columns
    state, reference = fast.policy.state_dict(), sb3.policy.state_dict()
    for key, value in state.items():
        assert th.allclose(value, reference[key], rtol=1e-4, atol=1e-5), (key, (value - reference[key]).abs().max())
    assert not all(th.equal(value, reference[key]) for key, value in state.items())
    assert losses[0][1] < 0.7 * losses[0][0]


def test_fast_arithmetic_survives_save_and_load(tmp_path):
    model = _model("maddpg", overrides=dict(fast_arithmetic=True))
    _fill(model, 100)
    model.train(gradient_steps=3, batch_size=model.batch_size)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip", env=model.get_env())
    assert loaded.fast_arithmetic is True
    assert loaded.actor.optimizer.param_groups[0]["fused"] is True
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_fast_arithmetic_must_be_a_bool(value):
    with pytest.raises(ValueError, match="fast_arithmetic"):
        _model("maddpg", overrides=dict(fast_arithmetic=value))


def test_fast_arithmetic_needs_the_fast_step():
    with pytest.raises(ValueError, match="fast_arithmetic needs the fast gradient step"):
        _model("maddpg", overrides=dict(fast_arithmetic=True, fast_update=False))
    model = _model("maddpg", overrides=dict(fast_arithmetic=True))
    _fill(model, 50)
    model.replay_buffer.observations = model.replay_buffer.observations.astype(np.float64)  # off the fast path
    with pytest.raises(ValueError, match="fast_arithmetic needs the fast gradient step"):
        model.train(gradient_steps=1, batch_size=model.batch_size)
