"""End-to-end report on tiny synthetic run directories: files, numbers, paper matching, claims, CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from selfplay.league.metrics import ROUNDS_COLUMNS, read_rounds, summarize
from selfplay.analysis.report import (
    CLAIM_COLUMNS,
    METRICS,
    compute_report,
    evaluate_claim,
    load_paper_table,
    main,
    render_report,
    write_report,
)

ROOT = Path(__file__).resolve().parents[1]
PAPER_CSV = ROOT / "selfplay" / "data" / "paper_tables.csv"


def make_run(root: Path, speed: float, mode: str, seed: int, rewards, train_seconds, algo="maddpg") -> Path:
    """A run directory with a hand-made rounds.csv; ``rewards`` = [(red, blue), ...]."""
    path = root / f"speed{speed}" / mode / f"seed{seed}"
    path.mkdir(parents=True)
    config = {"mode": mode, "algo": algo, "seed": seed, "obstacle_speed": speed, "rounds": len(rewards),
              "env": {"obstacle_max_speed": speed}}
    (path / "config.json").write_text(json.dumps(config))
    lines = [",".join(ROUNDS_COLUMNS)]
    for number, ((red, blue), train) in enumerate(zip(rewards, train_seconds), start=1):
        winner = "red" if red > blue else "blue" if blue > red else "tie"
        trained = "red+blue" if mode == "simultaneous" or number == 1 else "red"
        lines.append(f"{number},{red},{blue},{winner},{trained},{train},0.25,{100 * number},{20 * number},"
                     f"1,0,2,1")
    (path / "rounds.csv").write_text("\n".join(lines) + "\n")
    # a stale, wrong summary.json: the report must not trust it
    (path / "summary.json").write_text(json.dumps({"all": {"r_wins": 999}, "late": {}, "rounds": 999}))
    return path


# (speed, mode, seed) -> rewards per round and train seconds per round; semi-static trains less
GRID = {
    (0.05, "simultaneous", 1): ([(-700.0, -650.0), (-600.0, -640.0), (-500.0, -500.0)], [20.0, 22.0, 24.0]),
    (0.05, "semi-static", 1): ([(-680.0, -700.0), (-620.0, -610.0), (-630.0, -640.0)], [10.0, 11.0, 12.0]),
    (0.05, "simultaneous", 4): ([(-710.0, -600.0), (-690.0, -695.0), (-640.0, -660.0)], [30.0, 30.0, 30.0]),
    (0.05, "semi-static", 4): ([(-650.0, -655.0), (-600.0, -590.0), (-580.0, -585.0)], [14.0, 16.0, 15.0]),
}


@pytest.fixture()
def grid(tmp_path):
    runs = tmp_path / "runs"
    for (speed, mode, seed), (rewards, train) in GRID.items():
        make_run(runs, speed, mode, seed, rewards, train)
    return runs


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def test_report_end_to_end(grid, tmp_path):
    out = tmp_path / "out"
    result = write_report(grid, out)
    for key in ("report_md", "report_tables_csv", "claims_csv"):
        assert Path(result[key]).is_file() and Path(result[key]).parent == out
    fig = out / "fig_reward_difference_speed0.05.png"
    assert result["figures"] == [str(fig)]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 5000
    assert len(result["runs"]) == 4 and result["skipped"] == []

    # every number in report_tables.csv matches a recomputation from the run directory's rounds.csv
    rows = read_csv(out / "report_tables.csv")
    assert list(rows[0]) == ["obstacle_speed", "algorithm", "seed", "metric", "ours", "paper"]
    assert len(rows) == 4 * len(METRICS)
    getters = {name: getter for name, getter, _ in METRICS}
    paper = load_paper_table(PAPER_CSV)
    for row in rows:
        mode = "semi-static" if row["algorithm"] == "S-MADDPG" else "simultaneous"
        assert row["algorithm"] in ("MADDPG", "S-MADDPG") and row["obstacle_speed"] == "0.05"
        summary = summarize(read_rounds(grid / "speed0.05" / mode / f"seed{row['seed']}" / "rounds.csv"))
        expected = getters[row["metric"]](summary)
        if expected is None:
            assert row["ours"] == ""
        else:
            assert float(row["ours"]) == pytest.approx(expected, rel=1e-12)
    ours = {(r["algorithm"], r["seed"], r["metric"]): r for r in rows}
    # hand-checked values of the grid
    assert ours[("MADDPG", "1", "r_wins_all")]["ours"] == "1"
    assert ours[("MADDPG", "1", "ties_all")]["ours"] == "1"
    assert ours[("MADDPG", "1", "conv_all")]["ours"] == "2"  # blue, red, tie
    assert ours[("MADDPG", "1", "conv_late")]["ours"] == "1"  # window 2..3: red -> tie
    assert float(ours[("MADDPG", "1", "avg_reward_diff_all")]["ours"]) == pytest.approx((50 + 40 + 0) / 3)
    assert float(ours[("S-MADDPG", "4", "optimal_reward")]["ours"]) == -580.0
    assert float(ours[("S-MADDPG", "1", "avg_train_time_s")]["ours"]) == pytest.approx(11.0)
    assert ours[("MADDPG", "4", "rounds")]["ours"] == "3"

    # the paper's numbers for seeds 1 and 4 at speed 0.05 sit beside ours
    for (algorithm, seed), column, metric in ((("MADDPG", 1), "r_wins_1_100", "r_wins_all"),
                                              (("S-MADDPG", 4), "conv_61_100", "conv_late"),
                                              (("MADDPG", 4), "avg_reward_diff_1_100", "avg_reward_diff_all"),
                                              (("S-MADDPG", 1), "avg_train_time_s", "avg_train_time_s")):
        assert float(ours[(algorithm, str(seed), metric)]["paper"]) == paper[(0.05, algorithm, seed)][column]
    assert ours[("MADDPG", "1", "r_wins_all")]["paper"] == "56.0"
    assert ours[("S-MADDPG", "4", "optimal_reward")]["paper"] == "-606.71"
    assert ours[("MADDPG", "1", "ties_all")]["paper"] == ""

    md = (out / "report.md").read_text()
    assert "Obstacle max speed 0.05 m/s" in md
    assert "R/B wins 1–3 MADDPG" in md and "Conversions 2–3 S-MADDPG" in md  # windows by actual bounds
    assert "1/1/1 (56/44)" in md  # MADDPG seed 1: ours R/B/ties, paper R/B
    assert "21.34 s" in md and "-606.71" in md and fig.name in md
    assert "supported" in md
    assert "Learner of every run: `maddpg`, the bare actor over the flow field, the team's own training reward." in md


@pytest.mark.slow
def test_computing_writes_nothing_and_rendering_writes_the_report(grid, tmp_path):
    before = sorted(grid.rglob("*"))
    data = compute_report(grid)
    assert sorted(grid.rglob("*")) == before
    [section] = data.paper_sections
    assert (section.speed, section.algo, section.seeds, section.rows) == (0.05, "maddpg", [1, 4], [1, 4, None])
    ours, paper = section.cells[("semi-static", 1)]["avg_train_time_s"]
    assert ours == pytest.approx(11.0) and paper == pytest.approx(load_paper_table()[(0.05, "S-MADDPG", 1)]
                                                                   ["avg_train_time_s"])
    mean = section.cells[("semi-static", None)]["avg_train_time_s"][0]
    assert mean == pytest.approx((11.0 + 15.0) / 2)
    assert [record["claim"] for record in section.claims] == [
        "conversion_share", "training_time", "reward_diff_all", "reward_diff_late", "optimal_reward"]
    assert section.curves[(4, "simultaneous")].diffs == [110.0, 5.0, 20.0]
    rendered = render_report(data, tmp_path / "rendered")
    written = write_report(grid, tmp_path / "written")
    for key in ("report_md", "report_tables_csv", "claims_csv"):
        assert Path(rendered[key]).read_bytes() == Path(written[key]).read_bytes()
    assert rendered["claims"] == written["claims"] == section.claims


def test_the_report_names_each_learner(grid, tmp_path):
    from selfplay.analysis.report import learner_label

    config_path = grid / "speed0.05" / "semi-static" / "seed1" / "config.json"
    config = json.loads(config_path.read_text())
    config.update(training_resolved={"action_prior": "intercept", "action_prior_scale": 0.25, "zero_sum": True},
                  episodes_per_round=10)
    config_path.write_text(json.dumps(config))
    prior = ("`maddpg`, a residual over the `intercept` prior at scale 0.25, zero-sum training reward, 10 training "
             "episodes a round")
    assert learner_label(config) == prior
    md = (tmp_path / "out" / "report.md")
    write_report(grid, md.parent)
    assert f"Learners: `maddpg`, the bare actor over the flow field, the team's own training reward (3 runs); " \
           f"{prior} (1 run)." in md.read_text()


def test_claims(grid, tmp_path):
    result = write_report(grid, tmp_path / "out")
    claims = {c["claim"]: c for c in result["claims"]}
    assert set(claims) == {"conversion_share", "training_time", "reward_diff_all", "reward_diff_late",
                           "optimal_reward"}
    rows = read_csv(tmp_path / "out" / "claims.csv")
    assert list(rows[0]) == list(CLAIM_COLUMNS) and len(rows) == 5

    # training time: per-seed (S - M)/|M| = (11 - 22)/22 = -50 %, (15 - 30)/30 = -50 %: supported, CI a point
    time = claims["training_time"]
    assert time["paired"] and time["n_seeds"] == 2
    assert time["estimate"] == pytest.approx(-50.0)
    assert time["ci_low"] == pytest.approx(-50.0) and time["ci_high"] == pytest.approx(-50.0)
    assert time["verdict"] == "supported"
    assert time["paper_value"] == -40.43 and time["paper_from_tables"] == pytest.approx(-40.4277, abs=1e-3)
    assert time["ci_contains_paper"] is False

    # optimal reward: M = -500, -600; S = -610, -580 -> (S - M)/|M| = -22 %, +3.33 %: inconclusive
    opt = claims["optimal_reward"]
    assert opt["estimate"] == pytest.approx(((-610 + 500) / 500 + (-580 + 600) / 600) / 2 * 100)
    assert opt["verdict"] == "inconclusive (CI includes both directions)"
    assert opt["paper_value"] == 8.43 and opt["paper_from_tables"] == pytest.approx(8.4322, abs=1e-3)

    share = claims["conversion_share"]
    assert share["unit"] == "pp"
    assert share["paper_s_value"] == pytest.approx(43.1649, abs=1e-3)
    assert share["paper_m_value"] == pytest.approx(35.5683, abs=1e-3)
    assert claims["reward_diff_late"]["paper_from_tables"] == pytest.approx(-46.6137, abs=1e-3)
    csv_time = next(r for r in rows if r["claim"] == "training_time")
    assert csv_time["verdict"] == "supported" and float(csv_time["estimate"]) == pytest.approx(-50.0)


def test_evaluate_claim_modes():
    s = {1: 10.0, 2: 12.0, 3: 9.0}
    m = {1: 20.0, 2: 22.0, 3: 21.0}
    paired = evaluate_claim(s, m, "relative", -1)
    assert paired["paired"] and paired["verdict"] == "supported"
    assert paired["estimate"] == pytest.approx(100 * ((10 - 20) / 20 + (12 - 22) / 22 + (9 - 21) / 21) / 3)
    wrong_way = evaluate_claim(m, s, "relative", -1)
    assert wrong_way["verdict"] == "not supported"
    unpaired = evaluate_claim({1: 10.0, 2: 12.0}, {3: 20.0, 4: 22.0}, "relative", -1)
    assert not unpaired["paired"] and unpaired["estimate"] == pytest.approx(100 * (11 - 21) / 21)
    assert unpaired["ci_low"] <= unpaired["estimate"] <= unpaired["ci_high"] < 0
    welch = evaluate_claim({1: 0.5, 2: 0.6}, {3: 0.2, 4: 0.3}, "difference", +1)
    assert welch["estimate"] == pytest.approx(30.0) and not welch["paired"]
    few = evaluate_claim({1: 0.5}, {1: 0.4}, "difference", +1)
    assert few["verdict"] == "inconclusive (too few seeds)" and few["estimate"] == pytest.approx(10.0)
    assert evaluate_claim({1: None, 2: 0.3}, {1: 0.1, 2: 0.2}, "difference", +1)["n_seeds"] == 1


def test_seed_without_paper_numbers_and_skips(tmp_path):
    runs = tmp_path / "runs"
    make_run(runs, 0.05, "semi-static", 2, [(-1.0, -2.0), (-3.0, -1.0)], [1.0, 1.0])
    make_run(runs, 0.05, "simultaneous", 2, [(-1.0, -2.0), (-3.0, -1.0)], [2.0, 2.0])
    make_run(runs, 0.3, "simultaneous", 1, [(-1.0, -2.0)], [2.0])  # a speed the paper lacks
    broken = runs / "broken"
    broken.mkdir()
    (broken / "config.json").write_text("{not json")
    (broken / "rounds.csv").write_text(",".join(ROUNDS_COLUMNS) + "\n")
    result = write_report(runs)  # default out = runs dir
    assert Path(result["report_md"]).parent == runs
    assert len(result["runs"]) == 3 and len(result["skipped"]) == 1 and "broken" in result["skipped"][0]
    rows = read_csv(runs / "report_tables.csv")
    assert all(r["paper"] == "" for r in rows if r["metric"] != "rounds")
    md = (runs / "report.md").read_text()
    assert "(—)" in md and "Skipped folders" in md
    assert (runs / "fig_reward_difference_speed0.3.png").is_file()
    claims = [c for c in result["claims"] if c["obstacle_speed"] == 0.05]
    assert all(c["verdict"] == "inconclusive (too few seeds)" for c in claims)


def test_figure3_callback_and_no_pyplot_figures(grid, tmp_path):
    calls = []

    def callback(grouped, out_dir):
        calls.append((grouped, out_dir))
        path = out_dir / "fig3.png"
        path.write_bytes(b"x")
        return [path]

    result = write_report(grid, tmp_path / "out", figure3_callback=callback)
    (grouped, out_dir), = calls
    assert out_dir == tmp_path / "out"
    assert set(grouped) == {(0.05, "simultaneous"), (0.05, "semi-static")}
    assert grouped[(0.05, "semi-static")] == [grid / "speed0.05" / "semi-static" / "seed1",
                                              grid / "speed0.05" / "semi-static" / "seed4"]
    assert result["figure3"] == [str(tmp_path / "out" / "fig3.png")]
    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


def test_cli(grid, tmp_path, capsys):
    assert main([str(grid), "--out", str(tmp_path / "cli")]) == 0
    assert (tmp_path / "cli" / "report.md").is_file()
    assert main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty)]) == 2


@pytest.mark.slow
def test_cli_module_bad_dir(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "selfplay.analysis.report", str(tmp_path / "nope")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "error" in proc.stderr
