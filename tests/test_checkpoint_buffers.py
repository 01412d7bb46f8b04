"""The league's incremental replay-buffer checkpoint: each round writes only the rows collected since the last
one, the files rebuild the buffers exactly, resume from them (and from the older one-file layout) replays the
run, and a damaged file list is refused with a clear error."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from selfplay.league import League, LeagueConfig, LeagueError, run_league
from selfplay.league.checkpoint import BUFFER_FOLDER
from selfplay.league.checkpoint import load_replay_buffer, save_replay_buffer

BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def tiny(rounds: int, mode: str = "semi-static") -> LeagueConfig:
    return LeagueConfig(mode=mode, rounds=rounds, seed=3, env={"max_steps": 40}, quiet=True,
                        preset_overrides={"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10,
                                          "buffer_size": 5000})


def rounds_without_times(rows):
    return [{k: v for k, v in row.items() if k not in ("train_seconds", "eval_seconds")} for row in rows]


def make_buffer(size: int = 7) -> ReplayBuffer:
    return ReplayBuffer(size, spaces.Box(-9, 9, (2,), np.float32), spaces.Box(-1, 1, (1,), np.float32),
                        device="cpu", handle_timeout_termination=True)


def add_steps(buffer: ReplayBuffer, first: int, count: int) -> None:
    """Episodes of 3 steps; the observation after an episode's end is a reset, not the next step's."""
    for step in range(first, first + count):
        obs = np.full((1, 2), float(step), np.float32)
        end = step % 3 == 2
        buffer.add(obs, obs + (50.0 if end else 1.0), np.full((1, 1), step / 10, np.float32),
                   np.array([float(step)]), np.array([end]), [{"TimeLimit.truncated": end and step == 5}])


def assert_same_buffer(restored: ReplayBuffer, buffer: ReplayBuffer) -> None:
    assert (restored.pos, restored.full) == (buffer.pos, buffer.full)
    for name in BUFFER_ARRAYS:
        np.testing.assert_array_equal(getattr(restored, name), getattr(buffer, name), err_msg=name)


def test_chunks_written_in_turn_rebuild_the_buffer_exactly(tmp_path):
    buffer = make_buffer(size=20)
    files, start = [], 0
    for part, count in enumerate((4, 5, 3)):
        add_steps(buffer, start, count)
        files.append(tmp_path / f"part{part}.npz")
        end = save_replay_buffer(buffer, files[-1], start=start)
        assert end == start + count == buffer.pos
        with np.load(files[-1]) as data:  # only the new rows
            assert data["actions"].shape[0] == count and int(data["start"]) == start
        start = end
    restored = make_buffer(size=20)
    assert [load_replay_buffer(restored, path) for path in files] == [(0, 4), (4, 9), (9, 12)]
    assert_same_buffer(restored, buffer)


def test_a_chunk_of_a_wrapped_buffer_or_past_its_rows_is_refused(tmp_path):
    buffer = make_buffer(size=7)
    add_steps(buffer, 0, 5)
    with pytest.raises(ValueError, match="from row 6: the buffer holds 5 rows"):
        save_replay_buffer(buffer, tmp_path / "x.npz", start=6)
    add_steps(buffer, 5, 4)  # wraps round
    with pytest.raises(ValueError, match="wrapped round"):
        save_replay_buffer(buffer, tmp_path / "x.npz", start=2)
    assert not (tmp_path / "x.npz").exists()
    save_replay_buffer(buffer, tmp_path / "whole.npz")
    restored = make_buffer(size=7)
    assert load_replay_buffer(restored, tmp_path / "whole.npz") == (0, 7)
    assert_same_buffer(restored, buffer)


def test_each_checkpoint_adds_only_the_rows_collected_since_the_last(tmp_path):
    league_rows = run_league(tiny(rounds=4), tmp_path)
    state = json.loads((tmp_path / "checkpoint" / "round_004" / "state.json").read_text())
    on_disk = sorted(p.name for p in (tmp_path / "checkpoint" / BUFFER_FOLDER).iterdir())
    assert on_disk == sorted(entry["file"] for files in state["buffers"].values() for entry in files)
    fresh = League(tiny(rounds=4), tmp_path / "fresh")
    for team, files in state["buffers"].items():
        assert files[0]["start"] == 0
        assert all(a["end"] == b["start"] for a, b in zip(files, files[1:]))
        # a file per round the team collected in: round 1 (both train) and each round it lost
        trained = [row["round"] for row in league_rows if team in row["trained"].split("+")]
        assert [entry["file"] for entry in files] == [f"{team}_round_{r:03d}.npz" for r in trained]
        buffer = fresh.models[team].replay_buffer
        for entry in files:
            load_replay_buffer(buffer, tmp_path / "checkpoint" / BUFFER_FOLDER / entry["file"])
        assert buffer.pos == files[-1]["end"]


@pytest.mark.slow
def test_resume_from_incremental_buffers_replays_the_run(tmp_path):
    reference = run_league(tiny(rounds=5), tmp_path / "reference")
    run_league(tiny(rounds=3), tmp_path / "resumed")
    resumed = run_league(tiny(rounds=5), tmp_path / "resumed", resume=True)
    assert rounds_without_times(resumed) == rounds_without_times(reference)
    for team in ("red", "blue"):
        left = League(tiny(rounds=5), tmp_path / "reference")
        left.restore()
        right = League(tiny(rounds=5), tmp_path / "resumed")
        right.restore()
        assert_same_buffer(right.models[team].replay_buffer, left.models[team].replay_buffer)


def test_a_buffer_file_that_does_not_continue_the_rows_is_refused_on_resume(tmp_path):
    run_league(tiny(rounds=3), tmp_path)
    path = tmp_path / "checkpoint" / "round_003" / "state.json"
    state = json.loads(path.read_text())
    files = max(state["buffers"].values(), key=len)
    assert len(files) >= 2
    files[1]["end"] += 1  # the file list no longer matches the rows the file holds
    path.write_text(json.dumps(state))
    with pytest.raises(LeagueError, match=f"{files[1]['file']}.*holds rows"):
        League(tiny(rounds=4), tmp_path).restore()
