"""The cross-generation matrix: each cell is the games a direct play_games loop plays on the same seeds, the files
round-trip, bad input is refused on one line, and the report writes its section (reading a stored matrix back)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import selfplay
from selfplay.analysis import generations
from selfplay.analysis.generations import (
    SEED_PURPOSE,
    cross_generation_matrix,
    default_rounds,
    read_matrix,
    transitivity,
    write_matrix,
)
from selfplay.analysis.report import main as report_main
from selfplay.analysis.report import write_report
from selfplay.cli import main as cli_main
from selfplay.measure import pinned_threads, play_games, score
from selfplay.teamview.opponents import load_snapshot
from selfplay.teamview.seeding import derive_seed

TINY_PRESET = {"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 10, "buffer_size": 2000}
TAG_PRESET = {"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 5, "buffer_size": 2000,
              "output_init_scale": None, "learning_rate": 0.05, "train_freq": 1}
"""Fast-moving tiny nets: the generations of a three-round tag league play differently."""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A three-round drones league (20-step episodes): snapshots of red and blue in rounds 1-3."""
    run = tmp_path_factory.mktemp("generations") / "run"
    selfplay.run_league(selfplay.LeagueConfig(mode="simultaneous", rounds=3, seed=3, env={"max_steps": 20},
                                              preset_overrides=dict(TINY_PRESET), rate_every=0, quiet=True), run)
    return run


@pytest.fixture(scope="module")
def tag_run(tmp_path_factory) -> Path:
    """A three-round mpe2_simple_tag league, one 25-step training episode a round, whose cells differ."""
    run = tmp_path_factory.mktemp("generations_tag") / "tag"
    selfplay.run_league(selfplay.LeagueConfig(scenario="mpe2_simple_tag", mode="simultaneous", rounds=3, seed=2,
                                              episodes_per_round=1, eval_episodes=1, rate_every=0, quiet=True,
                                              preset_overrides={**TAG_PRESET, "action_noise_sigma": 0.1}), run)
    return run


def fresh_copy(run: Path, tmp_path: Path) -> Path:
    """The run copied without any stored matrix (tests that write into the run do not see each other)."""
    copy = tmp_path / run.name
    shutil.copytree(run, copy, ignore=shutil.ignore_patterns("generations"))
    return copy


# ----------------------------------------------------------------------------------------------- the rounds
def test_default_rounds_take_the_listed_rounds_and_the_last_else_a_spread():
    assert default_rounds(range(1, 121)) == [1, 10, 25, 50, 100, 120]
    assert default_rounds([1, 2, 3]) == [1, 3]
    assert default_rounds([10, 20, 30]) == [10, 30]
    assert default_rounds([2, 3, 4, 5, 6, 7, 8, 9]) == [2, 3, 5, 6, 8, 9]  # none listed: six spread, ends kept
    assert default_rounds([7]) == [7] and default_rounds([]) == []


def test_the_seed_purpose_is_its_own():
    from selfplay.analysis.exploit import EXPLOIT_PURPOSE, TRAIN_PURPOSE
    from selfplay.analysis.head_to_head import H2H_PURPOSE
    from selfplay.analysis.ratings import RATINGS_PURPOSE
    from selfplay.analysis.replay import REPLAY_PURPOSE
    from selfplay.league.config import PURPOSE
    from selfplay.league.rating import RATING_PURPOSE

    used = {EXPLOIT_PURPOSE, TRAIN_PURPOSE, H2H_PURPOSE, RATINGS_PURPOSE, REPLAY_PURPOSE, RATING_PURPOSE, 600,
            *PURPOSE.values()}
    assert SEED_PURPOSE not in used
    assert generations.episode_seeds(3) == [derive_seed(0, SEED_PURPOSE, k) for k in range(3)]


def test_transitivity_reads_the_rows_for_the_first_team_and_the_columns_for_the_second():
    result = {"rounds": [1, 5, 9], "teams": ["red", "blue"],
              "win_share": np.array([[0.25, 0.5, 0.0], [0.75, 0.5, 0.5], [1.0, 1.0, 0.25]])}
    trend = transitivity(result)
    first, second = trend["first"], trend["second"]
    assert first["team"] == "red" and (first["from"], first["to"]) == (1, 9)
    assert first["gain"] == pytest.approx(np.mean([0.75, 0.5, 0.25]))
    assert [s["difference"] for s in first["steps"]] == pytest.approx([1 / 3, 0.5 / 3])
    assert first["rising"] == 2
    # blue's share is 1 - W; its rounds are the columns, averaged over red's rounds
    assert second["team"] == "blue"
    assert second["gain"] == pytest.approx(np.mean([0.25 - 0.0, 0.75 - 0.5, 1.0 - 0.25]))  # W[:, 1] - W[:, 9]
    assert [s["difference"] for s in second["steps"]] == pytest.approx([0.0, np.mean([0.5, 0.0, 0.75])])
    assert second["rising"] == 1
    assert transitivity({**result, "rounds": [4], "win_share": np.array([[0.5]])})["first"]["gain"] is None


# ----------------------------------------------------------------------------------------------- the matrix
@pytest.mark.parametrize("which, teams, facts", [
    ("tiny_run", ["red", "blue"], {"red_kills", "blue_kills", "red_arrivals", "blue_arrivals"}),
    pytest.param("tag_run", ["adversary", "good"], {"touches"}, marks=pytest.mark.slow),
])
def test_each_cell_is_a_direct_play_games_loop_on_the_same_seeds(request, which, teams, facts):
    run = request.getfixturevalue(which)
    result = cross_generation_matrix(run, rounds=[3, 1, 2, 1], episodes=3)
    assert result["rounds"] == [1, 2, 3] and result["teams"] == teams
    assert result["win_share"].shape == result["margin"].shape == (3, 3)
    assert set(result["facts"]) == facts
    assert len(np.unique(result["margin"])) == 9, "the cells must differ for the test to tell them apart"
    if which == "tag_run":
        assert len(np.unique(result["win_share"])) > 1 and len(np.unique(result["facts"]["touches"])) > 1
    config = json.loads((run / "config.json").read_text())
    assert result["noise"] == config["eval_noise_used"]
    seeds = [derive_seed(0, SEED_PURPOSE, k) for k in range(3)]
    assert result["seeds"] == seeds
    first, second = teams
    with pinned_threads():
        for i, first_round in enumerate(result["rounds"]):
            for j, second_round in enumerate(result["rounds"]):
                games = play_games(load_snapshot(run, first, round=first_round),
                                   load_snapshot(run, second, round=second_round), seeds, seats=[first],
                                   noise=config["eval_noise_used"], env_config=config["env_resolved"],
                                   scenario=config["scenario"])
                assert result["games"][(first_round, second_round)] == games
                assert result["win_share"][i, j] == score(games).win_share
                assert result["margin"][i, j] == score(games).margin
                for fact, values in result["facts"].items():
                    assert values[i, j] == np.mean([g.facts[fact] for g in games])
    # the default rounds: round 1 (listed) and the last
    assert cross_generation_matrix(run, episodes=1)["rounds"] == [1, 3]


def test_the_csv_and_the_heat_maps_are_written_and_read_back_equal(tiny_run, tmp_path):
    result = cross_generation_matrix(tiny_run, episodes=2)
    written = write_matrix(result, tmp_path / "out")
    out = tmp_path / "out"
    names = {"cross_generation.csv", "cross_generation.png", "generations.json",
             *(f"cross_generation_{fact}.png" for fact in result["facts"])}
    assert {p.name for p in out.iterdir()} == names
    for png in [written["png"], *written["facts"].values()]:
        assert Path(png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(written["csv"], newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["first_round", "second_round", "episodes", "win_share", "margin", *result["facts"]]
    assert [(int(r["first_round"]), int(r["second_round"])) for r in rows] == [(1, 1), (1, 3), (3, 1), (3, 3)]
    back = read_matrix(out)
    assert back["rounds"] == result["rounds"] and back["teams"] == result["teams"]
    assert back["episodes"] == 2 and back["noise"] == result["noise"] and back["seeds"] == result["seeds"]
    assert np.array_equal(back["win_share"], result["win_share"])
    assert np.array_equal(back["margin"], result["margin"])
    assert list(back["facts"]) == list(result["facts"])
    assert all(np.array_equal(back["facts"][f], result["facts"][f]) for f in result["facts"])
    settings = json.loads((out / "generations.json").read_text())
    assert settings["seed_purpose"] == SEED_PURPOSE and settings["torch_threads"] == 1
    assert settings["snapshots"].keys() == {"red/1", "red/3", "blue/1", "blue/3"}


def test_the_command_writes_into_the_run_by_default(tiny_run, tmp_path, capsys):
    run = fresh_copy(tiny_run, tmp_path)
    assert cli_main(["generations", str(run), "--episodes", "1", "--rounds", "2", "3"]) == 0
    out = capsys.readouterr().out
    assert "red (rows) against blue (columns)" in out
    settings = json.loads((run / "generations" / "generations.json").read_text())
    assert (settings["rounds"], settings["episodes"], settings["noise"]) == ([2, 3], 1, 0.1)
    assert settings["torch_threads"] == 1 and settings["seed_purpose"] == SEED_PURPOSE


@pytest.mark.parametrize("argv, named", [
    (["{tmp}"], "is not a league run directory"),
    (["{run}", "--rounds", "1", "7"], "round 7 has no snapshots of both teams"),
    (["{run}", "--episodes", "0"], "episodes must be an integer >= 1"),
    (["{run}", "--noise", "-1"], "noise must be a finite number >= 0"),
    (["{run}", "--episodes", "two"], "invalid int value"),
])
def test_bad_input_is_refused_on_one_line_with_status_2(tiny_run, tmp_path, capsys, argv, named):
    argv = [a.format(tmp=tmp_path, run=tiny_run) for a in argv]
    assert cli_main(["generations", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and named in captured.err
    assert captured.err.startswith("selfplay generations: error: ")
    with pytest.raises(SystemExit) as exit_:
        generations.main(argv)
    assert exit_.value.code == 2 and capsys.readouterr().err.count("\n") == 1
    assert not (tiny_run / "generations").exists()


# ----------------------------------------------------------------------------------------------- the report
def test_the_report_writes_the_section_and_reads_a_stored_matrix_back(tiny_run, tmp_path, monkeypatch, capsys):
    run = fresh_copy(tiny_run, tmp_path)
    out = tmp_path / "report"
    assert report_main([str(run), "--out", str(out)]) == 0  # a single run folder, the default 2 games a cell
    capsys.readouterr()
    text = (out / "report.md").read_text()
    assert "## Cross-generation matrix" in text and "played for this report" in text
    expected = cross_generation_matrix(run, episodes=2)
    table = ["| red \\ blue | 1 | 3 |", "|---|---|---|",
             *(f"| {r} | " + " | ".join(f"{100 * v:.0f}" for v in row) + " |"
               for r, row in zip([1, 3], expected["win_share"]))]
    assert "\n".join(table) in text
    assert "red_kills per game:" in text and "![Cross-generation matrix, run](cross_generation_run.png)" in text
    for name in ("cross_generation_run.csv", "cross_generation_run.png", "cross_generation_run_red_kills.png"):
        assert (out / name).is_file(), name
    stored = read_matrix(run / "generations")  # the report stored what it played
    assert np.array_equal(stored["win_share"], expected["win_share"])
    assert np.array_equal(stored["margin"], expected["margin"])

    # the stored matrix is read back, not played again; other settings are played
    def refuse(*args, **kwargs):
        raise ValueError("played again")

    monkeypatch.setattr(generations, "cross_generation_matrix", refuse)
    again = write_report(run, tmp_path / "again", generations_episodes=2)
    text = (tmp_path / "again" / "report.md").read_text()
    assert "read from `generations/`" in text and "\n".join(table) in text and again["skipped"] == []
    other = write_report(run, tmp_path / "other", generations_episodes=3)
    assert any("no cross-generation matrix: played again" in line for line in other["skipped"])
    # 0 turns the section off
    off = write_report(run, tmp_path / "off", generations_episodes=0)
    assert "Cross-generation" not in Path(off["report_md"]).read_text() and off["skipped"] == []


def test_the_report_refuses_a_negative_number_of_games(tmp_path, capsys):
    assert cli_main(["report", str(tmp_path), "--generations-episodes", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--generations-episodes" in err
