"""The analysis tools on a scenario other than the UAVs: replay writes a trajectory and a picture of an
mpe2_simple_tag match and replays it exactly, the report speaks the scenario's teams and facts, bad input is
refused in one line. (The tournament over a tag run is in tests/test_ratings.py.)"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from selfplay import scenarios
from selfplay.analysis import replay
from selfplay.analysis.replay import ReplayError, TrajectoryRenderer, load_trajectory, record_match, write_replay
from selfplay.analysis.report import write_report
from selfplay.league import LeagueConfig, derive_seed, run_league
from selfplay.league.config import PURPOSE as _PURPOSE
from selfplay.league.metrics import read_rounds

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 2000,
               "output_init_scale": None}
RUN_SEED = 5
TAG = "mpe2_simple_tag"


@pytest.fixture(scope="module")
def tag_run(tmp_path_factory) -> Path:
    """A tiny simultaneous tag league of 2 rounds, judged deterministically (eval noise 0, one episode)."""
    out = tmp_path_factory.mktemp("tag") / "tag_run"
    run_league(LeagueConfig(scenario=TAG, mode="simultaneous", rounds=2, seed=RUN_SEED, eval_noise=0.0,
                            episodes_per_round=1, eval_episodes=1,
                            preset_overrides=dict(TINY_PRESET), quiet=True), out)
    return out


def snap(run: Path, team: str, r: int) -> Path:
    return run / "snapshots" / team / f"round_{r:03d}.safetensors"


@pytest.fixture
def tag_without_positions():
    scenario = scenarios.register(scenarios.get(TAG).replace(name="test_tag_no_positions", positions=None))
    yield scenario
    scenarios.unregister(scenario.name)


def test_play_match_on_tag_reproduces_the_league_evaluation(tag_run):
    for row in read_rounds(tag_run / "rounds.csv"):
        r = row["round"]
        result = record_match(snap(tag_run, "adversary", r), snap(tag_run, "good", r), {}, scenario=TAG,
                            seed=derive_seed(RUN_SEED, _PURPOSE["eval"], r, 0))
        assert result["rewards"]["adversary"] == pytest.approx(row["adversary_reward"], abs=1e-9)
        assert result["rewards"]["good"] == pytest.approx(row["good_reward"], abs=1e-9)
        assert result["winner"] == row["winner"] and result["touches"] == row["touches"]
        trajectory = result["trajectory"]
        # the recorded per-step rewards add up to the episode's
        assert trajectory["rewards"].sum(axis=0) == pytest.approx([row["adversary_reward"], row["good_reward"]])


@pytest.mark.slow
def test_cli_writes_a_trajectory_and_a_gif_and_replays_exactly(tag_run, tmp_path, capsys):
    out = tmp_path / "a" / "match.gif"
    argv = [str(snap(tag_run, "adversary", 2)), "random", "--out", str(out), "--seed", "11", "--noise", "0.2"]
    assert replay.main(argv) == 0
    printed = capsys.readouterr().out
    assert "touches" in printed and "adversary" in printed and "seed 11" in printed
    trajectory = load_trajectory(out.with_suffix(".npz"))
    assert trajectory["scenario"] == TAG and trajectory["teams"] == ("adversary", "good")
    assert trajectory["entities"] == ["adversary_0", "adversary_1", "adversary_2", "agent_0", "landmark_0",
                                      "landmark_1"]
    assert trajectory["entity_team"] == ["adversary"] * 3 + ["good", "", ""]
    steps = trajectory["steps"]
    assert steps == 25
    assert trajectory["positions"].shape == (steps + 1, 6, 2) and np.isfinite(trajectory["positions"]).all()
    assert trajectory["rewards"].shape == (steps, 2)
    assert trajectory["actions"]["adversary"].shape == (steps, 15) and trajectory["actions"]["good"].shape == (steps, 5)
    assert np.abs(trajectory["actions"]["good"]).max() <= 1.0
    assert trajectory["rewards"][:, 0].sum() == pytest.approx(30 * trajectory["facts"]["touches"])
    # agents move, landmarks stand still
    moved = np.linalg.norm(trajectory["positions"][-1] - trajectory["positions"][0], axis=-1)
    assert (moved[:4] > 0).all() and (moved[4:] == 0).all()
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames == steps + 1  # one frame a step, the reset included
        first = np.asarray(gif.convert("RGB"))
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("RGB"))
    assert first.shape == last.shape and not np.array_equal(first, last)
    assert sorted(p.name for p in out.parent.iterdir()) == ["match.gif", "match.npz"]  # no temporary file left
    # same seed: the very same trajectory (noise and the random team included); another seed: another one
    again = tmp_path / "b" / "match.png"
    assert replay.main([*argv[:3], str(again), *argv[4:], "--trajectory", str(tmp_path / "b" / "t.npz")]) == 0
    repeat = load_trajectory(tmp_path / "b" / "t.npz")
    for key in ("positions", "rewards"):
        np.testing.assert_array_equal(repeat[key], trajectory[key])
    for team in ("adversary", "good"):
        np.testing.assert_array_equal(repeat["actions"][team], trajectory["actions"][team])
    assert np.asarray(Image.open(again).convert("RGB")).shape == last.shape
    other = record_match(snap(tag_run, "adversary", 2), "random", {}, seed=12, noise=0.2, scenario=TAG)
    assert not np.array_equal(other["trajectory"]["positions"], trajectory["positions"])


def test_frames_and_renderer(tag_run):
    result = record_match("idle", snap(tag_run, "good", 1), {}, seed=3, scenario=TAG, render_every=10)
    assert result["n_frames"] == len(result["frames"]) == 4  # steps 0, 10, 20, 25
    assert result["frames"][0].dtype == np.uint8 and result["frames"][0].ndim == 3
    renderer = TrajectoryRenderer(result["trajectory"])
    assert renderer.frame_steps(10) == [0, 10, 20, 25]
    np.testing.assert_array_equal(renderer.draw(25), result["frames"][-1])
    quiet = record_match("idle", snap(tag_run, "good", 1), {}, seed=3, scenario=TAG, record=False)
    assert quiet["trajectory"] is None and quiet["rewards"] == result["rewards"]


def test_replay_refuses_bad_input(tag_run, tmp_path, capsys, tag_without_positions):
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        record_match("idle", "idle", scenario="nope")
    with pytest.raises(ReplayError, match="'test_tag_no_positions' has no positions hook"):
        write_replay("idle", "random", tmp_path / "x.gif", scenario="test_tag_no_positions")
    with pytest.raises(ReplayError, match="has no positions hook"):
        record_match("idle", "random", scenario="test_tag_no_positions", render_every=1)
    # a scenario without the hook still plays (ratings need no positions)
    plain = record_match("idle", "random", scenario="test_tag_no_positions", seed=1)
    assert plain["steps"] == 25 and plain["trajectory"]["positions"] is None
    with pytest.raises(ValueError, match="positions must be None or callable"):
        scenarios.get(TAG).replace(positions=3)
    adversary, good = str(snap(tag_run, "adversary", 2)), str(snap(tag_run, "good", 2))
    out = tmp_path / "out" / "x.gif"
    cases = [
        (["idle", "random", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["idle", "random", "--scenario", "test_tag_no_positions"], "'test_tag_no_positions' has no positions hook"),
        ([adversary, "pursuit"], "flies drones"),
        ([good, adversary], "shape"),  # each snapshot on the side it was trained for
        ([adversary, good, "--scenario", "uav_confrontation_v0"], "differs from the run's scenario 'mpe2_simple_tag'"),
        ([adversary, good, "--trajectory", str(tmp_path / "out" / "t.csv")], "--trajectory must end in .npz"),
        ([adversary, good, "--env", "no_such_keyword=1"], "bad env config"),
    ]
    for extra, message in cases:
        assert replay.main([*extra[:2], "--out", str(out), *extra[2:]]) == 2, extra
        err = capsys.readouterr().err.strip()
        assert err.startswith("error:") and "\n" not in err and message in err, err
    assert replay.main([adversary, good, "--out", str(tmp_path / "out" / "x.avi")]) == 2
    assert ".gif, .mp4 or .png" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_report_on_a_tag_run_speaks_its_teams_and_facts(tag_run, tmp_path):
    written = write_report(tag_run, tmp_path / "report")
    text = Path(written["report_md"]).read_text()
    headings = [line for line in text.splitlines() if line.startswith("#")]
    assert "## Scenario `mpe2_simple_tag` — MADDPG vs S-MADDPG" in headings
    assert "### Rewards, touches, training time" in headings
    table_header = next(line for line in text.splitlines() if line.startswith("| Seed | adversary/good wins"))
    assert "adversary/good wins 1–2 MADDPG" in table_header
    assert "touches 1–2 (total) MADDPG" in text and "Avg good reward 1–2 MADDPG" in text
    # nothing of the UAVs: no red/blue teams, kills, arrivals, obstacle speed or paper numbers
    assert not re.search(r"\b(red|blue|kills|arrivals|obstacle)\b", text, re.IGNORECASE), text
    rows = read_rounds(tag_run / "rounds.csv")
    with open(written["scenario_tables_csv"], newline="") as handle:
        table = {row["metric"]: row for row in csv.DictReader(handle)}
    assert int(table["touches_all"]["ours"]) == sum(r["touches"] for r in rows)
    assert int(table["adversary_wins_all"]["ours"]) == sum(r["winner"] == "adversary" for r in rows)
    assert table["touches_all"]["scenario"] == TAG and table["touches_all"]["algorithm"] == "MADDPG"
    assert Path(written["figures"][0]).name == "fig_reward_difference_mpe2_simple_tag.png"
    assert Path(written["figures"][0]).is_file() and written["claims"] == []
