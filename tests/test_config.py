"""Tests of :mod:`envs.config`: validation with messages naming the field, overrides parsing, bad actions."""

from __future__ import annotations

import numpy as np
import pytest

from envs import uav_confrontation_v0
from envs.config import UAVConfig, parse_env_overrides


# ---------------------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"foo": 1}, "foo"),
        ({"speed": -0.2}, "speed"),
        ({"speed": 0.0}, "speed"),
        ({"detect_angle_deg": 0.0}, "detect_angle_deg"),
        ({"detect_angle_deg": 361.0}, "detect_angle_deg"),
        ({"n_per_team": 0}, "n_per_team"),
        ({"z_min": 2.0, "z_max": 2.0}, "z_min"),
        ({"z_min": 1.5, "z_max": 1.0, "start_z": 1.2}, "z_min"),
        ({"p_hit": 1.5}, "p_hit"),
        ({"p_hit": -0.1}, "p_hit"),
        ({"obs_mode": "x"}, "obs_mode"),
        ({"dt": float("nan")}, "dt"),
        ({"blood": 0}, "blood"),
        ({"obstacle_y": (1.0, 2.0)}, "obstacle_y"),
    ],
)
def test_bad_config_raises_naming_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        uav_confrontation_v0.parallel_env(**overrides)
    with pytest.raises(ValueError, match=field):
        UAVConfig.from_dict(overrides)


def test_unknown_key_message_lists_only_that_key_as_unknown():
    with pytest.raises(ValueError) as info:
        uav_confrontation_v0.parallel_env(foo=1, p_hit=0.5)
    message = str(info.value)
    assert "foo" in message and "unknown" in message


def test_valid_edge_values_are_accepted():
    # the closed ends of the documented ranges must not raise
    cfg = UAVConfig(detect_angle_deg=360.0, p_hit=1.0, obstacle_max_speed=0.0)
    assert cfg.detect_angle_deg == 360.0 and cfg.p_hit == 1.0
    assert UAVConfig(p_hit=0.0).p_hit == 0.0
    assert UAVConfig(n_per_team=1).start_y == (3.0,)


def test_config_is_frozen_and_defaults_match_spec():
    cfg = UAVConfig()
    with pytest.raises(Exception):
        cfg.speed = 1.0  # type: ignore[misc]
    assert cfg.n_per_team == 4
    assert (cfg.arena_x, cfg.arena_y, cfg.z_min, cfg.z_max) == (8.0, 6.0, 0.2, 2.0)
    assert cfg.start_y == (1.5, 2.5, 3.5, 4.5)
    assert (cfg.red_start_x, cfg.start_z) == (1.0, 0.5)
    assert (cfg.drone_radius, cfg.speed, cfg.detect_radius, cfg.detect_angle_deg) == (0.1, 0.2, 0.4, 60.0)
    assert (cfg.blood, cfg.p_hit) == (3, 0.3)
    assert (cfg.obstacle_radius, cfg.obstacle_height) == (0.4, 1.0)
    assert cfg.obstacle_x == (4.0, 4.0, 4.0) and cfg.obstacle_y == (1.5, 3.0, 4.5)
    assert (cfg.obstacle_amplitude, cfg.obstacle_max_speed) == (0.5, 0.05)
    assert (cfg.dt, cfg.max_yaw_step_deg, cfg.max_pitch_deg) == (0.1, 15.0, 30.0)
    assert (cfg.max_path_length, cfg.complete_distance, cfg.max_steps) == (12.0, 0.15, 5000)
    # saturation 0.1 and stall_ratio 0.25 are the project's documented departures (docs/design.md#environment)
    assert (cfg.rho0, cfg.sigma0, cfg.saturation, cfg.stall_ratio) == (2.5, 0.5, 0.1, 0.25)
    assert cfg.obs_mode == "extended"
    assert np.isclose(cfg.step_length, 0.02)


def test_replace_and_round_trip():
    cfg = UAVConfig(p_hit=0.5, obstacle_y=(1.0, 2.0, 3.0))
    again = UAVConfig.from_dict(cfg.to_dict())
    assert again == cfg
    assert cfg.replace(p_hit=0.1).p_hit == 0.1
    with pytest.raises(ValueError, match="bogus"):
        cfg.replace(bogus=3)
    with pytest.raises(ValueError, match="p_hit"):
        cfg.replace(p_hit=2.0)


def test_env_accepts_config_object_and_overrides():
    env = uav_confrontation_v0.parallel_env(config=UAVConfig(n_per_team=2), p_hit=0.7)
    assert env.config.p_hit == 0.7 and env.config.n_per_team == 2
    assert env.possible_agents == ["red_0", "red_1", "blue_0", "blue_1"]


# ---------------------------------------------------------------------------------------------- --env parsing
def test_parse_env_overrides_types_values():
    out = parse_env_overrides(["p_hit=0.5", "obs_mode=paper", "obstacle_y=1,2,3"])
    assert out == {"p_hit": 0.5, "obs_mode": "paper", "obstacle_y": (1.0, 2.0, 3.0)}
    assert isinstance(out["p_hit"], float)
    assert isinstance(out["obs_mode"], str)
    assert isinstance(out["obstacle_y"], tuple) and all(isinstance(v, float) for v in out["obstacle_y"])
    more = parse_env_overrides(["n_per_team=2", "moving_obstacle_flow=false", "max_steps=100"])
    assert more == {"n_per_team": 2, "moving_obstacle_flow": False, "max_steps": 100}
    assert type(more["n_per_team"]) is int and type(more["moving_obstacle_flow"]) is bool
    # the parsed values build a valid config
    cfg = UAVConfig.from_dict(out)
    assert cfg.obstacle_y == (1.0, 2.0, 3.0) and cfg.obs_mode == "paper"


@pytest.mark.parametrize(
    "pairs, needle",
    [
        (["nonsense_key=1"], "nonsense_key"),
        (["p_hit"], "p_hit"),
        (["n_per_team=two"], "n_per_team"),
        (["p_hit=abc"], "p_hit"),
        (["moving_obstacle_flow=maybe"], "moving_obstacle_flow"),
    ],
)
def test_parse_env_overrides_rejects_bad_input(pairs, needle):
    with pytest.raises(ValueError, match=needle):
        parse_env_overrides(pairs)


# ---------------------------------------------------------------------------------------------- bad actions
def _zero_actions(env):
    return {a: np.zeros(3, np.float32) for a in env.agents}


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(2, np.float32),
        np.zeros((3, 1), np.float32),
        np.zeros(4, np.float32),
        np.array([0.0, np.nan, 0.0], np.float32),
        np.array([np.inf, 0.0, 0.0], np.float32),
        np.array([0.0, 0.0, -np.inf]),
    ],
    ids=["short", "column", "long", "nan", "inf", "-inf"],
)
def test_bad_action_raises_naming_agent_and_leaves_state_clean(bad):
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=0)
    for _ in range(5):
        env.step(_zero_actions(env))
    world = env.unwrapped.world
    before = world.positions.copy()
    step_before = world.step_count
    actions = _zero_actions(env)
    actions["blue_2"] = bad
    with pytest.raises(ValueError, match="blue_2"):
        env.step(actions)
    assert np.all(np.isfinite(world.positions))
    assert np.all(np.isfinite(world.velocities))
    assert np.array_equal(world.positions, before), "a rejected step must not move anything"
    assert world.step_count == step_before
    obs, rewards, *_ = env.step(_zero_actions(env))
    assert world.step_count == step_before + 1
    assert np.all(np.isfinite(world.positions))
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    assert all(np.isfinite(r) for r in rewards.values())
    assert not np.array_equal(world.positions, before)


def test_unknown_agent_in_actions_raises():
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=0)
    actions = _zero_actions(env)
    actions["green_0"] = np.zeros(3)
    with pytest.raises(ValueError, match="green_0"):
        env.step(actions)


def test_out_of_range_finite_actions_are_clipped():
    a = uav_confrontation_v0.parallel_env(obstacle_max_speed=0.0)
    b = uav_confrontation_v0.parallel_env(obstacle_max_speed=0.0)
    a.reset(seed=0)
    b.reset(seed=0)
    g = np.random.default_rng(5)
    for _ in range(40):
        raw = {agent: g.uniform(-4.0, 4.0, 3) for agent in a.agents}
        a.step(raw)
        b.step({agent: np.clip(v, -1.0, 1.0) for agent, v in raw.items()})
    assert np.array_equal(a.unwrapped.world.positions, b.unwrapped.world.positions)
