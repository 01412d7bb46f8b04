"""The actor's own learning rate (preset ``actor_learning_rate``: two time scales, the critic keeps
``learning_rate``): where each optimizer's rate lands, the fast step keeps SB3's arithmetic with it, it changes
only what it should, it survives save / load, and bad values are refused."""

from __future__ import annotations

import pytest
import torch as th

from policies import make_model
from policies.presets import AlgoPreset
from selfplay.teamview.team_env import TeamEnv, team_layout
from tests.test_fast_update import _assert_same, _fill, _train


def _model(preset: str = "maddpg", **overrides):
    env = TeamEnv("red", "idle", max_steps=30)
    n, local, _ = team_layout(env.config)
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=0, actor_hidden=(16,), critic_hidden=(32,),
                      overrides={"buffer_size": 500, "learning_starts": 40, **overrides})


def _rates(model) -> tuple[float, float]:
    return model.actor.optimizer.param_groups[0]["lr"], model.critic.optimizer.param_groups[0]["lr"]


def test_actor_and_critic_get_their_own_rates_before_and_after_training():
    model = _model(actor_learning_rate=1e-4)
    assert _rates(model) == (1e-4, 1e-3)
    _fill(model, 120)
    _train(model, sb3_step=False, calls=2, steps=3)
    assert _rates(model) == (1e-4, 1e-3)
    assert model.logger.name_to_value["train/actor_learning_rate"] == 1e-4
    assert _rates(_model()) == (1e-3, 1e-3)  # unset: SB3's one schedule for both


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_the_fast_step_keeps_sb3_arithmetic_with_an_actor_rate(preset):
    fast, sb3 = _model(preset, actor_learning_rate=3e-4), _model(preset, actor_learning_rate=3e-4)
    for model in (fast, sb3):
        _fill(model, 120)
    _assert_same(fast, sb3, _train(fast, sb3_step=False, calls=3, steps=4), _train(sb3, sb3_step=True, calls=3, steps=4))


def test_the_actor_rate_changes_the_actor_update_only_where_it_differs():
    same, default, slow = _model(actor_learning_rate=1e-3), _model(), _model(actor_learning_rate=1e-5)
    for model in (same, default, slow):
        _fill(model, 120)
    after = [_train(model, sb3_step=False, calls=1, steps=1) for model in (same, default, slow)]
    assert after[0]["logged"].pop("train/actor_learning_rate") == 1e-3
    _assert_same(same, default, after[0], after[1])  # equal to learning_rate: the default, bit for bit
    # one step: the critic's update (which comes first and reads the old actor) is the same, the actor's is not
    for key, value in default.policy.critic.state_dict().items():
        assert th.equal(value, slow.policy.critic.state_dict()[key]), key
    assert any(not th.equal(a, b) for a, b in zip(default.policy.actor.parameters(), slow.policy.actor.parameters()))


def test_the_actor_rate_survives_save_and_load(tmp_path):
    model = _model(actor_learning_rate=2e-4)
    model.save(tmp_path / "model.zip")
    loaded = type(model).load(tmp_path / "model.zip", env=model.get_env())
    assert loaded.actor_learning_rate == 2e-4
    assert _rates(loaded) == (2e-4, 1e-3)


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("inf"), True, "1e-4"])
def test_bad_actor_rates_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="actor_learning_rate"):
        AlgoPreset(name="x", algorithm="DDPG", actor_learning_rate=bad)
    with pytest.raises(ValueError, match="actor_learning_rate"):
        _model(actor_learning_rate=bad)
