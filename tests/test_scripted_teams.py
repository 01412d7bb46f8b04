"""The scripted yardstick teams ``pursuit`` and ``evade``: resolved by name, deterministic, and doing what
their names say on a test episode (1 v 1, no obstacles) against an enemy that flies 15° off its flow field."""

from __future__ import annotations

import numpy as np
import pytest

from envs.config import UAVConfig
from selfplay.analysis.replay import record_match
from selfplay.teamview.opponents import SCRIPTED_TEAMS, EvadeTeam, PursuitTeam, make_opponent
from selfplay.teamview.team_env import TeamEnv

DUEL = UAVConfig(n_per_team=1, obstacle_x=(), obstacle_y=())


class VeeringTeam:
    """A handicapped enemy: every drone flies the largest yaw offset to its left, always."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([0.0, 1.0, 0.0], dtype=np.float32), state


def _distances(red: str, config: UAVConfig = DUEL) -> np.ndarray:
    """Red-blue distance at every step of one episode of ``red`` against the veering enemy."""
    env = TeamEnv("red", VeeringTeam(), config=config)
    player = make_opponent(red, 3 * config.n_per_team, config=config)
    obs, _ = env.reset(seed=0)
    world = env.parallel_env.world
    distances, done = [], False
    while not done:
        distances.append(float(np.linalg.norm(world.positions[0] - world.positions[1])))
        action, _ = player.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return np.asarray(distances)


def test_scripted_teams_are_named_and_resolved():
    assert {"idle", "random", "pursuit", "evade"} <= set(SCRIPTED_TEAMS)
    assert isinstance(make_opponent("pursuit", 12), PursuitTeam)
    assert isinstance(make_opponent("evade", 12), EvadeTeam)
    env = TeamEnv("blue", "pursuit")
    assert isinstance(env.opponent, PursuitTeam)


def test_pursuit_closes_and_evade_opens_the_distance():
    idle, pursuit, evade = (_distances(name) for name in ("idle", "pursuit", "evade"))
    steps = min(len(idle), len(pursuit), len(evade))
    assert pursuit.min() < idle.min() - 0.1  # measured: 0.24 m against idle's 0.55 m
    assert pursuit[:steps].mean() < idle[:steps].mean()
    assert evade.min() > idle.min()  # measured: 0.61 m
    assert evade[:steps].mean() > idle[:steps].mean()


def test_rules_are_deterministic_functions_of_the_observation():
    env = TeamEnv("red", "idle")
    obs, _ = env.reset(seed=3)
    for _ in range(120):
        obs, *_ = env.step(np.zeros(12, dtype=np.float32))
    for name in ("pursuit", "evade"):
        first, second = make_opponent(name, 12), make_opponent(name, 12)
        a, _ = first.predict(obs)
        assert np.array_equal(a, first.predict(obs.copy())[0]) and np.array_equal(a, second.predict(obs)[0])
        assert a.shape == (12,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
        assert np.all(a.reshape(4, 3)[:, 0] == 0.0)  # the tangent choice stays idle's
        batch, _ = first.predict(np.stack([obs, obs]))
        assert np.array_equal(batch, np.stack([a, a]))  # a TeamVecEnv's batched call gives the same


def test_pursuit_steers_toward_and_evade_away_from_an_enemy_to_the_left():
    local = np.zeros(31)
    local[0:3] = (5.0, 0.0, 0.0)      # target straight ahead (+x): the flow's heading
    local[12:15] = (0.3, 0.3, 0.05)   # the enemy ahead to the left, a little above
    local[29] = 1.0                   # alive
    obs = np.concatenate([local, np.zeros(90)])
    config = UAVConfig(n_per_team=1)
    pursuit, _ = make_opponent("pursuit", 3, config=config).predict(obs)
    evade, _ = make_opponent("evade", 3, config=config).predict(obs)
    assert pursuit[1] == 1.0 and pursuit[2] > 0  # 45° left: the full 15° offset; pitch up
    assert evade[1] == -1.0 and evade[2] < 0
    far = obs.copy()
    far[12:15] = (3.0, 3.0, 0.0)  # beyond evade's radius (2 x 0.4 m): evade flies the flow field
    assert np.all(make_opponent("evade", 3, config=config).predict(far)[0] == 0.0)
    done = obs.copy()
    done[30] = 1.0
    assert np.all(make_opponent("pursuit", 3, config=config).predict(done)[0] == 0.0)


def test_scripted_teams_play_matches_by_name():
    result = record_match("pursuit", "evade", DUEL, seed=1, noise=0.1, record=False)
    again = record_match("pursuit", "evade", DUEL, seed=1, noise=0.1, record=False)
    assert result["rewards"] == again["rewards"] and result["winner"] in ("red", "blue", "tie")


def test_scripted_teams_reject_what_they_cannot_read():
    with pytest.raises(ValueError, match="extended"):
        make_opponent("pursuit", 12, config=UAVConfig(obs_mode="paper"))
    with pytest.raises(ValueError, match="action entries"):
        make_opponent("evade", 9, config=UAVConfig())
    with pytest.raises(ValueError, match="unknown opponent 'chase'"):
        make_opponent("chase", 12)
    with pytest.raises(ValueError, match="evade_radius"):
        EvadeTeam(UAVConfig(), evade_radius=-1.0)
