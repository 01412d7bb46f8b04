"""Policy snapshots (.safetensors + JSON): exact round trips, and a clear refusal of every bad file."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, TD3

from envs.config import UAVConfig
from policies import make_model
from policies.presets import PRESETS
from selfplay.teamview import snapshots
from selfplay.teamview.opponents import FrozenPolicy, load_snapshot, make_prior
from selfplay.teamview.snapshots import (
    SnapshotInfo,
    load_model,
    load_policy,
    policy_parameters,
    read_info,
    save_snapshot,
)
from selfplay.teamview.team_env import TeamEnv, team_layout

SHORT = dict(max_steps=30)


def tiny_model(env, preset="matd3", seed=0, **policy_overrides):
    n, local, _ = team_layout(env.config)
    return make_model(preset, env, n_agents=n, local_obs_dim=local, seed=seed, actor_hidden=(16,),
                      critic_hidden=(32,), overrides={"buffer_size": 2_000, "learning_starts": 10},
                      **policy_overrides)


@pytest.fixture(scope="module")
def trained():
    """A TD3 model trained a little (so no layer is still at its zero start), and observations to act on."""
    env = TeamEnv("red", "idle", **SHORT)
    model = tiny_model(env, seed=5)
    model.learn(80)
    rng = np.random.default_rng(0)
    obs = np.stack([env.observation_space.sample() for _ in range(32)]) * rng.uniform(0, 0.3, (32, 1))
    return model, obs.astype(np.float32)


def actions(player, obs):
    return np.asarray(player.predict(obs, deterministic=True)[0])


def write(tmp_path: Path, model, name="snap.safetensors", **kwargs) -> Path:
    path = tmp_path / name
    save_snapshot(model, path, **kwargs)
    return path


def rewrite(path: Path, out: Path, change_metadata=None, change_tensors=None) -> Path:
    """Write a modified copy of a snapshot with a *valid* content hash: what a careful forger would make."""
    metadata = dict(read_info(path).metadata)
    from safetensors.torch import load_file

    tensors = load_file(str(path))
    if change_metadata:
        change_metadata(metadata)
    if change_tensors:
        change_tensors(tensors)
    snapshots._write(out, metadata, tensors)
    return out


# ---------------------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("preset, algo", [("maddpg", DDPG), ("matd3", TD3)])
def test_round_trip_is_bit_identical(tmp_path, preset, algo):
    env = TeamEnv("blue", "idle", **SHORT)
    model = tiny_model(env, preset=preset, seed=3, share_actor_weights=preset == "maddpg")
    model.learn(80)
    obs = np.stack([env.observation_space.sample() for _ in range(16)]) * 0.1
    expected = actions(model, obs)
    params = policy_parameters(model.policy)

    path = write(tmp_path, model, preset=PRESETS[preset], team="blue", round_index=7)
    policy = load_policy(path)
    rebuilt = load_model(path, env=TeamEnv("blue", "idle", **SHORT))
    assert type(rebuilt) is algo
    for restored in (policy, rebuilt.policy):
        restored_params = policy_parameters(restored)
        assert restored_params.keys() == params.keys()
        assert all(th.equal(params[k], restored_params[k]) for k in params)
    for player in (policy, rebuilt, FrozenPolicy.load(path)):
        assert np.array_equal(actions(player, obs), expected)
    assert rebuilt.learning_rate == model.learning_rate and rebuilt.batch_size == model.batch_size
    assert rebuilt.train_freq == model.train_freq and rebuilt.gamma == model.gamma
    assert np.array_equal(rebuilt.action_noise._sigma, model.action_noise._sigma)
    # a rebuilt model trains (fresh optimizers, empty buffer): past its learning_starts, every actor tensor moves
    assert rebuilt.learning_starts == 10 and rebuilt.replay_buffer.pos == 0 and rebuilt._n_updates == 0
    untrained = {k: v.detach().clone() for k, v in rebuilt.policy.actor.state_dict().items()}
    rebuilt.learn(40)
    assert rebuilt.num_timesteps == 40 and rebuilt._n_updates > 0
    trained = rebuilt.policy.actor.state_dict()
    assert all(not th.equal(untrained[k], trained[k]) for k in untrained), "the rebuilt actor did not train"
    assert load_model(path).predict(obs, deterministic=True)[0].shape == expected.shape  # without an env too

    info = read_info(path)
    assert info.team == "blue" and info.round == 7 and info.algorithm == algo.__name__
    assert info.preset["name"] == preset and info.preset["values"]["actor_hidden"] == list(PRESETS[preset].actor_hidden)
    assert info.env_config == UAVConfig(**SHORT).to_dict()  # read off the model's env
    assert info.metadata["env"] == {"id": "uav_confrontation_v0", "revision": 2}
    assert info.scenario == "uav_confrontation_v0"
    assert info.layout == {"n_agents": 4, "local_obs_dim": 31, "state_dim": 90, "agent_action_dim": 3}


def test_actor_only_snapshot_plays_identically_and_is_small(tmp_path, trained):
    model, obs = trained
    full = write(tmp_path, model, "full.safetensors")
    actor = write(tmp_path, model, "actor.safetensors", parts=("actor",))
    assert actor.stat().st_size < full.stat().st_size / 2
    policy = load_policy(actor)
    assert np.array_equal(actions(policy, obs), actions(model, obs))
    # the target is rebuilt as a copy of the actor
    assert all(th.equal(a, b) for a, b in zip(policy.actor.state_dict().values(),
                                              policy.actor_target.state_dict().values()))
    assert read_info(actor).metadata["parts"] == ["actor"]


def test_a_snapshot_is_safetensors_with_its_description_in_the_header(tmp_path, trained):
    path = write(tmp_path, trained[0])
    size = int.from_bytes(path.read_bytes()[:8], "little")
    header = json.loads(path.read_bytes()[8:8 + size])
    described = json.loads(header["__metadata__"]["uav_selfplay"])
    assert described["format"] == "uav-selfplay-policy" and described["format_version"] == 1
    assert described["policy_kwargs"]["net_arch"] == {"pi": [16], "qf": [32]}
    assert len(header["__metadata__"]["content_sha256"]) == 64
    assert {k for k in header if k != "__metadata__"} == set(trained[0].policy.state_dict())


def test_save_refuses_other_suffixes_and_parts(tmp_path, trained):
    with pytest.raises(ValueError, match=r"must end in \.safetensors"):
        save_snapshot(trained[0], tmp_path / "snap.zip")
    with pytest.raises(ValueError, match="parts must include 'actor'"):
        save_snapshot(trained[0], tmp_path / "snap.safetensors", parts=("critic",))
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------------------------- refusals
def loaders(path: Path):
    """Every public way to load a snapshot file to play."""
    return {
        "load_policy": lambda: load_policy(path),
        "load_model": lambda: load_model(path),
        "read_info": lambda: read_info(path),
        "FrozenPolicy.load": lambda: FrozenPolicy.load(path),
        "TeamEnv": lambda: TeamEnv("blue", str(path), **SHORT),
    }


@pytest.mark.parametrize("where", ["tensor", "description", "hash"])
def test_a_tampered_file_is_refused(tmp_path, trained, where):
    path = write(tmp_path, trained[0])
    data = bytearray(path.read_bytes())
    header_end = 8 + int.from_bytes(data[:8], "little")
    if where == "tensor":
        data[-5] ^= 0x01  # one bit of the last weight
    elif where == "description":
        text = data[8:header_end].decode()
        edited = text.replace('\\"local_obs_dim\\": 31', '\\"local_obs_dim\\": 32')
        assert edited != text and len(edited) == len(text)
        data[8:header_end] = edited.encode()
    else:
        at = data.index(b'"content_sha256":"') + len(b'"content_sha256":"')
        data[at] = ord("0") if data[at] != ord("0") else ord("1")
    path.write_bytes(bytes(data))
    for name, call in loaders(path).items():
        with pytest.raises(ValueError, match="content hash mismatch"):
            call()


@pytest.mark.parametrize("cut", [0, 5, 8, 40, "header_end", "middle", -1])
def test_a_truncated_file_is_refused(tmp_path, trained, cut):
    path = write(tmp_path, trained[0])
    data = path.read_bytes()
    header_end = 8 + int.from_bytes(data[:8], "little")
    at = {"header_end": header_end, "middle": (header_end + len(data)) // 2}.get(cut, cut)
    path.write_bytes(data[:at])
    for name, call in loaders(path).items():
        with pytest.raises(ValueError, match="truncated") as caught:
            call()
        assert str(path) in str(caught.value), name


def test_files_that_are_not_snapshots_are_refused(tmp_path, trained):
    from safetensors.torch import save_file

    plain = tmp_path / "plain.safetensors"
    save_file({"actor.mu.0.weight": th.zeros(2, 2)}, str(plain))  # a safetensors file, not ours
    text = tmp_path / "notes.safetensors"
    text.write_text("x" * 100)
    for path, message in ((plain, "not a uav-selfplay policy snapshot"), (text, "truncated or not a snapshot")):
        for name, call in loaders(path).items():
            with pytest.raises(ValueError, match=message):
                call()
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "none.safetensors")


@pytest.mark.parametrize("case", ["obs_mode", "n_per_team", "revision", "env_id"])
def test_a_snapshot_that_does_not_fit_the_scenario_is_refused(tmp_path, trained, case):
    path = write(tmp_path, trained[0])
    env_config = dict(SHORT)
    if case == "obs_mode":
        env_config["obs_mode"] = "paper"
        message = r"expects observations of shape \(214,\), the env gives \(134,\)"
    elif case == "n_per_team":
        env_config["n_per_team"] = 2
        message = "expects observations of shape"
    else:
        key, value = ("revision", 1) if case == "revision" else ("id", "uav_confrontation_v1")
        path = rewrite(path, tmp_path / "other.safetensors",
                       change_metadata=lambda m: m.__setitem__("env", {**m["env"], key: value}))
        message = "trained on env .* revision .*; this env is 'uav_confrontation_v0' revision 2"
    with pytest.raises(ValueError, match=message):
        TeamEnv("blue", str(path), **env_config)
    with pytest.raises(ValueError, match=message):
        env = TeamEnv("blue", "idle", **env_config)
        env.set_opponent(FrozenPolicy.load(path))
    if case in ("revision", "env_id"):
        with pytest.raises(ValueError, match=message):
            load_model(path, env=TeamEnv("red", "idle", **env_config))


def test_another_team_layout_of_the_same_size_is_refused(tmp_path, trained):
    info = read_info(write(tmp_path, trained[0]))
    obs, act = trained[0].observation_space, trained[0].action_space
    info.check_fits(SimpleNamespace(observation_space=obs, action_space=act, n_agents=4, local_obs_dim=31))
    with pytest.raises(ValueError, match="team layout n_agents=4, local_obs_dim=31; the env's is n_agents=2"):
        info.check_fits(SimpleNamespace(observation_space=obs, action_space=act, n_agents=2, local_obs_dim=31))
    with pytest.raises(ValueError, match="scenario 'uav_confrontation_v0', this env runs 'other'"):
        info.check_fits(SimpleNamespace(observation_space=obs, action_space=act, scenario="other"))


@pytest.mark.parametrize("case", ["shape", "unknown_tensor", "no_actor", "missing_tensor", "class_name",
                                  "layout", "space", "format_version"])
def test_descriptions_that_do_not_fit_their_tensors_are_refused(tmp_path, trained, case):
    """Even with a valid hash (anyone can recompute it), a file is checked before torch sees it."""
    source = write(tmp_path, trained[0])
    change_metadata = change_tensors = None
    if case == "shape":
        change_tensors, message = (lambda t: t.__setitem__("actor.mu.0.weight", th.zeros(16, 30)),
                                   r"parameter actor.mu.0.weight is torch.float32 \(16, 30\), its policy needs")
    elif case == "unknown_tensor":
        change_tensors, message = lambda t: t.__setitem__("actor.extra", th.zeros(1)), "does not have: actor.extra"
    elif case == "no_actor":
        change_tensors = lambda t: [t.pop(k) for k in [k for k in t if k.startswith("actor.")]]  # noqa: E731
        message = "holds no actor parameters"
    elif case == "missing_tensor":
        change_tensors, message = lambda t: t.pop("actor.mu.2.bias"), "lacks actor parameters: actor.mu.2.bias"
    elif case == "class_name":
        change_metadata = lambda m: m["policy_kwargs"].__setitem__("activation_fn", "os.system")  # noqa: E731
        message = r"policy_kwargs\['activation_fn'\] = 'os.system' is not one of ReLU"
    elif case == "layout":
        change_metadata = lambda m: m["layout"].__setitem__("n_agents", 2)  # noqa: E731
        message = "its layout says n_agents=2, its policy has 4"
    elif case == "space":
        change_metadata = lambda m: m["observation_space"].__setitem__("dtype", "object")  # noqa: E731
        message = "observation space is not a valid Box description"
    else:
        change_metadata, message = lambda m: m.__setitem__("format_version", 9), "format version 9"
    path = rewrite(source, tmp_path / "forged.safetensors", change_metadata, change_tensors)
    with pytest.raises(ValueError, match=message):
        load_policy(path)
    with pytest.raises(ValueError, match=message):
        FrozenPolicy.load(path)


def test_a_preset_recorded_with_removed_fields_loads_at_their_default_and_is_refused_when_on(tmp_path, trained):
    """Snapshots written before fields left AlgoPreset hold them in their description: at the default they
    read as absent; an option that was switched on is refused by name."""
    import dataclasses

    from policies.presets import PRESETS, REMOVED_FIELDS

    model, obs = trained
    recorded = {**dataclasses.asdict(PRESETS["matd3"]), **REMOVED_FIELDS}
    old = write(tmp_path, model, "old.safetensors", preset={"name": "matd3", "values": recorded})
    assert read_info(old).preset["values"]["grad_clip_norm"] is None
    for player in (load_policy(old), load_model(old), FrozenPolicy.load(old)):
        assert np.array_equal(actions(player, obs), actions(model, obs))
    switched_on = write(tmp_path, model, "on.safetensors",
                        preset={"name": "matd3", "values": {**recorded, "critic_layer_norm": True}})
    for loader in (load_policy, load_model, FrozenPolicy.load):
        with pytest.raises(ValueError, match="critic_layer_norm=True was removed"):
            loader(switched_on)
    read_info(switched_on)  # its description can still be read


def test_snapshot_info_is_read_only(tmp_path, trained):
    info = read_info(write(tmp_path, trained[0]))
    assert isinstance(info, SnapshotInfo)
    with pytest.raises(AttributeError):
        info.path = Path("elsewhere")  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------- pickled payloads
_LEFT_OUT = ("replay_buffer", "_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer",
             "ep_success_buffer", "_episode_num", "action_noise")


def legacy_zip(model, path: Path, parts=("actor",)) -> Path:
    """An older snapshot, written exactly as save_snapshot wrote them before .safetensors (SB3 zip)."""
    from stable_baselines3.common.save_util import save_to_zip_file

    data = model.__dict__.copy()
    excluded = set(model._excluded_save_params()) | set(_LEFT_OUT)
    state_dicts, torch_variables = model._get_torch_save_params()
    for name in state_dicts + torch_variables:
        excluded.add(name.split(".")[0])
    for name in excluded:
        data.pop(name, None)
    data["snapshot_algorithm"] = "DDPG" if isinstance(model, DDPG) else "TD3"
    state = model.policy.state_dict()
    save_to_zip_file(path, data=data, params={"policy": {k: v for k, v in state.items() if k.split(".")[0] in parts}})
    return path


class _CreatesMarker:
    """Unpickling this creates the marker file: the stand-in for a stranger's code."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def payload_b64(marker: Path) -> str:
    import base64
    import pickle

    return base64.b64encode(pickle.dumps(_CreatesMarker(marker))).decode()


def poison_zip(path: Path, marker: Path) -> Path:
    """Put the payload into the zip's ``data`` entry, where SB3 keeps its cloudpickled objects."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data["policy_class"][":serialized:"] = payload_b64(marker)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return path


@pytest.fixture(scope="module")
def league_run(tmp_path_factory) -> Path:
    """A tiny league run of 2 rounds (its snapshots are .safetensors)."""
    from selfplay.league import LeagueConfig, run_league

    out = tmp_path_factory.mktemp("league") / "run"
    run_league(LeagueConfig(rounds=2, seed=2, env={"max_steps": 30}, quiet=True,
                            preset_overrides={"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10,
                                              "buffer_size": 2000}), out)
    return out


def test_the_league_writes_described_safetensors_snapshots(league_run):
    config = json.loads((league_run / "config.json").read_text())
    assert [(e.team, e.round) for e in snapshots.list(league_run)] == [("blue", 1), ("blue", 2), ("red", 1), ("red", 2)]
    for entry in snapshots.list_snapshots(league_run):
        assert entry.path == league_run / "snapshots" / entry.team / f"round_{entry.round:03d}.safetensors"
        info = read_info(entry.path)
        assert (info.team, info.round, info.metadata["parts"]) == (entry.team, entry.round, ["actor"])
        assert info.env_config == config["env_resolved"]
        assert info.preset == {"name": "maddpg", "values": config["preset_resolved"]}
    red = load_snapshot(league_run, "red")
    assert red.snapshot.round == 2 and red.snapshot.team == "red"
    assert load_snapshot(league_run, "blue", round=1).snapshot.round == 1
    obs = TeamEnv("red", "idle", **config["env_resolved"]).reset(seed=0)[0]
    # the league's default learner flies a residual over the intercept prior; the bare policy gives the residual
    training = config["training_resolved"]
    assert (training["action_prior"], training["action_prior_scale"]) == ("intercept", 0.25)
    prior = make_prior("intercept", UAVConfig.from_dict(config["env_resolved"]), 0.25)
    residual = actions(load_policy(league_run / "snapshots/red/round_002.safetensors"), obs)
    assert np.array_equal(actions(red, obs), prior.over(obs, residual))
    for bad, message in (({"team": "green"}, "no snapshots of team 'green'"), ({"team": "red", "round": 9},
                                                                                "no round 9 snapshot of red"),
                         ({"team": "red", "round": "first"}, "round must be an integer or 'latest'")):
        with pytest.raises(ValueError, match=message):
            load_snapshot(league_run, **bad)


def every_public_loader(run: Path, path: Path, tmp_path: Path):
    """Each public way a user loads a snapshot to play, pointed at ``path`` (which lies in ``run``)."""
    from selfplay.analysis import figures, replay
    from selfplay.teamview.opponents import make_opponent

    env_config = json.loads((run / "config.json").read_text())["env_resolved"]
    other = snapshots.snapshot_path(run, "blue", 1)
    team, round_index = path.parent.name, int(path.stem.split("_")[1])

    def replay_cli():
        rc = replay.main([str(path), str(other), "--out", str(tmp_path / "m.gif")])
        assert rc == 2
        return None

    return {
        "load_snapshot": lambda: load_snapshot(run, team, round_index),
        "load_policy": lambda: load_policy(path),
        "load_model": lambda: load_model(path),
        "read_info": lambda: read_info(path),
        "FrozenPolicy.load": lambda: FrozenPolicy.load(path),
        "make_opponent": lambda: make_opponent(str(path), 12),
        "TeamEnv": lambda: TeamEnv("blue", str(path), **env_config),
        "record_match": lambda: replay.record_match(path, other, env_config),
        "replay CLI": replay_cli,
        "figure 3": lambda: figures.figure3_for_run(run, tmp_path / "fig3.png"),
    }


def poisoned_run(league_run: Path, tmp_path: Path, kind: str, marker: Path) -> tuple[Path, Path]:
    """A copy of the run whose red round-2 snapshot carries a pickled payload, in one of several forms."""
    import pickle
    import shutil

    run = tmp_path / "run"
    shutil.copytree(league_run, run)
    path = snapshots.snapshot_path(run, "red", 2)
    if kind == "zip":  # an older snapshot with the payload where SB3 keeps its pickles
        model = load_model(path)
        path.unlink()
        path = poison_zip(legacy_zip(model, path.with_suffix(".zip")), marker)
    elif kind == "zip_renamed":  # the same, under the new name
        zipped = poison_zip(legacy_zip(load_model(path), tmp_path / "x.zip"), marker)
        shutil.move(zipped, path)
    elif kind == "torch_save":  # a torch file (pickled) named as a snapshot
        th.save({"actor.mu.0.weight": th.zeros(1), "payload": _CreatesMarker(marker)}, path)
    elif kind == "raw_pickle":
        path.write_bytes(pickle.dumps(_CreatesMarker(marker)))
    else:  # SB3's serialized form inside the JSON description, with a recomputed (valid) hash
        key = {"policy_class": "policy_class", "activation_fn": "activation_fn"}[kind]
        serialized = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": payload_b64(marker)}

        def plant(metadata):
            (metadata if key == "policy_class" else metadata["policy_kwargs"])[key] = serialized

        rewrite(path, path, change_metadata=plant)
    return run, path


@pytest.mark.parametrize("kind", ["zip", "zip_renamed", "torch_save", "raw_pickle", "policy_class", "activation_fn"])
def test_a_pickled_payload_never_runs_through_any_public_loader(league_run, tmp_path, kind, capsys):
    marker = tmp_path / "payload_ran"
    run, path = poisoned_run(league_run, tmp_path, kind, marker)
    for name, call in every_public_loader(run, path, tmp_path).items():
        if name == "replay CLI":
            call()
            err = capsys.readouterr().err.strip()
            assert err.startswith("error: red snapshot") and "\n" not in err, err
        elif name == "read_info" and kind in ("policy_class", "activation_fn"):
            info = call()  # the header is only JSON: the planted entry is a plain string there
            assert info.metadata["policy_kwargs" if kind == "activation_fn" else "policy_class"]
        else:
            with pytest.raises((ValueError, FileNotFoundError)):
                call()
                pytest.fail(f"{name} accepted a {kind} snapshot")
        assert not marker.exists(), f"{name} ran the payload of a {kind} snapshot"
    assert snapshots.main(["export", str(path)]) == 2  # export without --trust refuses before reading
    assert not marker.exists()
    if kind.startswith("zip"):
        # the payload is live: what SB3 does when told to trust the file runs it
        with pytest.raises(ValueError):
            load_policy(path, trust=True)
        assert marker.exists()


def test_older_zip_snapshots_are_refused_with_a_pointer_to_export(tmp_path, trained, capsys):
    from selfplay.analysis import replay

    path = legacy_zip(trained[0], tmp_path / "round_001.zip")
    for call in (lambda: load_policy(path), lambda: TeamEnv("red", str(path), **SHORT)):
        with pytest.raises(ValueError, match=r"unpickles .* selfplay.teamview.snapshots export PATH --trust"):
            call()
    assert replay.main([str(path), str(path), "--out", str(tmp_path / "m.gif")]) == 2
    assert "export PATH --trust" in capsys.readouterr().err
    # trusted, it loads as before (the league's old per-round snapshots, actor only)
    model, obs = trained
    assert np.array_equal(actions(load_policy(path, trust=True), obs), actions(model, obs))
    assert np.array_equal(actions(FrozenPolicy.load(path, trust=True), obs), actions(model, obs))
    assert np.array_equal(actions(load_model(path, trust=True), obs), actions(model, obs))


# ---------------------------------------------------------------------------------------------- export
def test_export_then_load_gives_bit_identical_actions(tmp_path, trained):
    model, obs = trained
    expected = actions(model, obs)
    for parts in (("actor",), snapshots.SNAPSHOT_PARTS):
        folder = tmp_path / "_".join(parts)
        folder.mkdir()
        old = legacy_zip(model, folder / "round_004.zip", parts=parts)
        assert snapshots.main(["export", str(old), "--trust"]) == 0
        new = old.with_suffix(".safetensors")
        assert old.is_file()  # the zip is kept
        for player in (load_policy(new), FrozenPolicy.load(new), load_model(new)):
            assert np.array_equal(actions(player, obs), expected)
        exported, original = policy_parameters(load_policy(new)), policy_parameters(load_policy(old, trust=True))
        kept = [k for k in original if k.split(".")[0] in parts]  # a critic left out is freshly drawn on each load
        assert exported.keys() == original.keys() and all(th.equal(exported[k], original[k]) for k in kept)
        info = read_info(new)
        assert info.metadata["parts"] == list(parts) and info.round == 4 and info.algorithm == "TD3"
        assert info.env_config is None and info.preset is None  # not in a run directory: nothing to read them from
        rebuilt = load_model(new)
        assert rebuilt.batch_size == model.batch_size and rebuilt.learning_starts == model.learning_starts
        assert rebuilt.action_noise is None  # older snapshots left the noise out


def test_export_a_run_directory(league_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(league_run, run)
    expected = {}
    for entry in snapshots.list(run):  # make it an older run: .zip snapshots only
        model = load_model(entry.path)
        expected[entry.team, entry.round] = {k: v for k, v in policy_parameters(model.policy).items()
                                             if k.startswith("actor.")}
        legacy_zip(model, entry.path.with_suffix(".zip"))
        entry.path.unlink()
    with pytest.raises(ValueError, match="holds only older .zip snapshots.*export .* --trust"):
        snapshots.list(run)
    with pytest.raises(ValueError, match="holds only older .zip snapshots"):
        load_snapshot(run, "red", 1)
    from selfplay.analysis.figures import final_snapshots

    with pytest.raises(FileNotFoundError, match="older .zip snapshot.*export"):
        final_snapshots(run)

    assert snapshots.main(["export", str(run), "--trust"]) == 0
    assert capsys.readouterr().out.count("wrote ") == 4
    config = json.loads((run / "config.json").read_text())
    for entry in snapshots.list(run):
        restored = policy_parameters(load_policy(entry.path))
        assert all(th.equal(restored[k], v) for k, v in expected[entry.team, entry.round].items())
        info = read_info(entry.path)
        assert info.env_config == config["env_resolved"] and info.preset["values"] == config["preset_resolved"]
        assert (info.team, info.round) == (entry.team, entry.round)
    assert load_snapshot(run, "red").snapshot.round == 2
    final_snapshots(run)
    # again: nothing is overwritten
    assert snapshots.main(["export", str(run), "--trust"]) == 0
    assert capsys.readouterr().out.count("kept ") == 4


@pytest.mark.parametrize("case", ["no_trust", "missing", "not_zip", "no_zips", "exists", "not_a_policy"])
def test_export_refusals_exit_2_with_one_line(tmp_path, trained, capsys, case):
    zipped = legacy_zip(trained[0], tmp_path / "round_001.zip")
    argv = ["export", str(zipped), "--trust"]
    if case == "no_trust":
        argv = ["export", str(zipped)]
    elif case == "missing":
        argv[1] = str(tmp_path / "none.zip")
    elif case == "not_zip":
        save_snapshot(trained[0], tmp_path / "new.safetensors")
        argv[1] = str(tmp_path / "new.safetensors")
    elif case == "no_zips":
        (tmp_path / "empty" / "snapshots").mkdir(parents=True)
        argv[1] = str(tmp_path / "empty")
    elif case == "exists":
        zipped.with_suffix(".safetensors").write_bytes(b"mine")
    else:
        import zipfile

        with zipfile.ZipFile(zipped, "w") as archive:
            archive.writestr("data", "{}")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert snapshots.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err, err
    assert {"no_trust": "unpickles", "missing": "does not exist", "not_zip": "is not an SB3 .zip",
            "no_zips": "holds no snapshots", "exists": "already exists; it is kept",
            "not_a_policy": "not a policy snapshot"}[case] in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    if case == "exists":
        assert zipped.with_suffix(".safetensors").read_bytes() == b"mine"


@pytest.mark.slow
def test_the_short_module_name_and_its_command_line(tmp_path, trained):
    import subprocess
    import sys

    import selfplay.snapshots as short

    assert short.load is load_snapshot and short.list is snapshots.list_snapshots
    zipped = legacy_zip(trained[0], tmp_path / "round_001.zip")
    root = Path(__file__).resolve().parents[1]
    refused = subprocess.run([sys.executable, "-m", "selfplay.snapshots", "export", str(zipped)], cwd=root,
                             capture_output=True, text=True)
    assert refused.returncode == 2 and "--trust" in refused.stderr and not zipped.with_suffix(".safetensors").exists()
    done = subprocess.run([sys.executable, "-m", "selfplay.snapshots", "export", str(zipped), "--trust"], cwd=root,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert np.array_equal(actions(load_policy(zipped.with_suffix(".safetensors")), trained[1]),
                          actions(trained[0], trained[1]))
