"""Strength curves (``selfplay curves``, :mod:`selfplay.analysis.curves`): a curve plays every snapshot through
``play_games`` and scores it as ``score`` does, resumes only with the same settings and then as a straight run,
reads the files written before ``run_path`` and ``scenario`` existed, plays a tag run's own teams, and names its
exploiter figures for what they are; ``--versus`` resamples run pairs."""

from __future__ import annotations

import csv
import gzip
import json
import shutil
from pathlib import Path

import pytest

from selfplay import scenarios
from selfplay.analysis import curves
from selfplay.analysis.curves import (COLUMNS, LEGACY_COLUMNS, CurvesError, best_anchor_shares, read_episodes,
                                      snapshot_figures, summarize, versus)
from selfplay.cli import main as selfplay
from selfplay.league import LeagueConfig, run_league

ROOT = Path(__file__).resolve().parents[1]
TINY = {"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 10}
TAG_TINY = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 2000,
            "output_init_scale": None}
PLAY = ["--rounds", "1", "2", "--against", "idle", "intercept", "--episodes", "2", "--workers", "1"]


@pytest.fixture(scope="module")
def uav_run(tmp_path_factory) -> Path:
    """A tiny 2-round drone league (named ``semi``)."""
    run = tmp_path_factory.mktemp("uav") / "semi"
    run_league(LeagueConfig(rounds=2, seed=3, env={"max_steps": 20}, rate_every=0, quiet=True,
                            preset_overrides=dict(TINY)), run)
    return run


@pytest.fixture(scope="module")
def played(uav_run, tmp_path_factory) -> Path:
    """The curves of ``uav_run`` (rounds 1 2, idle and intercept, 2 episodes, the run's own noise)."""
    out = tmp_path_factory.mktemp("curves") / "curve"
    assert curves.main([str(uav_run), "--out", str(out), *PLAY]) == 0
    return out


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def sorted_rows(path: Path) -> list[dict]:
    return sorted(read_episodes(path), key=lambda r: (r["key"], r["team"], r["round"], r["anchor"], r["episode"]))


def test_a_curve_plays_every_snapshot_and_records_its_settings(played, uav_run, capsys):
    rows = read_episodes(played / "episodes.csv")
    assert len(rows) == 2 * 2 * 2 * 2  # rounds x teams x anchors x episodes
    assert {(r["team"], r["round"], r["anchor"], r["episode"]) for r in rows} == {
        (t, n, a, k) for t in ("red", "blue") for n in (1, 2) for a in ("idle", "intercept") for k in (0, 1)}
    assert all(r["outcome"] in (0.0, 0.5, 1.0) for r in rows)
    assert {(r["episode"], r["episode_seed"]) for r in rows} == set(enumerate(curves.episode_seeds(2)))
    assert curves.episode_seeds(1) == [2207888481]  # derive_seed(0, 600, 0): the stored curves' first seed
    with open(played / "episodes.csv", newline="") as handle:
        assert tuple(next(csv.reader(handle))) == COLUMNS
    full = str(uav_run.resolve())
    assert {(r["run"], r["run_path"], r["key"], r["scenario"]) for r in rows} == {
        ("semi", full, full, "uav_confrontation_v0")}
    settings = json.loads((played / "curves.json").read_text())
    assert settings["anchors"] == ["idle", "intercept"] and settings["episodes"] == 2 and settings["noise"] is None
    assert settings["rounds"] == [1, 2] and list(settings["runs"]) == [full] and settings["torch_threads"] == 1
    assert settings["seed_rule"] == curves.SEED_RULE and settings["scenario"] == "uav_confrontation_v0"
    assert list(json.loads((played / "runs.json").read_text())) == [full]
    summary = (played / "summary.txt").read_text()
    for text in ("v_max 0.05 m/s, semi-static: 1 runs", "rise   1 ->   2", "best anchor (max, biased up)",
                 "best anchor, held out", "panel margin", "on its own scale", "decided alike"):
        assert text in summary, text
    assert "scripted exploiter" not in summary and "lower bound" not in summary
    assert curves.main(["--from-csv", str(played / "episodes.csv")]) == 0
    assert capsys.readouterr().out == summary


def test_the_curve_scores_the_games_as_play_games_and_score_do(played, uav_run):
    from selfplay.measure import play_games, score
    from selfplay.teamview.snapshots import snapshot_path

    rows = read_episodes(played / "episodes.csv")
    figures = snapshot_figures(rows)
    config = json.loads((uav_run / "config.json").read_text())
    seeds = curves.episode_seeds(2)
    key = str(uav_run.resolve())
    for team in ("red", "blue"):
        for round_index in (1, 2):
            for anchor in ("idle", "intercept"):
                games = play_games(snapshot_path(uav_run, team, round_index), anchor, seeds, seats=[team],
                                   noise=config["eval_noise_used"], env_config=config["env_resolved"])
                direct = score(games)
                fig = figures[(key, team, round_index)]
                assert fig.shares[anchor] == direct.win_share and fig.margins[anchor] == direct.margin
                mine = sorted((r for r in rows if (r["team"], r["round"], r["anchor"]) == (team, round_index, anchor)),
                              key=lambda r: r["episode"])
                assert [(r["episode_seed"], r["outcome"], r["own_reward"] - r["anchor_reward"]) for r in mine] == [
                    (g.seed, g.outcome, g.margin) for g in games]


def test_games_are_played_on_pinned_threads(uav_run, monkeypatch):
    import torch

    import selfplay.measure

    seen = []

    def fake_play_games(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return []

    monkeypatch.setattr(selfplay.measure, "play_games", fake_play_games)
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        curves.play_snapshot((str(uav_run), "red", 1, ("idle", "intercept"), 2, None, 1))
        assert seen == [1, 1] and torch.get_num_threads() == 3  # pinned while playing, restored after
        curves._pin_worker(2)  # a worker process: pinned for its whole life
        assert torch.get_num_threads() == 2
        curves._WORKER_PIN.close()
    finally:
        torch.set_num_threads(before)


def test_a_resumed_curve_is_a_straight_one(uav_run, played, tmp_path):
    # round 1 first (one worker), then round 2 added; a snapshot cut short by a kill is played again
    resumed = tmp_path / "resumed"
    assert curves.main([str(uav_run), "--out", str(resumed), *PLAY[:2], *PLAY[3:]]) == 0
    lines = (resumed / "episodes.csv").read_text().splitlines(keepends=True)
    (resumed / "episodes.csv").write_text("".join(lines[:-3]) + lines[-3][:20])  # a killed run's last lines
    assert curves.main([str(uav_run), "--out", str(resumed), *PLAY]) == 0
    # straight, on two worker processes
    straight = tmp_path / "straight"
    assert curves.main([str(uav_run), "--out", str(straight), *PLAY[:-1], "2"]) == 0
    assert sorted_rows(resumed / "episodes.csv") == sorted_rows(straight / "episodes.csv") == sorted_rows(
        played / "episodes.csv")
    assert (resumed / "summary.txt").read_text() == (straight / "summary.txt").read_text()
    assert json.loads((resumed / "curves.json").read_text()) == json.loads((straight / "curves.json").read_text())
    before = (straight / "episodes.csv").read_bytes()
    assert curves.main([str(uav_run), "--out", str(straight), *PLAY]) == 0  # all done: nothing is played
    assert (straight / "episodes.csv").read_bytes() == before


@pytest.mark.parametrize("change", [["--against", "idle"], ["--against", "idle", "intercept", "pursuit"],
                                    ["--episodes", "3"], ["--noise", "0.2"], ["--noise", "0.1"],
                                    ["--threads", "2"]],
                         ids=lambda c: " ".join(c))
def test_a_rerun_with_other_settings_is_refused_and_writes_nothing(played, uav_run, change, capsys):
    argv = [str(uav_run), "--out", str(played), *PLAY]
    for flag in ("--against", "--episodes"):
        if flag in change:
            start = argv.index(flag)
            end = next(i for i in range(start + 1, len(argv) + 1) if i == len(argv) or argv[i].startswith("--"))
            argv[start:end] = []
    before = files_of(played)
    capsys.readouterr()
    assert selfplay(["curves", *argv, *change]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "other settings" in err, err
    assert files_of(played) == before


def test_a_run_of_the_same_name_elsewhere_or_a_folder_without_settings_is_refused(played, uav_run, tmp_path, capsys):
    other = tmp_path / "arm" / "semi"  # another arm's run of the same folder name
    shutil.copytree(uav_run, other)
    before = files_of(played)
    assert selfplay(["curves", str(other), "--out", str(played), *PLAY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "same name" in err, err
    assert selfplay(["curves", str(uav_run), str(other), "--out", str(tmp_path / "both"), *PLAY]) == 2
    assert "two runs are named 'semi'" in capsys.readouterr().err and not (tmp_path / "both").exists()
    assert files_of(played) == before
    legacy = tmp_path / "legacy"  # written before curves.json existed: its settings are unknown
    legacy.mkdir()
    shutil.copy(played / "episodes.csv", legacy / "episodes.csv")
    assert selfplay(["curves", str(uav_run), "--out", str(legacy), *PLAY]) == 2
    assert "without curves.json" in capsys.readouterr().err and sorted(p.name for p in legacy.iterdir()) == [
        "episodes.csv"]


def test_the_benchmark_script_takes_its_old_flags(played, uav_run, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_strength_curve",
                                                  ROOT / "benchmarks" / "bench_strength_curve.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.read_episodes is read_episodes and bench.COLUMNS == COLUMNS
    before = files_of(played)
    assert bench.main([str(uav_run), "--out", str(played), *PLAY]) == 0  # all done: nothing is played
    assert files_of(played) == before and "  rise   1 ->   2" in capsys.readouterr().out
    assert bench.main(["--from-csv", str(played / "episodes.csv"), "--rounds", "2"]) == 0
    out = capsys.readouterr().out
    assert "  rise " not in out and "      2  " in out and "      1  " not in out  # round 2 alone: no rise
    assert bench.main(["--from-csv", str(played / "episodes.csv"), "--versus", str(played / "episodes.csv")]) == 0
    assert "round   2, vs the panel:  +0.0 [ +0.0,  +0.0] (1 run pairs)" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:
        bench.main([str(uav_run), "--out", str(played), *PLAY, "--noise", "0.2"])
    assert refused.value.code == 2 and capsys.readouterr().err.startswith("bench_strength_curve.py: error: ")
    assert files_of(played) == before


@pytest.mark.parametrize("argv, named", [
    (["{run}", "--out", "{tmp}/x", "--against", "nobody"], "unknown anchor 'nobody'"),
    (["{run}", "--out", "{tmp}/x", "--rounds", "3"], "no snapshot of red at round 3"),
    (["{run}", "--out", "{tmp}/x", "--episodes", "0"], "--episodes"),
    (["{tmp}", "--out", "{tmp}/x"], "not a league run"),
    (["{run}"], "--out"),
    (["--versus", "{tmp}/b.csv"], "--versus needs --from-csv"),
    (["--from-csv", "{tmp}/missing.csv"], "runs.json"),
], ids=lambda value: " ".join(value) if isinstance(value, list) else None)
def test_bad_input_is_one_line_and_exit_2(uav_run, tmp_path, capsys, argv, named):
    assert selfplay(["curves", *(a.format(run=uav_run, tmp=tmp_path) for a in argv)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and named in captured.err, captured.err
    assert not (tmp_path / "x").exists()


def test_files_written_before_run_path_and_scenario_still_read(played, tmp_path, capsys):
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    rows = read_episodes(played / "episodes.csv")
    with gzip.open(legacy / "episodes.csv.gz", "wt", newline="") as handle:  # how results/ stores the large ones
        writer = csv.DictWriter(handle, fieldnames=LEGACY_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    envs = json.loads((played / "runs.json").read_text())
    (legacy / "runs.json").write_text(json.dumps({"semi": env for env in envs.values()}))  # keyed by name
    old = read_episodes(legacy / "episodes.csv.gz")
    assert {(r["key"], r["run_path"], r["scenario"]) for r in old} == {("semi", "", "uav_confrontation_v0")}
    drop = ("key", "run_path")
    assert [{k: v for k, v in r.items() if k not in drop} for r in old] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows]
    assert curves.main(["--from-csv", str(legacy / "episodes.csv.gz")]) == 0
    assert capsys.readouterr().out == (played / "summary.txt").read_text()  # one run: the same figures
    assert curves.main(["--from-csv", str(legacy / "episodes.csv.gz"), "--versus", str(played / "episodes.csv")]) == 0
    out = capsys.readouterr().out
    assert "round   2, vs the panel:  +0.0 [ +0.0,  +0.0] (1 run pairs)" in out  # itself: no difference


def test_the_stored_summaries_are_the_package_s_summaries(capsys):
    folder = ROOT / "results" / "strength" / "curves" / "half"
    assert curves.main(["--from-csv", str(folder / "episodes.csv")]) == 0
    assert capsys.readouterr().out == (folder / "summary.txt").read_text()


@pytest.mark.slow
def test_a_tag_run_plays_its_own_teams_against_its_own_anchors(tmp_path, capsys):
    run = tmp_path / "tag"
    run_league(LeagueConfig(scenario="mpe2_simple_tag", mode="simultaneous", rounds=2, seed=2, rate_every=0,
                            episodes_per_round=1, preset_overrides=dict(TAG_TINY), quiet=True), run)
    assert selfplay(["curves", str(run), "--out", str(tmp_path / "x"), "--against", "pursuit"]) == 2
    assert "flies drones" in capsys.readouterr().err and not (tmp_path / "x").exists()
    out = tmp_path / "curve"
    assert selfplay(["curves", str(run), "--out", str(out), "--rounds", "1", "2", "--episodes", "2",
                     "--workers", "1"]) == 0
    rows = read_episodes(out / "episodes.csv")
    anchors = scenarios.get("mpe2_simple_tag").anchors  # the scenario's panel: idle, random and its own
    assert {"idle", "random"} <= set(anchors)
    met = {team: [a for a in anchors if curves.opposes(a, team, "mpe2_simple_tag")] for team in ("adversary", "good")}
    assert all({"idle", "random"} <= set(m) for m in met.values())
    assert {(r["team"], r["anchor"]) for r in rows} == {(t, a) for t, m in met.items() for a in m}
    assert len(rows) == 2 * 2 * sum(len(m) for m in met.values())  # rounds x episodes x (team, anchor)
    assert {(r["scenario"], r["obstacle_speed"]) for r in rows} == {("mpe2_simple_tag", None)}
    summary = (out / "summary.txt").read_text()
    assert "mpe2_simple_tag, simultaneous, the adversary team: 1 runs" in summary
    assert "mpe2_simple_tag, simultaneous, the good team: 1 runs" in summary and "mpe2_simple_tag, vs random" in summary
    assert json.loads((out / "curves.json").read_text())["anchors"] == list(anchors)
    assert selfplay(["curves", str(run), "--out", str(out), "--rounds", "1", "2", "--episodes", "2",
                     "--workers", "1"]) == 0  # every snapshot done: a resume plays nothing
    assert len(read_episodes(out / "episodes.csv")) == len(rows)


def _rows(outcomes_by_anchor: dict[str, list[float]], **where) -> list[dict]:
    """One snapshot's rows, by hand: each anchor's outcomes, episode by episode."""
    base = {"key": "run", "run": "run", "run_path": "", "scenario": "uav_confrontation_v0", "mode": "semi-static",
            "obstacle_speed": 0.05, "seed": 1, "team": "red", "round": 1, "gradient_steps": 0, "noise": 0.1,
            "own_reward": 0.0, "anchor_reward": 0.0}
    return [{**base, **where, "anchor": anchor, "episode": k, "episode_seed": k, "outcome": outcome}
            for anchor, outcomes in outcomes_by_anchor.items() for k, outcome in enumerate(outcomes)]


def test_the_held_out_best_anchor_is_chosen_on_one_half_of_the_episodes_and_scored_on_the_other():
    # idle wins every even episode and loses every odd one: its share is 1/2, the max picks it by chance
    # (it ties intercept's 1/2); chosen on the even ones idle scores 0 on the odd ones, chosen on the odd ones
    # intercept scores 1/2 on the even ones: the cross-fitted figure is their mean, 1/4
    rows = _rows({"idle": [0.0, 1.0, 0.0, 1.0], "intercept": [0.5, 0.5, 0.5, 0.5]})
    assert best_anchor_shares(rows) == (0.5, 0.25)
    figures = snapshot_figures(rows)[("run", "red", 1)]
    assert figures.shares == {"idle": 0.5, "intercept": 0.5} and figures.panel_share == 0.5  # a tie counts 1/2
    assert (figures.best_max, figures.best_held_out, figures.rating) == (0.5, 0.25, None)  # no env: no rating
    # an anchor that is better everywhere is found by both
    assert best_anchor_shares(_rows({"idle": [0.0, 0.0, 0.0, 0.0], "intercept": [1.0, 0.5, 1.0, 0.5]})) == (1.0, 1.0)
    # equal on the even episodes: the first in name order
    assert best_anchor_shares(_rows({"idle": [0.5, 0.5], "intercept": [0.5, 0.0]})) == (0.75, 0.5)
    assert best_anchor_shares(_rows({"idle": [0.0]})) == (1.0, None)  # one episode: nothing held out
    lines = summarize(rows, None)
    header = next(line for line in lines if "round  grad steps" in line)
    row = next(line for line in lines if line.startswith("      1"))
    labels = ["best anchor (max, biased up)", "best anchor, held out"]
    assert all(label in header for label in labels)
    assert row.endswith("50.0 % [ 50.0,  50.0]   25.0 % [ 25.0,  25.0]")  # the max, then the held-out figure


def test_versus_resamples_run_pairs_of_one_mode_and_seed():
    a = [*_rows({"idle": [1.0, 1.0]}, mode="semi-static"), *_rows({"idle": [1.0, 1.0]}, mode="simultaneous")]
    b = [*_rows({"idle": [0.0, 0.0]}, mode="semi-static"), *_rows({"idle": [1.0, 1.0]}, mode="simultaneous")]
    lines = versus(a, b)
    assert "run pair" in lines[0]
    assert lines[1] == "  v_max 0.05, round   1, vs idle     : +50.0 [ +0.0, +100.0] (2 run pairs)"
    twice = [*b, *[{**r, "key": "another arm"} for r in _rows({"idle": [0.0, 0.0]}, mode="semi-static")]]
    with pytest.raises(CurvesError, match="two runs of mode semi-static and seed 1"):
        versus(a, twice)
