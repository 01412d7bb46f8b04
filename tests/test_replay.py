"""Replays: record_match reproduces the league's evaluation, the CLI writes an animated GIF, bad input exits 2."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from selfplay.analysis import replay
from selfplay.league import LeagueConfig, derive_seed, run_league
from selfplay.league.config import PURPOSE as _PURPOSE
from selfplay.league.metrics import read_rounds
from selfplay.analysis.replay import ReplayError, episode_seed, record_match

TINY_ENV = {"max_steps": 40}
TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}
RUN_SEED = 7


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A tiny simultaneous run of 2 rounds, judged deterministically (eval noise 0)."""
    out = tmp_path_factory.mktemp("replay") / "run"
    config = LeagueConfig(mode="simultaneous", rounds=2, seed=RUN_SEED, env=dict(TINY_ENV),
                          preset_overrides=dict(TINY_PRESET), eval_noise=0.0, quiet=True)
    run_league(config, out)
    return out


def snap(run: Path, team: str, r: int) -> Path:
    return run / "snapshots" / team / f"round_{r:03d}.safetensors"


def env_of(run: Path) -> dict:
    return json.loads((run / "config.json").read_text())["env_resolved"]


def test_play_match_reproduces_the_league_evaluation(run):
    """Round r's snapshots, replayed with the evaluation's seed and noise 0, give rounds.csv's rewards."""
    rows = read_rounds(run / "rounds.csv")
    for row in rows:
        r = row["round"]
        seed = derive_seed(RUN_SEED, _PURPOSE["eval"], r, 0)
        result = record_match(snap(run, "red", r), snap(run, "blue", r), env_of(run), seed=seed)
        assert result["rewards"]["red"] == pytest.approx(row["red_reward"], abs=1e-9)
        assert result["rewards"]["blue"] == pytest.approx(row["blue_reward"], abs=1e-9)
        assert result["winner"] == row["winner"]
        for key in ("red_kills", "blue_kills", "red_arrivals", "blue_arrivals"):
            assert result[key] == row[key]


def test_play_match_is_deterministic_and_records(run):
    kwargs = dict(env_config=env_of(run), seed=123)
    a = record_match(snap(run, "red", 2), snap(run, "blue", 1), **kwargs, render_every=20)
    b = record_match(snap(run, "red", 2), snap(run, "blue", 1), **kwargs, record=False)
    assert a["rewards"] == b["rewards"] and a["winner"] == b["winner"] and a["steps"] == b["steps"]
    expected_winner = ("tie" if a["rewards"]["red"] == a["rewards"]["blue"]
                       else max(a["rewards"], key=a["rewards"].get))
    assert a["winner"] == expected_winner
    assert len(a["trails"]) == a["steps"] + 1 and a["trails"][0].shape == (8, 3)
    assert b["trails"] is None and "frames" not in b
    steps = a["steps"]
    assert len(a["frames"]) == a["n_frames"] == 1 + steps // 20 + (1 if steps % 20 else 0)
    assert a["frames"][0].dtype == np.uint8 and a["frames"][0].ndim == 3 and a["frames"][0].shape[2] == 3
    assert not np.array_equal(a["frames"][0], a["frames"][-1])
    # noise: reproducible for a seed
    n1 = record_match(snap(run, "red", 2), snap(run, "blue", 2), **kwargs, noise=0.3)
    n2 = record_match(snap(run, "red", 2), snap(run, "blue", 2), **kwargs, noise=0.3)
    assert n1["rewards"] == n2["rewards"]


@pytest.mark.slow
def test_cli_writes_an_animated_gif(run, tmp_path, capsys):
    out = tmp_path / "sub" / "match.gif"
    rc = replay.main([str(snap(run, "red", 2)), str(snap(run, "blue", 1)), "--out", str(out), "--every", "10",
                      "--fps", "4"])
    assert rc == 0
    printed = capsys.readouterr().out
    # without --run-dir the scenario and the default seed come from the snapshot's own run
    assert f"seed {episode_seed(RUN_SEED)}" in printed
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.info["loop"] == 0
        assert 1 < gif.n_frames <= 1 + math.ceil(40 / 10)  # steps 0, 10, ..., 40 (fewer if it ended early)
        first = np.asarray(gif.convert("RGB"))
        durations = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations.append(gif.info["duration"])
        last = np.asarray(gif.convert("RGB"))
    assert durations == [250] * (len(durations) - 1) + [replay.GIF_FINAL_HOLD_MS]  # 4 fps, the end held
    assert first.shape == last.shape and first.shape[2] == 3
    assert not np.array_equal(first, last)
    assert list(out.parent.iterdir()) == [out]  # no temporary file left


def test_cli_with_run_dir_env_and_noise(run, tmp_path):
    out = tmp_path / "m.gif"
    rc = replay.main([str(snap(run, "red", 1)), str(snap(run, "blue", 2)), "--out", str(out), "--run-dir",
                      str(run), "--env", "max_steps=12", "--seed", "5", "--noise", "0.2", "--every", "6"])
    assert rc == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 3  # steps 0, 6, 12


@pytest.mark.parametrize("case", ["missing", "extension", "scenario", "run_dir", "every", "mp4"])
def test_bad_input_exits_2_and_writes_nothing(run, tmp_path, capsys, monkeypatch, case):
    red, blue = str(snap(run, "red", 2)), str(snap(run, "blue", 2))
    out = tmp_path / "out" / "x.gif"
    extra: list[str] = []
    if case == "missing":
        blue = str(tmp_path / "nope.safetensors")
    elif case == "extension":
        out = out.with_suffix(".avi")
    elif case == "scenario":
        extra = ["--env", "obs_mode=paper"]  # the snapshots expect the extended observation
    elif case == "run_dir":
        extra = ["--run-dir", str(tmp_path)]
    elif case == "every":
        extra = ["--every", "0"]
    elif case == "mp4":
        monkeypatch.setattr(replay, "find_ffmpeg", lambda: None)
        out = out.with_suffix(".mp4")
    rc = replay.main([red, blue, "--out", str(out), *extra])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err
    assert not out.parent.exists()


def test_play_match_rejects_bad_snapshots(run, tmp_path):
    with pytest.raises(ReplayError, match="does not exist"):
        record_match(tmp_path / "none.safetensors", snap(run, "blue", 1), env_of(run))
    with pytest.raises(ReplayError, match="observations of shape"):
        record_match(snap(run, "red", 1), snap(run, "blue", 1), {**env_of(run), "obs_mode": "paper"})


@pytest.mark.slow
def test_cli_writes_an_h264_mp4(run, tmp_path, capsys):
    # imageio-ffmpeg (a dependency) brings ffmpeg, so this runs everywhere the suite runs
    assert replay.find_ffmpeg() is not None
    out = tmp_path / "m.mp4"
    assert replay.main([str(snap(run, "red", 2)), str(snap(run, "blue", 2)), "--out", str(out),
                        "--every", "10", "--fps", "5"]) == 0
    drawn = int(re.search(r": (\d+) frames", capsys.readouterr().out).group(1))
    frames = iio.imread(out, plugin="FFMPEG", index=None)
    # every drawn frame, then the last one held for about a second (5 frames at 5 fps)
    assert drawn > 1 and frames.shape[0] == drawn + 5 and frames.shape[-1] == 3
    assert frames.shape[1] % 2 == 0 and frames.shape[2] % 2 == 0  # yuv420p needs an even size
    assert not np.array_equal(frames[0], frames[-1])
    meta = iio.immeta(out, plugin="FFMPEG")
    assert meta["codec"] == "h264" and meta["fps"] == 5
    assert list(tmp_path.iterdir()) == [out]


def test_a_random_team_under_noise_replays_exactly():
    """A scripted random blue team under action noise draws from a generator seeded by the episode seed (the
    noise wrapper kept TeamEnv.reset from reseeding it, so two replays of one seed used to differ)."""
    kwargs = dict(env_config=TINY_ENV, seed=4, noise=0.2, record=False)
    a, b = record_match("idle", "random", **kwargs), record_match("idle", "random", **kwargs)
    assert a["rewards"] == b["rewards"]
    assert record_match("idle", "random", **{**kwargs, "seed": 5})["rewards"] != a["rewards"]
