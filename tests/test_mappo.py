"""MAPPO (``--algo mappo``): the team view, the centralized value, decentralized execution, save/load, the league."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from torch.optim.optimizer import register_optimizer_step_post_hook

from policies.central_value import CentralValuePPOPolicy
from policies.presets import PRESETS, OnPolicyPreset, make_model
from selfplay.league import LeagueConfig, LeagueError, main, run_league
from selfplay.teamview.opponents import FrozenPolicy
from selfplay.teamview.snapshots import load_model, load_policy, read_info, save_snapshot
from selfplay.teamview.team_env import TeamEnv
from selfplay.teamview.training import make_training_env, training_config

TINY_ENV = {"max_steps": 40}
TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [16], "n_steps": 40, "batch_size": 20, "n_epochs": 2}
CLI_TINY = ["--algo", "mappo", "--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset",
            "critic_hidden=[16]", "--preset", "n_steps=40", "--preset", "batch_size=20", "--preset", "n_epochs=2",
            "--rate-every", "0"]


def tiny_model(seed: int = 0, **policy_overrides) -> PPO:
    env = TeamEnv("red", "idle")
    model = make_model("mappo", env, seed=seed, overrides={"n_steps": 16, "batch_size": 8, "n_epochs": 1},
                       actor_hidden=(16,), critic_hidden=(16,), **policy_overrides)
    return model


def random_weights(model: PPO, seed: int = 0) -> None:
    """Random actor and value weights (the preset starts the actor's last layer at zero)."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for parameter in model.policy.parameters():
            parameter.copy_(th.randn(parameter.shape, generator=generator) * 0.3)


def observations(model: PPO, n: int = 5, seed: int = 0) -> th.Tensor:
    rng = np.random.default_rng(seed)
    return th.as_tensor(rng.uniform(-1, 1, size=(n, *model.observation_space.shape)).astype(np.float32))


def test_the_policy_reads_the_team_view_layout_from_the_env():
    model = tiny_model()
    policy = model.policy
    env = TeamEnv("red", "idle")
    assert isinstance(policy, CentralValuePPOPolicy)
    assert (policy.n_agents, policy.local_obs_dim) == (env.n_agents, env.local_obs_dim)
    assert policy.layout.obs_dim == env.observation_space.shape[0]
    assert policy.layout.action_dim == env.action_space.shape[0]
    # the actor's last layer starts at zero: every drone's mean action is 0, what the env flies for action 0
    obs = observations(model)
    assert th.equal(policy.get_distribution(obs).distribution.mean, th.zeros(5, policy.layout.action_dim))
    assert np.allclose(policy.action_std(), 0.1)


def test_decentralized_execution_one_drones_action_ignores_the_other_slices():
    model = tiny_model()
    random_weights(model)
    policy, layout = model.policy, model.policy.layout
    obs = observations(model)
    changed = obs.clone()
    L, A = layout.local_obs_dim, layout.agent_action_dim
    changed[:, L:layout.local_block_dim] += 0.5  # every drone's slice but drone 0's
    changed[:, layout.local_block_dim:] -= 0.5  # and the global state
    with th.no_grad():
        before, after = policy.get_distribution(obs).distribution, policy.get_distribution(changed).distribution
    assert th.equal(before.mean[:, :A], after.mean[:, :A])
    assert th.equal(before.stddev, after.stddev)
    assert not th.allclose(before.mean[:, A:], after.mean[:, A:])
    # drone 0's sampled action's log-probability is its own Gaussian's: the same under either observation
    action = before.sample()
    assert th.equal(before.log_prob(action)[:, :A], after.log_prob(action)[:, :A])


def test_the_value_is_centralized_it_sees_every_drones_slice_and_the_global_state():
    model = tiny_model()
    random_weights(model)
    policy, layout = model.policy, model.policy.layout
    obs = observations(model)
    with th.no_grad():
        base = policy.predict_values(obs)
        for start, stop in [(layout.local_obs_dim * k, layout.local_obs_dim * (k + 1)) for k in range(layout.n_agents)
                            ] + [(layout.local_block_dim, layout.obs_dim)]:
            changed = obs.clone()
            changed[:, start:stop] += 0.5
            assert not th.allclose(policy.predict_values(changed), base), f"entries {start}..{stop}"
    assert base.shape == (5, 1)


def test_ppo_save_load_round_trips_the_parameters_exactly(tmp_path):
    model = tiny_model(seed=3)
    model.learn(32)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", env=TeamEnv("red", "idle"))
    assert isinstance(loaded.policy, CentralValuePPOPolicy)
    original, restored = model.policy.state_dict(), loaded.policy.state_dict()
    assert original.keys() == restored.keys()
    assert all(th.equal(original[k], restored[k]) for k in original)
    obs = observations(model).numpy()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_a_mappo_snapshot_plays_the_policys_mean_and_is_not_a_trainable_model(tmp_path):
    model = tiny_model(seed=4)
    random_weights(model, seed=1)
    path = tmp_path / "red.safetensors"
    save_snapshot(model, path, team="red", round_index=7)
    info = read_info(path)
    assert info.algorithm == "PPO" and info.round == 7 and info.metadata["parts"] == ["actor"]
    policy = load_policy(path)
    actor = model.policy.actor.state_dict()
    assert all(th.equal(policy.actor.state_dict()[k], actor[k]) for k in actor)
    obs = observations(model).numpy()
    mean = model.policy.get_distribution(th.as_tensor(obs)).distribution.mean.detach().numpy()
    played = FrozenPolicy.load(path).predict(obs)[0]
    assert np.allclose(played, np.clip(mean, -1, 1), atol=1e-6)
    assert np.array_equal(played, FrozenPolicy.from_model(model).predict(obs)[0])
    with pytest.raises(ValueError, match="PPO-trained.*load_policy"):
        load_model(path)


def test_the_prior_rides_along_from_the_env_to_the_snapshot(tmp_path):
    training = training_config()
    env = make_training_env("red", training, gamma=PRESETS["mappo"].gamma)
    model = make_model("mappo", env, training=training, overrides={"n_steps": 16, "batch_size": 8})
    assert model.policy.action_prior == training.action_prior == "intercept"
    assert model.policy.action_prior_scale == training.action_prior_scale
    save_snapshot(model, tmp_path / "s.safetensors")
    frozen = FrozenPolicy.load(tmp_path / "s.safetensors")
    assert frozen.prior is not None and load_policy(tmp_path / "s.safetensors").action_prior_scale == 0.25


@pytest.mark.parametrize("field, value", [("n_steps", 0), ("batch_size", -1), ("n_epochs", 1.5),
                                          ("clip_range", 0.0), ("gae_lambda", 1.5), ("ent_coef", -0.1),
                                          ("log_std_init", math.inf), ("actor_hidden", (0,))])
def test_the_on_policy_preset_refuses_bad_values_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        OnPolicyPreset(name="mappo", **{field: value})


def rows_of(out):
    with open(out / "rounds.csv") as handle:
        return [{k: v for k, v in row.items() if not k.endswith("_seconds")} for row in csv.DictReader(handle)]


@pytest.mark.slow
def test_a_tiny_mappo_league_runs_records_its_preset_and_resumes_as_a_straight_run(tmp_path):
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    assert main(["--rounds", "4", "--seed", "5", "--out", str(straight), *CLI_TINY]) == 0
    assert main(["--rounds", "2", "--seed", "5", "--out", str(resumed), *CLI_TINY]) == 0
    assert main(["--rounds", "4", "--seed", "5", "--out", str(resumed), "--resume", *CLI_TINY]) == 0
    assert rows_of(resumed) == rows_of(straight)
    config = json.loads((straight / "config.json").read_text())
    assert config["algo"] == "mappo" and config["preset_resolved"]["algorithm"] == "PPO"
    assert config["preset_resolved"]["n_steps"] == 40 and config["preset_resolved"]["n_epochs"] == 2
    for row in rows_of(straight):
        trainers = len(row["trained"].split("+"))
        assert int(row["env_steps"]) == 40 * trainers  # one rollout of n_steps a trainer
        assert int(row["gradient_steps"]) == 2 * 2 * trainers  # n_epochs x two minibatches of 20
    assert not list((straight / "checkpoint").glob("buffers/*.npz"))  # no replay buffer to keep
    # a trained team's snapshot moved, a frozen one's did not
    rows = rows_of(straight)
    for r in range(2, 5):
        trained = rows[r - 1]["trained"].split("+")
        for team in ("red", "blue"):
            before = load_policy(straight / "snapshots" / team / f"round_{r - 1:03d}.safetensors").actor.state_dict()
            after = load_policy(straight / "snapshots" / team / f"round_{r:03d}.safetensors").actor.state_dict()
            assert all(th.equal(before[k], after[k]) for k in before) == (team not in trained)


@pytest.mark.parametrize("batch_size, minibatches", [(20, 6), (50, 3)])
def test_episodes_per_round_multiplies_a_mappo_rounds_rollout(tmp_path, batch_size, minibatches):
    """gradient_steps is the optimizer steps PPO took, counted apart here by a global optimizer hook: n_epochs x
    the minibatches of a 120-step rollout (with batch_size 50 the last one holds 20 steps)."""
    config = LeagueConfig(algo="mappo", rounds=1, episodes_per_round=3, env=dict(TINY_ENV),
                          preset_overrides=dict(TINY_PRESET, batch_size=batch_size), rate_every=0, quiet=True)
    steps = []
    handle = register_optimizer_step_post_hook(lambda *args: steps.append(args[0]))
    try:
        rows = run_league(config, tmp_path)
    finally:
        handle.remove()
    assert rows[0]["env_steps"] == 2 * 3 * 40
    assert len({id(optimizer) for optimizer in steps}) == 2  # the two teams' policy optimizers, nothing else
    assert rows[0]["gradient_steps"] == len(steps) == 2 * 2 * minibatches  # two trainers, two epochs


@pytest.mark.parametrize("args, message", [
    (["--opponents", "pool"], "--opponents pool"),
    (["--preset", "n_epochs=0"], "n_epochs"),
    (["--preset", "learning_starts=10"], "learning_starts"),
])
def test_bad_mappo_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert main(["--out", str(out), "--algo", "mappo", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()
    with pytest.raises(LeagueError):
        LeagueConfig(algo="mappo", opponents="pool")


def test_a_recorded_mappo_preset_with_a_removed_field_reads_at_its_default_and_is_refused_when_on():
    import dataclasses

    from policies.presets import ON_POLICY_REMOVED_FIELDS, without_removed_fields

    values = dataclasses.asdict(PRESETS["mappo"])
    assert without_removed_fields({**values, **ON_POLICY_REMOVED_FIELDS}) == values
    with pytest.raises(ValueError, match="learning_rate_halflife=25 was removed"):
        without_removed_fields({**values, "learning_rate_halflife": 25})
