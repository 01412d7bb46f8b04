"""The cross-play tournament (selfplay.analysis.ratings) on tiny settings: a tiny league run's snapshots and
the scripted teams, 40-step episodes."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from selfplay.analysis.ratings import RatingsError, main, read_matches, run_players, run_tournament
from selfplay.league import LeagueConfig, run_league

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("league") / "tiny_run"
    run_league(LeagueConfig(rounds=2, seed=3, env={"max_steps": 40}, preset_overrides=dict(TINY_PRESET), quiet=True),
               out)
    return out


def _ratings(path: Path) -> dict[str, dict[str, str]]:
    with open(path / "ratings.csv", newline="") as handle:
        return {row["player"]: row for row in csv.DictReader(handle)}


@pytest.mark.slow
def test_a_clearly_stronger_team_is_rated_higher(run_dir, tmp_path):
    # in 40-step episodes nobody meets: the distance reward decides, and random actions wander off the flow
    # field's straight line to the target that idle flies, a handicap by construction
    result = run_tournament([run_dir], tmp_path / "t", rounds=[1, 2], scripted=["idle", "random"], episodes=3)
    ratings = {r["player"]: r for r in result["ratings"]}
    assert len(result["players"]) == 6
    assert len(result["matches"]) == 15 * 2 * 3
    idle, rand = ratings["idle"], ratings["random"]
    assert idle["wins"] >= 13 and rand["wins"] <= 2  # of their 30 episodes
    assert idle["mu"] - idle["sigma"] > rand["mu"] + rand["sigma"]
    assert all(r["games"] == 30 for r in result["ratings"])
    out = tmp_path / "t"
    for name in ("ratings.csv", "matches.csv", "winrate.csv", "tournament.json", "winrate_heatmap.png",
                 f"rating_vs_round_{run_dir.name}.png"):
        assert (out / name).is_file(), name
    stored = _ratings(out)
    assert set(stored) == set(ratings)
    assert stored[f"{run_dir.name}/blue/r002"]["team"] == "blue" and stored[f"{run_dir.name}/blue/r002"]["round"] == "2"
    with open(out / "winrate.csv", newline="") as handle:
        matrix = {row["player"]: row for row in csv.DictReader(handle)}
    duel = [m for m in result["matches"] if {m["red"], m["blue"]} == {"idle", "random"}]
    idle_wins = sum((m["winner"] == "red") == (m["red"] == "idle") and m["winner"] != "tie" for m in duel)
    assert len(duel) == 6 and float(matrix["idle"]["random"]) == pytest.approx(idle_wins / 6)
    assert matrix["idle"]["idle"] == ""
    rows = read_matches(out / "matches.csv")
    assert {(m["red"], m["blue"]) for m in rows} >= {("idle", "random"), ("random", "idle")}  # both sides


@pytest.mark.slow
def test_resumed_tournament_plays_nothing_twice_and_rates_the_same(run_dir, tmp_path):
    straight = run_tournament([run_dir], tmp_path / "straight", rounds=[1, 2], scripted=["idle", "pursuit"],
                              episodes=2, plots=False)
    out = tmp_path / "resumed"
    first = run_tournament([run_dir], out, rounds=[2], scripted=["idle", "pursuit"], episodes=2, plots=False)
    # a killed run: the last rows lost, the last line cut in half
    lines = (out / "matches.csv").read_text().splitlines(keepends=True)
    (out / "matches.csv").write_text("".join(lines[:-3]) + lines[-3][: len(lines[-3]) // 2])
    resumed = run_tournament([run_dir], out, rounds=[1, 2], scripted=["idle", "pursuit"], episodes=2, plots=False)
    keys = [(m["red"], m["blue"], m["episode"]) for m in read_matches(out / "matches.csv")]
    assert len(keys) == len(set(keys)) == len(straight["matches"]) == 15 * 2 * 2
    assert resumed["played"] == len(straight["matches"]) - (first["played"] - 3)
    again = run_tournament([run_dir], out, rounds=[1, 2], scripted=["idle", "pursuit"], episodes=2, plots=False)
    assert again["played"] == 0
    assert resumed["ratings"] == straight["ratings"] == again["ratings"]
    assert _ratings(out) == _ratings(tmp_path / "straight")


def test_parallel_workers_play_the_same_matches(run_dir, tmp_path):
    one = run_tournament([run_dir], tmp_path / "one", rounds=[2], scripted=["idle", "evade"], episodes=1, plots=False)
    two = run_tournament([run_dir], tmp_path / "two", rounds=[2], scripted=["idle", "evade"], episodes=1,
                         workers=2, plots=False)
    key = lambda m: (m["red"], m["blue"], m["episode"])  # noqa: E731
    assert sorted(one["matches"], key=key) == sorted(two["matches"], key=key)
    assert one["ratings"] == two["ratings"]


@pytest.mark.parametrize("args, message", [
    (["{tmp}"], "is not a league run"),
    (["{run}", "--rounds", "7"], "has no snapshot of round 7"),
    (["{run}", "--scripted", "idle", "chase"], "unknown scripted team 'chase'"),
    (["{run}", "{run}", "--out", "{tmp}/x"], "two runs are named"),
    (["{run}", "{tmp}/nothing"], "--out is required"),
])
def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, capsys, args, message):
    argv = [a.format(tmp=tmp_path, run=run_dir) for a in args]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not (run_dir / "ratings").exists()


def test_rerun_with_other_settings_is_refused(run_dir, tmp_path, capsys):
    out = tmp_path / "t"
    run_tournament([run_dir], out, rounds=[2], scripted=["idle"], episodes=1, plots=False)
    with pytest.raises(SystemExit) as exit_info:
        main([str(run_dir), "--rounds", "2", "--scripted", "idle", "--episodes", "1", "--noise", "0.3",
              "--out", str(out)])
    assert exit_info.value.code == 2 and "other settings (noise)" in capsys.readouterr().err


def test_cli_writes_into_the_run(run_dir, tmp_path, capsys):
    copy = tmp_path / run_dir.name
    shutil.copytree(run_dir, copy)
    assert main([str(copy), "--rounds", "2", "--scripted", "idle", "--episodes", "1", "--no-plots"]) == 0
    assert (copy / "ratings" / "ratings.csv").is_file()
    assert "3 players, 6 episodes" in capsys.readouterr().out


TAG_PRESET = {**TINY_PRESET, "buffer_size": 2000, "output_init_scale": None}


@pytest.fixture(scope="module")
def tag_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tag") / "tag_run"
    run_league(LeagueConfig(scenario="mpe2_simple_tag", mode="simultaneous", rounds=2, seed=3, quiet=True,
                            episodes_per_round=1, preset_overrides=dict(TAG_PRESET)), out)
    return out


@pytest.mark.slow
def test_a_tag_tournament_plays_each_snapshot_on_its_own_side_and_resumes(tag_run, tmp_path):
    straight = run_tournament([tag_run], tmp_path / "straight", rounds=[1, 2], episodes=2)
    assert straight["teams"] == ("adversary", "good")
    names = [p.name for p in straight["players"]]
    assert names == ["idle", "random", "chaser", "fleer", "tag_run/adversary/r001", "tag_run/good/r001",
                     "tag_run/adversary/r002", "tag_run/good/r002"]  # the scenario's scripted teams
    # adversary-side players: idle, random, the chaser, 2 adversary snapshots; good-side: idle, random, the fleer,
    # 2 good snapshots; every (adversary-side, good-side) pair of different players, 2 episodes each
    assert len(straight["matches"]) == (5 * 5 - 2) * 2
    for m in straight["matches"]:
        assert m["adversary"] in ("idle", "random", "chaser") or "/adversary/" in m["adversary"]
        assert m["good"] in ("idle", "random", "fleer") or "/good/" in m["good"]
        assert m["steps"] == 25 and m["winner"] in ("adversary", "good", "tie")
        # simple_tag pays each of the 3 adversaries 10 per (adversary, good) contact: the team 30 a touch
        assert m["adversary_reward"] == pytest.approx(30 * m["touches"])
    out = tmp_path / "straight"
    with open(out / "matches.csv", newline="") as handle:
        header = next(csv.reader(handle))
    assert header == ["adversary", "good", "episode", "seed", "noise", "adversary_reward", "good_reward", "winner",
                      "touches", "steps"]
    stored = _ratings(out)
    assert {row["team"] for row in stored.values()} == {"adversary", "good", "scripted"}
    assert stored["tag_run/good/r002"]["round"] == "2"
    games = {row["player"]: row["games"] for row in straight["ratings"]}
    assert games["tag_run/adversary/r001"] == games["tag_run/good/r002"] == 5 * 2  # 5 opponents on the other side
    assert games["idle"] == games["random"] == 8 * 2  # 4 opponents on each side
    for name in ("winrate.csv", "tournament.json", "winrate_heatmap.png", "rating_vs_round_tag_run.png"):
        assert (out / name).is_file(), name
    # a killed tournament resumes without playing an episode twice, and rates as one played straight through
    resumed_dir = tmp_path / "resumed"
    first = run_tournament([tag_run], resumed_dir, rounds=[2], episodes=2, plots=False)
    lines = (resumed_dir / "matches.csv").read_text().splitlines(keepends=True)
    (resumed_dir / "matches.csv").write_text("".join(lines[:-2]) + lines[-2][: len(lines[-2]) // 2])
    resumed = run_tournament([tag_run], resumed_dir, rounds=[1, 2], episodes=2, plots=False)
    keys = [(m["adversary"], m["good"], m["episode"])
            for m in read_matches(resumed_dir / "matches.csv", ("adversary", "good"), ("touches",))]
    assert len(keys) == len(set(keys)) == len(straight["matches"])
    assert resumed["played"] == len(straight["matches"]) - (first["played"] - 2)
    again = run_tournament([tag_run], resumed_dir, rounds=[1, 2], episodes=2, plots=False)
    assert again["played"] == 0
    assert resumed["ratings"] == straight["ratings"] == again["ratings"]


def test_tournaments_refuse_mixed_scenarios_and_drone_yardsticks_in_one_line(run_dir, tag_run, tmp_path, capsys):
    cases = [([str(run_dir), str(tag_run), "--rounds", "1", "--scripted", "idle", "--out", str(tmp_path / "t")],
              "plays scenario 'mpe2_simple_tag'"),
             ([str(tag_run), "--rounds", "1", "--scripted", "idle", "pursuit", "--out", str(tmp_path / "t")],
              "the scripted team 'pursuit' flies drones"),
             ([str(tag_run), "--rounds", "1", "--scripted", "idle", "--scenario", "uav_confrontation_v0",
               "--out", str(tmp_path / "t")], "is not the runs' ('mpe2_simple_tag')")]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err
    assert not (tmp_path / "t").exists()
    with pytest.raises(RatingsError, match="scenario 'nope'"):
        run_tournament([], tmp_path / "t", scripted=["idle", "random"], scenario="nope")
    assert run_players(tag_run, rounds=[1])[0].team == "adversary"
