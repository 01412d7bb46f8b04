"""Per-tensor gradient clipping (preset ``grad_clip_norm``, the original MADDPG code's ``tf.clip_by_norm`` of
each variable): the formula, the hand-written and autograd steps clip alike, it changes training, and it is
refused where it cannot apply."""

from __future__ import annotations

import dataclasses

import pytest
import torch as th

from policies import make_model
from policies.fast_update import clip_by_norm
from policies.presets import PRESETS, AlgoPreset
from selfplay.teamview.team_env import TeamEnv, team_layout
from tests.test_fast_update import _assert_same, _fill, _train


def _model(preset: str, *, clip: float | None, **overrides):
    env = TeamEnv("red", "idle", max_steps=30)
    n, local, _ = team_layout(env.config)
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(16,), critic_hidden=(32,),
                      overrides={"buffer_size": 500, "learning_starts": 40, "grad_clip_norm": clip, **overrides})


def test_clip_by_norm_is_tf_clip_by_norm_per_tensor():
    small, large = th.tensor([0.3, -0.4]), th.tensor([[3.0, 4.0], [0.0, 12.0]])  # norms 0.5 and 13
    clipped_small, clipped_large = clip_by_norm([small, large], 1.0)
    assert th.equal(clipped_small, small)  # under the limit: unchanged
    assert th.linalg.vector_norm(clipped_large).item() == pytest.approx(1.0)
    assert th.allclose(clipped_large, large / 13.0)  # the direction is kept
    assert th.equal(large, th.tensor([[3.0, 4.0], [0.0, 12.0]]))  # the inputs are not modified


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_hand_written_and_autograd_steps_clip_alike_bit_for_bit(preset):
    manual, autograd = _model(preset, clip=0.05), _model(preset, clip=0.05, manual_backward=False)
    for model in (manual, autograd):
        _fill(model, 120)
    _assert_same(manual, autograd, _train(manual, sb3_step=False, calls=3, steps=4),
                 _train(autograd, sb3_step=False, calls=3, steps=4))


def test_clipping_changes_training_and_a_loose_limit_does_not():
    def trained(clip):
        model = _model("maddpg", clip=clip)
        _fill(model, 120)
        _train(model, sb3_step=False, calls=3, steps=4)
        return model.policy.state_dict()

    unclipped, tight, loose = trained(None), trained(1e-4), trained(1e9)
    assert all(th.equal(unclipped[key], loose[key]) for key in unclipped)
    assert not all(th.equal(unclipped[key], tight[key]) for key in unclipped)


def test_bad_clip_values_and_the_sb3_step_are_refused():
    for bad in (0.0, -1.0, float("inf"), True, "0.5"):
        with pytest.raises(ValueError, match="grad_clip_norm"):
            dataclasses.replace(PRESETS["maddpg"], grad_clip_norm=bad)
    assert AlgoPreset(name="x", algorithm="DDPG", grad_clip_norm=0.5).grad_clip_norm == 0.5
    with pytest.raises(ValueError, match="grad_clip_norm needs the fast gradient step"):
        _model("maddpg", clip=0.5, fast_update=False)
