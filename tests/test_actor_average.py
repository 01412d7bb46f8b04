"""The actor average kept for play (``actor_average_tau``): training unchanged, the Polyak recursion, freezing,
snapshots and the league's ``--snapshot-actor average``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from policies import make_model
from policies.presets import PRESETS, AlgoPreset
from selfplay.league import League, LeagueConfig, LeagueError, run_league
from selfplay.teamview.opponents import FrozenPolicy
from selfplay.teamview.snapshots import load_policy, read_info, save_snapshot
from selfplay.teamview.team_env import TeamEnv, team_layout

SHORT = dict(max_steps=40)
TINY = dict(actor_hidden=(16,), critic_hidden=(32,))


def model_of(preset="maddpg", seed=0, **overrides):
    env = TeamEnv("red", "idle", **SHORT)
    n, local, _ = team_layout(env.config)
    merged = {"buffer_size": 5_000, "learning_starts": 20, "output_init_scale": None, **overrides}
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=seed, overrides=merged, **TINY)


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def same(a, b):
    return all(th.equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_training_is_the_same_with_or_without_the_average(preset):
    plain = model_of(preset)
    plain.learn(150)
    averaged = model_of(preset, actor_average_tau=0.05)
    averaged.learn(150)
    for net in ("actor", "actor_target", "critic", "critic_target"):
        assert same(params(getattr(plain.policy, net)), params(getattr(averaged.policy, net))), net
    assert not same(params(averaged.policy.actor_average), params(averaged.policy.actor))
    assert not hasattr(plain.policy, "actor_average")


@pytest.mark.parametrize("preset", ["maddpg", "matd3"])
def test_the_average_follows_the_polyak_recursion_over_actor_updates(preset):
    tau = 0.2
    model = model_of(preset, actor_average_tau=tau)
    model.learn(60)  # fills the buffer past learning_starts
    expected = params(model.policy.actor_average)
    for _ in range(6):
        before = model._n_updates
        model.train(gradient_steps=1, batch_size=8)
        if model._n_updates % model.policy_delay == 0:  # an actor update happened in this step
            expected = [(1 - tau) * e + tau * a for e, a in zip(expected, params(model.policy.actor))]
        assert model._n_updates == before + 1
        for got, want in zip(params(model.policy.actor_average), expected):
            assert th.allclose(got, want, atol=1e-6, rtol=0)


def test_several_updates_at_once_and_bad_counts():
    model = model_of(actor_average_tau=0.1)
    with th.no_grad():
        for p in model.policy.actor.parameters():
            p.add_(1.0)
    start = params(model.policy.actor_average)
    model.policy.update_actor_average(3)
    weight = 1 - 0.9 ** 3
    for got, s, a in zip(params(model.policy.actor_average), start, params(model.policy.actor)):
        assert th.allclose(got, (1 - weight) * s + weight * a, atol=1e-6)
    model.policy.update_actor_average(0)
    with pytest.raises(ValueError, match="actor_updates"):
        model.policy.update_actor_average(-1)
    with pytest.raises(ValueError, match="keeps no actor average"):
        model_of().policy.update_actor_average(1)


@pytest.mark.parametrize("bad", [0.0, 1.5, -0.1, True, "x"])
def test_bad_tau_is_refused(bad):
    with pytest.raises(ValueError, match="actor_average_tau"):
        AlgoPreset(**{**vars(PRESETS["maddpg"]), "actor_average_tau": bad})


def test_frozen_average_and_snapshots(tmp_path):
    model = model_of(actor_average_tau=0.05)
    model.learn(150)
    average = model.policy.actor_average.state_dict()
    frozen = FrozenPolicy.from_model(model, actor="average")
    assert all(th.equal(frozen.actor.state_dict()[k], average[k]) for k in average)
    with pytest.raises(ValueError, match="actor average"):
        FrozenPolicy.from_model(model_of(), actor="average")

    path = tmp_path / "average.safetensors"
    save_snapshot(model, path, parts=("actor",), actor_source="average")
    assert read_info(path).metadata["actor_source"] == "average"
    played = load_policy(path)
    assert all(th.equal(played.actor.state_dict()[k], average[k]) for k in average)
    obs = model.env.observation_space.sample()[None]
    with th.no_grad():
        assert np.array_equal(played.actor(th.as_tensor(obs)).numpy(), model.policy.actor_average(th.as_tensor(obs)).numpy())

    full = tmp_path / "full.safetensors"
    save_snapshot(model, full)  # the default parts round-trip the average too
    restored = load_policy(full)
    state = model.policy.state_dict()
    assert set(restored.state_dict()) == set(state)
    assert all(th.equal(restored.state_dict()[k], state[k]) for k in state)
    with pytest.raises(ValueError, match="actor_source 'average' needs"):
        save_snapshot(model_of(), tmp_path / "no_average.safetensors", actor_source="average")
    assert not (tmp_path / "no_average.safetensors").exists()


def tiny_league(**kw):
    return LeagueConfig(mode="simultaneous", rounds=2, seed=3, env={"max_steps": 40}, quiet=True,
                        preset_overrides={"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10,
                                          "buffer_size": 5000, **kw.pop("preset", {})}, **kw)


def test_league_plays_and_stores_the_average(tmp_path):
    with pytest.raises(LeagueError, match="actor_average_tau"):
        tiny_league(snapshot_actor="average")
    league = League(tiny_league(snapshot_actor="average", preset={"actor_average_tau": 0.05}), tmp_path)
    league.write_round_files(league.play_round(1))
    for team in ("red", "blue"):
        path = tmp_path / "snapshots" / team / "round_001.safetensors"
        assert read_info(path).metadata["actor_source"] == "average"
        stored = load_policy(path).actor.state_dict()
        average = league.models[team].policy.actor_average.state_dict()
        assert all(th.equal(stored[k], average[k]) for k in average)
    run_league(tiny_league(snapshot_actor="average", preset={"actor_average_tau": 0.05}), tmp_path / "run")
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["snapshot_actor"] == "average" and config["preset_resolved"]["actor_average_tau"] == 0.05
