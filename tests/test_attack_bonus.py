"""The training-reward bonus on hits (``attack_bonus``): the team's own hits pay ``(1 + b) r_hit`` in training,
the paper's reward is untouched, the batched team view pays the same, and the preset and the league carry it."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from policies.presets import PRESETS, AlgoPreset
from selfplay.league import LeagueConfig, LeagueError
from selfplay.league.controller import League
from selfplay.teamview.team_env import TeamEnv
from selfplay.teamview.team_vec_env import TeamVecEnv

# a short arena with sure hits: fights happen within the first episodes
SHORT = dict(arena_x=4.0, obstacle_x=(2.0, 1.5, 2.5), p_hit=0.9, max_steps=70)


def test_the_bonus_adds_b_times_the_own_hits_and_leaves_the_paper_reward():
    plain = TeamEnv("red", "intercept", shaping_gamma=0.95, zero_sum=True, **SHORT)
    bonus = TeamEnv("red", "intercept", shaping_gamma=0.95, zero_sum=True, attack_bonus=2.5, **SHORT)
    plain.reset(seed=4)
    bonus.reset(seed=4)
    g = np.random.default_rng(0)
    own_hits = 0.0
    for _ in range(300):
        action = g.uniform(-1, 1, plain.action_space.shape)
        _, r_plain, term, trunc, i_plain = plain.step(action)
        _, r_bonus, term_b, trunc_b, i_bonus = bonus.step(action)
        assert i_bonus["paper_reward"] == i_plain["paper_reward"] and (term, trunc) == (term_b, trunc_b)
        hits = float(np.sum(i_plain["r_attack"]))
        own_hits += hits
        assert r_bonus == pytest.approx(r_plain + 2.5 * hits, abs=1e-9)
        if term or trunc:
            assert i_bonus["episode_reward"] == i_plain["episode_reward"]
            plain.reset()
            bonus.reset()
    assert own_hits > 0, "the run must see the red team hit"


def test_the_batched_team_view_pays_the_same_bonus():
    vec = TeamVecEnv("blue", "intercept", num_envs=2, attack_bonus=1.5, zero_sum=True, **SHORT)
    dummy = DummyVecEnv([lambda: TeamEnv("blue", "intercept", attack_bonus=1.5, zero_sum=True, **SHORT)
                         for _ in range(2)])
    vec.seed(9)
    dummy.seed(9)
    np.testing.assert_array_equal(vec.reset(), dummy.reset())
    g = np.random.default_rng(1)
    paid = 0.0
    for _ in range(200):
        actions = g.uniform(-1, 1, (2,) + vec.action_space.shape).astype(np.float32)
        obs_v, rew_v, done_v, info_v = vec.step(actions)
        obs_d, rew_d, done_d, info_d = dummy.step(actions)
        np.testing.assert_array_equal(obs_v, obs_d)
        np.testing.assert_array_equal(rew_v, rew_d)
        np.testing.assert_array_equal(done_v, done_d)
        paid += sum(abs(float(r) - i["paper_reward"]) for r, i in zip(rew_v, info_v))
    assert paid > 0


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), True, "2"])
def test_bad_bonuses_are_refused_by_name(bad):
    with pytest.raises(ValueError, match="attack_bonus"):
        TeamEnv("red", attack_bonus=bad)
    with pytest.raises(ValueError, match="attack_bonus"):
        TeamVecEnv("red", num_envs=1, attack_bonus=bad)
    with pytest.raises(ValueError, match="attack_bonus"):
        AlgoPreset(**{**vars(PRESETS["maddpg"]), "attack_bonus": bad})


def test_the_bonus_needs_the_drones():
    with pytest.raises(ValueError, match="attack_bonus pays the drones' hits"):
        TeamEnv("good", "random", scenario="mpe2_simple_tag", attack_bonus=1.0)
    with pytest.raises(LeagueError, match="attack_bonus"):
        LeagueConfig(scenario="mpe2_simple_tag", preset_overrides={"attack_bonus": 1.0,
                                                                   "potential_shaping": False}).preset()


@pytest.mark.parametrize("n_envs", [1, 2])
def test_the_league_trains_on_the_presets_bonus(tmp_path, n_envs):
    config = LeagueConfig(rounds=1, seed=1, quiet=True, n_envs=n_envs, env={"max_steps": 20},
                          preset_overrides={"attack_bonus": 2.0, "actor_hidden": (8,), "critic_hidden": (8,)})
    league = League(config, tmp_path)
    for team in ("red", "blue"):
        assert league.train_envs[team].unwrapped.attack_bonus == 2.0  # the team view under the prior's wrapper
    assert league.eval_env.attack_bonus == 0.0  # the evaluation pays the paper's reward
    default = League(LeagueConfig(rounds=1, seed=1, quiet=True, env={"max_steps": 20}), tmp_path / "default")
    assert default.train_envs["red"].unwrapped.attack_bonus == 0.0
