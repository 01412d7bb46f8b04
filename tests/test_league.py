"""The league: mode rules, frozen winners, resume after a kill, determinism, summary, bad input."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from envs.observations import EXTENDED_STEPS_LEFT
from selfplay.league import DivergenceError, League, LeagueConfig, LeagueError, main, run_league
from selfplay.league.metrics import read_rounds, summarize
from selfplay.teamview.opponents import FrozenPolicy
from selfplay.league.checkpoint import load_replay_buffer, save_replay_buffer
from selfplay.teamview.snapshots import load_policy, read_info
from selfplay.teamview.team_env import TeamEnv

REPO = Path(__file__).resolve().parents[1]
TINY_ENV = {"max_steps": 40}
TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}
CLI_TINY = ["--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[32]",
            "--preset", "learning_starts=10", "--preset", "buffer_size=5000"]


def tiny(mode="semi-static", rounds=4, **kw):
    return LeagueConfig(mode=mode, rounds=rounds, seed=kw.pop("seed", 3), env=dict(TINY_ENV),
                        preset_overrides=dict(TINY_PRESET), quiet=True, **kw)


def rows_of(out: Path):
    with open(out / "rounds.csv") as handle:
        return list(csv.DictReader(handle))


def without_times(rows):
    return [{k: v for k, v in r.items() if k not in ("train_seconds", "eval_seconds")} for r in rows]


def actor_state(path: Path):
    return load_policy(path).actor.state_dict()


@pytest.mark.slow
def test_semi_static_trains_only_the_last_loser_and_freezes_the_winner(tmp_path):
    rows = run_league(tiny(rounds=5, eval_noise=0.3), tmp_path)
    assert rows[0]["trained"] == "red+blue"
    for previous, row in zip(rows, rows[1:]):
        expected = {"red": "blue", "blue": "red", "tie": "red+blue"}[previous["winner"]]
        assert row["trained"] == expected
    # a team that did not train keeps bit-identical weights from one round's snapshot to the next
    frozen_checked = 0
    for r in range(2, len(rows) + 1):
        trained = rows[r - 1]["trained"].split("+")
        for team in ("red", "blue"):
            before = actor_state(tmp_path / "snapshots" / team / f"round_{r - 1:03d}.safetensors")
            after = actor_state(tmp_path / "snapshots" / team / f"round_{r:03d}.safetensors")
            same = all(th.equal(before[k], after[k]) for k in before)
            assert same == (team not in trained), f"round {r}, {team}: trained={trained}"
            frozen_checked += team not in trained
    assert frozen_checked >= 3


@pytest.mark.slow
def test_simultaneous_trains_both_every_round(tmp_path):
    rows = run_league(tiny(mode="simultaneous", rounds=3), tmp_path)
    assert [r["trained"] for r in rows] == ["red+blue"] * 3
    for r in (2, 3):
        for team in ("red", "blue"):
            before = actor_state(tmp_path / "snapshots" / team / f"round_{r - 1:03d}.safetensors")
            after = actor_state(tmp_path / "snapshots" / team / f"round_{r:03d}.safetensors")
            assert not all(th.equal(before[k], after[k]) for k in before)


def test_every_trainer_meets_the_other_team_as_it_stood_at_the_round_start(tmp_path, monkeypatch):
    """In a round where both teams train, the second trainer's opponent is the first one's policy of the round's
    start (its snapshot of the round before), not the weights it has just trained."""
    met: list[tuple[str, dict]] = []
    real_set_opponent = TeamEnv.set_opponent

    def spy(self, opponent):
        if isinstance(opponent, FrozenPolicy):  # the training envs; evaluation wraps its players in NoisyTeam
            met.append((self.team, opponent.state_dict()))
        real_set_opponent(self, opponent)

    monkeypatch.setattr(TeamEnv, "set_opponent", spy)
    run_league(tiny(mode="simultaneous", rounds=2), tmp_path)
    round_2 = dict(met[-2:])
    assert sorted(round_2) == ["blue", "red"]
    for trainer, other in (("red", "blue"), ("blue", "red")):
        at_start = actor_state(tmp_path / "snapshots" / other / "round_001.safetensors")
        trained = actor_state(tmp_path / "snapshots" / other / "round_002.safetensors")
        opponent = round_2[trainer]
        assert all(th.equal(opponent[k], at_start[k]) for k in at_start), f"{trainer} met a changed {other}"
        assert not all(th.equal(opponent[k], trained[k]) for k in trained)


def _check_code_version(recorded):
    """config.json names the checkout's commit (as git reports it here), or None outside a git checkout."""
    head = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
                          capture_output=True, text=True)
    if head.returncode:
        assert recorded is None
    else:
        assert recorded["commit"] == head.stdout.strip() and len(recorded["commit"]) == 40
        assert isinstance(recorded["dirty"], bool)


def test_run_directory_contents_and_summary_match_rounds_csv(tmp_path):
    rows = run_league(tiny(rounds=4), tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["mode"] == "semi-static" and config["eval_noise_used"] == pytest.approx(0.1)
    assert "torch" in config["package_versions"] and config["env_resolved"]["max_steps"] == 40
    # the CPU the run computed on (its last bits depend on it)
    assert config["machine"]["machine"] and config["machine"]["simd"] == th.backends.cpu.get_cpu_capability()
    _check_code_version(config["code_version"])
    assert len(rows_of(tmp_path)) == 4
    for team in ("red", "blue"):
        assert sorted(p.name for p in (tmp_path / "snapshots" / team).iterdir()) == \
            [f"round_{r:03d}.safetensors" for r in range(1, 5)]
    latest = (tmp_path / "checkpoint" / "LATEST").read_text().strip()
    assert latest == "round_004" and [p.name for p in (tmp_path / "checkpoint").glob("round_*")] == [latest]
    assert any((tmp_path / "tensorboard").rglob("events.out.tfevents.*"))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == json.loads(json.dumps(summarize(read_rounds(tmp_path / "rounds.csv"))))
    recomputed = read_rounds(tmp_path / "rounds.csv")
    assert summary["all"]["r_wins"] == sum(r["winner"] == "red" for r in recomputed)
    diffs = [abs(r["red_reward"] - r["blue_reward"]) for r in recomputed]
    assert summary["all"]["avg_reward_diff"] == pytest.approx(np.mean(diffs))
    for row in rows:
        assert row["env_steps"] > 0 and row["gradient_steps"] > 0


@pytest.mark.slow
def test_same_seed_same_rounds_and_different_seed_differs(tmp_path):
    run_league(tiny(rounds=3), tmp_path / "a")
    run_league(tiny(rounds=3), tmp_path / "b")
    run_league(tiny(rounds=3, seed=4), tmp_path / "c")
    a, b, c = (without_times(rows_of(tmp_path / x)) for x in "abc")
    assert a == b
    assert a != c


HOLD_AT_COMMIT = """
import signal
import sys
from pathlib import Path

from selfplay.league import checkpoint
from selfplay.league.cli import main

marker, hold = Path(sys.argv[1]), int(sys.argv[2])
real_atomic_write = checkpoint.atomic_write


def atomic_write(path, write):
    path = Path(path)
    if (path.name == "LATEST" and (path.parent / f"round_{hold:03d}").is_dir() and path.is_file()
            and path.read_text().strip() == f"round_{hold - 1:03d}"):
        marker.write_text("held")  # round `hold` is on disk in full (snapshots, models, buffers, state) ...
        while True:  # ... and LATEST never moves to it: the run is killed here
            signal.pause()
    return real_atomic_write(path, write)


checkpoint.atomic_write = atomic_write
sys.exit(main(sys.argv[3:]))
"""
"""A league command line (``selfplay.league.cli.main`` with the rest of argv) that stops at one point of its run: the
moment it would commit round ``argv[2]`` (move ``checkpoint/LATEST`` to it), after writing that round's every other
file. It writes the marker file ``argv[1]`` and waits there to be killed: the kill lands at the same place however
slow the machine."""


@pytest.mark.slow
def test_resume_after_sigkill_equals_an_uninterrupted_run(tmp_path, monkeypatch):
    # one torch thread in this process and in the child: the same arithmetic whatever else runs on the machine
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        _resume_after_sigkill(tmp_path, monkeypatch)
    finally:
        th.set_num_threads(threads)


def _resume_after_sigkill(tmp_path, monkeypatch):
    killed, marker, errors = tmp_path / "killed", tmp_path / "held", tmp_path / "child_stderr.txt"
    argv = ["--rounds", "5", "--seed", "3", "--out", str(killed), *CLI_TINY]
    child_env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with open(errors, "w") as stderr:
        process = subprocess.Popen([sys.executable, "-c", HOLD_AT_COMMIT, str(marker), "3", *argv], cwd=REPO,
                                   env=child_env, stdout=subprocess.DEVNULL, stderr=stderr)
    try:
        reference = tmp_path / "reference"
        run_league(tiny(rounds=5), reference)  # meanwhile
        bound = time.monotonic() + 300  # a safety net only: the child cannot pass the point it is held at
        while not marker.exists():
            assert process.poll() is None, f"the run ended before round 3's commit:\n{errors.read_text()}"
            assert time.monotonic() < bound, "the run did not reach round 3's commit in 300 s"
            time.sleep(0.05)
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == -signal.SIGKILL
    # killed between round 3's files and their commit: round 2 is the last completed round
    checkpoint = killed / "checkpoint"
    assert (checkpoint / "LATEST").read_text().strip() == "round_002"
    assert (checkpoint / "round_003" / "state.json").is_file()
    assert (killed / "snapshots" / "red" / "round_003.safetensors").is_file()
    assert [r["round"] for r in rows_of(killed)] == ["1", "2"]

    played = []
    real_play_round = League.play_round

    def spy(self, round_index):
        played.append(round_index)
        return real_play_round(self, round_index)

    monkeypatch.setattr(League, "play_round", spy)
    assert main([*argv, "--resume"]) == 0
    assert played == [3, 4, 5]  # resumed from round 2's checkpoint, not replayed from the start
    assert without_times(rows_of(killed)) == without_times(rows_of(reference))
    for team in ("red", "blue"):
        ref_actor = actor_state(reference / "snapshots" / team / "round_005.safetensors")
        resumed_actor = actor_state(killed / "snapshots" / team / "round_005.safetensors")
        assert all(th.equal(ref_actor[k], resumed_actor[k]) for k in ref_actor), team


@pytest.mark.slow
def test_divergence_stops_with_a_clear_message_and_keeps_the_last_round(tmp_path, monkeypatch):
    real_train = League.train_team

    def poisoned(self, team, round_index, opponent):
        model = self.models[team]
        if round_index == 3:  # the first gradient update of round 3 blows the actor up
            real_update = model.train

            def update(*args, **kwargs):
                real_update(*args, **kwargs)
                with th.no_grad():
                    next(model.policy.actor.parameters()).fill_(float("inf"))

            model.train = update
        try:
            return real_train(self, team, round_index, opponent)
        finally:
            model.__dict__.pop("train", None)

    monkeypatch.setattr(League, "train_team", poisoned)
    with pytest.raises(DivergenceError, match=r"(red|blue) team.*round 3"):
        run_league(tiny(rounds=5), tmp_path)
    assert len(rows_of(tmp_path)) == 2
    assert (tmp_path / "checkpoint" / "LATEST").read_text().strip() == "round_002"
    assert not (tmp_path / "snapshots" / "red" / "round_003.safetensors").exists()
    monkeypatch.setattr(League, "train_team", real_train)
    rows = run_league(tiny(rounds=3), tmp_path, resume=True)
    assert len(rows) == 3


@pytest.mark.parametrize("args, message", [
    (["--mode", "lazy"], "unknown mode"),
    (["--algo", "ppo"], "unknown algo"),
    (["--rounds", "0"], "rounds"),
    (["--env", "wind=3"], "wind"),
    (["--env", "p_hit=2"], "p_hit"),
    (["--preset", "depth=3"], "depth"),
    (["--eval-noise", "-1"], "eval-noise"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert main(["--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_out_with_another_experiment_or_a_changed_resume_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--rounds", "1", "--out", str(out), *CLI_TINY]) == 0
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert main(["--rounds", "1", "--out", str(out), "--seed", "9", *CLI_TINY]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["--rounds", "2", "--out", str(out), "--seed", "9", "--resume", *CLI_TINY]) == 2
    assert "seed" in capsys.readouterr().err
    assert main(["--rounds", "2", "--out", str(tmp_path / "empty"), "--resume", *CLI_TINY]) == 2
    assert "no run to resume" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    # resuming with more rounds extends the run
    assert main(["--rounds", "2", "--out", str(out), "--resume", *CLI_TINY]) == 0
    assert len(rows_of(out)) == 2


def test_a_run_recorded_with_removed_preset_fields_resumes_at_their_default_and_is_refused_when_on(tmp_path,
                                                                                                      capsys):
    from policies.presets import REMOVED_FIELDS

    out = tmp_path / "run"
    assert main(["--rounds", "1", "--out", str(out), *CLI_TINY]) == 0
    config = json.loads((out / "config.json").read_text())
    config["preset_resolved"].update(REMOVED_FIELDS)  # what a run written before their removal recorded
    (out / "config.json").write_text(json.dumps(config))
    assert main(["--rounds", "2", "--out", str(out), "--resume", *CLI_TINY]) == 0
    assert len(rows_of(out)) == 2
    config["preset_resolved"]["adam_fused"] = True
    (out / "config.json").write_text(json.dumps(config))
    assert main(["--rounds", "3", "--out", str(out), "--resume", *CLI_TINY]) == 2
    assert "adam_fused=True was removed" in capsys.readouterr().err


def test_help_documents_every_flag(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--mode", "--algo", "--seed", "--obstacle-speed", "--episodes-per-round", "--eval-episodes",
                 "--eval-noise", "--out", "--resume", "--env", "--device", "--rate-every", "--rounds", "--preset", "--training"):
        assert flag in text


def test_truncated_training_episodes_are_stored_as_timeouts_and_bootstrap(tmp_path):
    """At max_steps = 40 the training episode truncates (no drone finishes in 40 steps). Its last transition is
    stored with its own next observation and as a timeout, so the TD target bootstraps: the done SB3 samples for
    it is 0. A checkpoint of the buffer round-trips next observations and timeouts exactly."""
    league = League(tiny(rounds=1), tmp_path)
    league.train_team("red", 1, FrozenPolicy.from_model(league.models["blue"]))
    buffer = league.models["red"].replay_buffer
    last = buffer.pos - 1
    assert buffer.pos == TINY_ENV["max_steps"]
    assert buffer.handle_timeout_termination and not buffer.optimize_memory_usage
    assert buffer.dones[last, 0] == 1.0 and buffer.timeouts[last, 0] == 1.0
    assert not buffer.dones[:last].any() and not buffer.timeouts[:last].any()
    sample = buffer._get_samples(np.array([last, 0]))
    assert sample.dones.flatten().tolist() == [0.0, 0.0]
    # the next observation is the episode's own last one (steps left 0), not the next episode's reset (1)
    assert buffer.observations[0, 0, EXTENDED_STEPS_LEFT] == 1.0
    assert buffer.next_observations[last, 0, EXTENDED_STEPS_LEFT] == 0.0
    np.testing.assert_array_equal(buffer.next_observations[:last], buffer.observations[1:last + 1])

    path = tmp_path / "buffer.npz"
    save_replay_buffer(buffer, path)
    fresh = League(tiny(rounds=1), tmp_path / "fresh").models["red"].replay_buffer
    load_replay_buffer(fresh, path)
    assert (fresh.pos, fresh.full) == (buffer.pos, buffer.full)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(buffer, name), err_msg=name)


@pytest.mark.parametrize("transitions", [5, 11])  # partly filled, and wrapped round (7 rows)
def test_replay_buffer_checkpoint_round_trips_exactly(tmp_path, transitions):
    """Episodes of 3 steps, the last one cut (a timeout): every array, next observations included, comes back."""
    obs_space, act_space = spaces.Box(-9, 9, (2,), np.float32), spaces.Box(-1, 1, (1,), np.float32)

    def make():
        return ReplayBuffer(7, obs_space, act_space, device="cpu", handle_timeout_termination=True)

    buffer = make()
    obs = np.zeros((1, 2), np.float32)
    for step in range(transitions):
        end = step % 3 == 2
        next_obs = obs + 1.0
        buffer.add(obs, next_obs, np.full((1, 1), step, np.float32), np.array([float(step)]), np.array([end]),
                   [{"TimeLimit.truncated": end and step == 5}])
        obs = np.full((1, 2), 100.0 * step, np.float32) if end else next_obs  # the next episode's reset
    assert buffer.full == (transitions > 7) and buffer.timeouts.any() == (transitions > 5)
    save_replay_buffer(buffer, tmp_path / "b.npz")
    with np.load(tmp_path / "b.npz") as data:  # only the rows whose next observation is not the following row's
        assert 0 < len(data["next_observation_rows"]) < min(transitions, 7)
    restored = make()
    load_replay_buffer(restored, tmp_path / "b.npz")
    assert (restored.pos, restored.full) == (buffer.pos, buffer.full)
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name), err_msg=name)
    compact = ReplayBuffer(7, obs_space, act_space, device="cpu", optimize_memory_usage=True,
                           handle_timeout_termination=False)
    with pytest.raises(ValueError, match="next observations"):
        load_replay_buffer(compact, tmp_path / "b.npz")

