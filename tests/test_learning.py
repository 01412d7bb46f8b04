"""The learner: where a fresh actor starts, the potential-based shaping, the actor's pre-tanh penalty."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from policies import PRESETS, make_model
from policies.presets import OnPolicyPreset
from selfplay.teamview.team_env import TeamEnv, team_layout


def _model(env, preset="maddpg", **overrides):
    n, local, _ = team_layout(env.config)
    small = {"n_steps": 50} if isinstance(PRESETS[preset], OnPolicyPreset) else {"learning_starts": 10,
                                                                                "buffer_size": 2000}
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=0, overrides={**small, **overrides})


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_a_fresh_model_flies_the_flow_field(preset):
    """The presets zero the actor's last layer: every action of a new model is exactly 0, the pure flow field."""
    env = TeamEnv("red", "random")
    model = _model(env, preset)
    assert PRESETS[preset].output_init_scale == 0.0
    obs, _ = env.reset(seed=4)
    for _ in range(30):
        action, _ = model.predict(obs, deterministic=True)
        assert np.array_equal(action, np.zeros_like(action))
        obs, *_ = env.step(env.action_space.sample())


def test_pytorch_default_initialisation_stays_available():
    env = TeamEnv("red", "idle")
    model = _model(env, output_init_scale=None)
    obs, _ = env.reset(seed=4)
    action, _ = model.predict(obs, deterministic=True)
    assert np.count_nonzero(action) == action.size


def _episode(env, seed, actions_seed=0):
    rng = np.random.default_rng(actions_seed)
    env.reset(seed=seed)
    shaped, paper, levels = [], [], []
    while True:
        _, reward, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape))
        shaped.append(reward)
        paper.append(info["paper_reward"])
        levels.append(float(info["r_distance"].sum()))
        if terminated or truncated:
            return np.array(shaped), np.array(paper), levels, terminated


@pytest.mark.parametrize("gamma", [0.9, 0.95])
def test_potential_shaping_changes_discounted_returns_only_by_the_start_potential(gamma):
    """Σ γ^t r'_t = Σ γ^t r_t − Φ(s_0) on a terminated episode (Φ = 0 at termination): the shaping is
    potential-based, so every policy's discounted return moves by the same constant and the optimal policy
    stays the same (Ng, Harada, Russell 1999)."""
    config = dict(n_per_team=2, obstacle_x=(4.0,), obstacle_y=(3.0,))
    shaped_env = TeamEnv("red", "idle", shaping_gamma=gamma, **config)
    plain_env = TeamEnv("red", "idle", **config)
    shaped, paper, _, terminated = _episode(shaped_env, seed=5)
    plain, _, _, _ = _episode(plain_env, seed=5)
    assert terminated
    np.testing.assert_array_equal(paper, plain)  # the reported reward is docs/environment.md#rewards's
    discounts = gamma ** np.arange(len(shaped))
    start_potential = -2.0 / (1.0 - gamma)  # both drones start at d = d_es: r_e = -1 each
    assert float(discounts @ shaped) == pytest.approx(float(discounts @ plain) - start_potential, rel=1e-9)
    # and the constant level of the distance term is gone: flying toward the targets now pays
    assert np.median(shaped[:50]) > 0 > np.median(plain[:50])


def test_shaping_gamma_is_validated():
    for bad in (1.0, -0.1, "0.9", True):
        with pytest.raises(ValueError, match="shaping_gamma"):
            TeamEnv("red", "idle", shaping_gamma=bad)


def test_preactivation_penalty_pulls_the_pre_tanh_outputs_toward_zero():
    """With the critic's gradient removed, the penalty alone shrinks the actor's pre-tanh outputs; without
    it the same step leaves the actor as it is."""
    env = TeamEnv("red", "idle")
    obs = th.as_tensor(np.stack([env.reset(seed=s)[0] for s in range(8)]))
    sizes = []
    for penalty in (0.0, 1.0):
        model = _model(env, output_init_scale=None, preactivation_penalty=penalty)
        actor = model.policy.actor
        actor.set_training_mode(True)
        before = th.atanh(actor(obs).detach().clamp(-0.999999, 0.999999)).pow(2).mean()
        optimizer = th.optim.SGD(actor.parameters(), lr=1e-3)
        optimizer.zero_grad()
        (actor(obs) * 0.0).sum().backward()  # a zero actor loss: only the penalty's gradient remains
        optimizer.step()
        after = th.atanh(actor(obs).detach().clamp(-0.999999, 0.999999)).pow(2).mean()
        sizes.append((float(before), float(after)))
    (before_off, after_off), (before_on, after_on) = sizes
    assert after_off == pytest.approx(before_off, rel=1e-7)
    assert after_on < 0.9 * before_on


@pytest.mark.slow
def test_training_against_idle_beats_the_flow_field_on_the_real_scenario():
    """The default 4v4 scenario, the default ``maddpg`` preset and the bare actor's training env (the drones'
    training settings without the prior and the zero-sum reward: potential shaping at the preset's γ), nothing cut:
    after 40,000 env steps against ``idle`` (about 130 episodes, a little more than a 100-round paper league gives a
    team), the trained red team's margin over idle beats idle's own margin on the same 30 evaluation seeds. The old
    learner (PyTorch init, no penalty) fell about 140 below idle within 20,000 steps (docs/experiments.md)."""
    from selfplay.analysis.evaluation import evaluate_matchup, summarize_matches
    from selfplay.scenarios.uav import UAV_BARE_LEARNER
    from selfplay.teamview.opponents import FrozenPolicy, IdleTeam
    from selfplay.teamview.training import make_training_env, training_config

    threads = th.get_num_threads()
    th.set_num_threads(1)  # one thread: the same arithmetic on every machine of this kind
    try:
        preset = PRESETS["maddpg"]
        training = training_config(overrides=UAV_BARE_LEARNER)
        assert training.potential_shaping and not training.zero_sum and training.action_prior is None
        env = make_training_env("red", training, gamma=preset.gamma)
        n, local, _ = team_layout(env.config)
        model = make_model(preset, env, n_agents=n, local_obs_dim=local, seed=1, training=training,
                           overrides={"replay_buffer_kwargs": {"handle_timeout_termination": True}})
        model.learn(40_000)
        seeds = [10_000 + k for k in range(30)]
        idle = IdleTeam(3 * n)
        trained = summarize_matches(evaluate_matchup(FrozenPolicy.from_model(model), idle, env.config, seeds, 0.1))
        baseline = summarize_matches(evaluate_matchup(idle, idle, env.config, seeds, 0.1))
    finally:
        th.set_num_threads(threads)
    assert trained["margin"] > baseline["margin"], (trained, baseline)
