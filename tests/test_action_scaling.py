"""policies.action_scaling: SB3's unscale / scale on the unit box in two operations, bit for bit."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from policies.action_scaling import is_unit_box, unit_rescale


def _sb3(space: spaces.Box) -> SimpleNamespace:
    return SimpleNamespace(action_space=space)


def _float32_near(value: float, count: int) -> np.ndarray:
    """``count`` consecutive float32 values on each side of ``value`` (the values themselves included)."""
    bits = np.array(value, dtype=np.float32).view(np.int32)
    below = np.arange(count, dtype=np.int32)
    return np.concatenate([(bits + below).view(np.float32), (bits - below).view(np.float32)])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_unit_rescale_is_sb3s_unscale_and_scale_bit_for_bit(dtype):
    space = spaces.Box(-1.0, 1.0, shape=(12,), dtype=dtype)
    rng = np.random.default_rng(0)
    # a million random values, every float32 within 2**16 ulps of -1, -0.5, 0 and 1 (inside [-1, 1]), and 0, +-1
    random = rng.uniform(-1.0, 1.0, size=1_000_000)
    edges = np.concatenate([_float32_near(v, 1 << 16) for v in (-1.0, -0.5, 0.0, 0.5, 1.0)] + [[0.0, -1.0, 1.0]])
    x = np.concatenate([random, edges.astype(np.float64)]).astype(dtype)
    x = x[(x >= -1.0) & (x <= 1.0)]
    x = x[: x.size // 12 * 12].reshape(-1, 12)
    unscaled = BasePolicy.unscale_action(_sb3(space), x)
    scaled = BasePolicy.scale_action(_sb3(space), x)
    ours = unit_rescale(x)
    assert ours.dtype == unscaled.dtype == scaled.dtype == dtype
    np.testing.assert_array_equal(ours.view(np.uint8), unscaled.view(np.uint8))  # bits, signed zeros included
    np.testing.assert_array_equal(ours.view(np.uint8), scaled.view(np.uint8))
    assert ours.min() >= -1.0 and ours.max() <= 1.0  # so the clip to the bounds after it changes nothing
    assert np.isnan(unit_rescale(np.array([np.nan], dtype=dtype)))[0]
    # outside [-1, 1] too (the policy's scale_action / unscale_action take any action): the same bits
    info = np.finfo(dtype)
    wide = np.concatenate([rng.uniform(-1e6, 1e6, 120_000), rng.standard_cauchy(120_000) * 10.0,
                           [info.max, -info.max, np.inf, -np.inf, info.tiny, -info.tiny, 2.0, -3.0]]).astype(dtype)
    wide = wide[: wide.size // 12 * 12].reshape(-1, 12)
    with np.errstate(over="ignore"):
        for method in (BasePolicy.unscale_action, BasePolicy.scale_action):
            np.testing.assert_array_equal(unit_rescale(wide).view(np.uint8), method(_sb3(space), wide).view(np.uint8))


def test_is_unit_box():
    assert is_unit_box(spaces.Box(-1.0, 1.0, shape=(12,), dtype=np.float32))
    assert is_unit_box(spaces.Box(np.full(3, -1.0), np.ones(3), dtype=np.float64))
    assert not is_unit_box(spaces.Box(0.0, 1.0, shape=(5,), dtype=np.float32))  # mpe2's continuous actions
    assert not is_unit_box(spaces.Box(np.array([-1.0, -2.0], np.float32), np.ones(2, np.float32), dtype=np.float32))
    assert not is_unit_box(spaces.Box(-1, 1, shape=(2,), dtype=np.int64))
    assert not is_unit_box(spaces.Discrete(3))


class _HalfBox(gym.ActionWrapper):
    """The team view with actions in [0, 1] (a Box that is not the unit box), mapped onto its [-1, 1]."""

    def __init__(self, env):
        super().__init__(env)
        self.action_space = spaces.Box(0.0, 1.0, shape=env.action_space.shape, dtype=np.float32)

    def action(self, action):
        return 2.0 * np.asarray(action) - 1.0


def _sharp_model(env, team_env):
    """A tiny CentralCriticTD3Policy TD3 model of ``env`` (``team_env``'s drones) with its actor's weights times 40,
    so its outputs spread across (-1, 1) and saturate at the bounds, where the rescaling rounds most."""
    import torch as th
    from stable_baselines3 import TD3

    from policies import CentralCriticTD3Policy
    from selfplay.teamview.team_env import team_layout

    n, local, _ = team_layout(team_env.config)
    model = TD3(CentralCriticTD3Policy, env, seed=0, device="cpu",
                policy_kwargs=dict(net_arch=dict(pi=[8], qf=[8]), n_agents=n, local_obs_dim=local))
    with th.no_grad():
        for parameter in model.policy.actor.parameters():
            parameter.mul_(40.0)
    return model


@pytest.mark.parametrize("unit", [True, False])
def test_the_policys_rescaling_and_predict_are_sb3s_on_either_box(unit):
    """CentralCriticTD3Policy's scale_action, unscale_action and predict give the bits of SB3's BasePolicy methods
    and TD3Policy's actor call (its features extractor included)."""
    import torch as th
    from stable_baselines3.td3.policies import TD3Policy

    from selfplay.teamview.team_env import TeamEnv

    team_env = TeamEnv("red", "idle")
    env = team_env if unit else _HalfBox(team_env)
    policy = _sharp_model(env, team_env).policy
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.5, 1.5, size=(256, env.action_space.shape[0])).astype(np.float32)
    for name in ("scale_action", "unscale_action"):
        ours, sb3 = getattr(policy, name)(actions), getattr(BasePolicy, name)(policy, actions)
        np.testing.assert_array_equal(ours.view(np.uint8), sb3.view(np.uint8), err_msg=name)
    env.observation_space.seed(3)
    observations = np.stack([env.observation_space.sample() for _ in range(64)])
    observations *= rng.uniform(0.0, 1.0, size=(64, 1)).astype(np.float32)
    with th.no_grad():
        raw = TD3Policy._predict(policy, th.as_tensor(observations.copy())).numpy()
    expected = BasePolicy.unscale_action(policy, raw)
    ours, _ = policy.predict(observations, deterministic=True)
    np.testing.assert_array_equal(ours.view(np.uint8), expected.view(np.uint8))
    assert np.any(np.abs(raw) == 1.0) and np.any(np.abs(raw) < 1.0)  # saturated and unsaturated entries
    # predict's shorter path (a float32 array: one row, a batch, a view off the usual alignment) is SB3's
    for obs in (observations[0], observations[1], observations[:5], observations[1:6]):
        np.testing.assert_array_equal(policy.predict(obs)[0].view(np.uint8),
                                      BasePolicy.predict(policy, obs)[0].view(np.uint8))
    as_float64, _ = policy.predict(observations.astype(np.float64))  # another dtype: SB3's own path
    np.testing.assert_array_equal(as_float64, expected)
    assert policy.device == next(policy.parameters()).device
    with pytest.raises(ValueError):  # SB3's check of the shape stays
        policy.predict(observations[:, :-1])


@pytest.mark.parametrize("unit", [True, False])
@pytest.mark.slow
def test_frozen_policy_predicts_sb3s_actions_on_either_box(unit):
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.team_env import TeamEnv

    team_env = TeamEnv("red", "idle")
    env = team_env if unit else _HalfBox(team_env)
    model = _sharp_model(env, team_env)
    frozen = FrozenPolicy.from_model(model, prior_config=team_env.config)
    assert frozen._unit_box is unit
    rng = np.random.default_rng(1)
    env.observation_space.seed(0)
    observations = np.stack([env.observation_space.sample() for _ in range(64)])
    observations *= rng.uniform(0.0, 1.0, size=(64, 1)).astype(np.float32)  # small inputs: unsaturated outputs
    expected, _ = model.predict(observations, deterministic=True)
    ours, _ = frozen.predict(observations)
    assert ours.dtype == expected.dtype
    np.testing.assert_array_equal(ours.view(np.uint8), expected.view(np.uint8))
    assert observations[1].ctypes.data % 16 == 8  # odd rows start 8 bytes off a fresh array's alignment
    for row in observations[:16]:  # one row at a time, as the league plays (a one-row product has its own bits)
        np.testing.assert_array_equal(frozen.predict(row)[0].view(np.uint8),
                                      model.predict(row, deterministic=True)[0].view(np.uint8))
    bound = 1.0 if unit else 0.0
    assert np.any(np.abs(expected) == 1.0) and np.any(np.abs(expected) < 1.0) and np.any(expected == -bound)


@pytest.mark.slow
def test_an_observation_view_off_the_usual_alignment_gets_sb3s_bits():
    """MKL's products depend on the input's alignment; FrozenPolicy.predict copies a view that is off it."""
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.team_env import TeamEnv

    env = TeamEnv("red", "idle")
    model = _sharp_model(env, env)
    frozen = FrozenPolicy.from_model(model)
    checked = 0
    for seed in range(5):  # 320 rows; without the copy some fly other last bits than SB3's predict
        env.observation_space.seed(seed)
        batch = np.stack([env.observation_space.sample() for _ in range(64)])
        for row in batch:  # odd rows are views 8 bytes off a fresh array's alignment
            checked += row.ctypes.data % 16 == 8
            np.testing.assert_array_equal(frozen.predict(row)[0].view(np.uint8),
                                          model.predict(row, deterministic=True)[0].view(np.uint8))
    assert checked == 5 * 32
