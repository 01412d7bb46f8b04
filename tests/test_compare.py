"""The grid runner: a tiny grid end to end on local processes and on a real local Ray instance; resume,
no redo, failures reported while the other runs complete, report and figures that match the run dirs."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from selfplay.analysis import compare
from selfplay.league import DivergenceError, LeagueConfig
from selfplay.league.metrics import read_rounds, summarize
from selfplay.analysis.replay import episode_seed, record_match
from selfplay.analysis.report import METRICS

SEEDS = (2, 3)
MODES = ("semi-static", "simultaneous")
TINY = ["--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[32]",
        "--preset", "learning_starts=10", "--preset", "buffer_size=5000"]
GRID = ["--seeds", *map(str, SEEDS), "--obstacle-speeds", "0.05", "--modes", *MODES, *TINY]
TINY_ENV = {"max_steps": 40}
TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}


def names():
    return [f"{mode}_maddpg_v0.05_seed{seed}" for mode in MODES for seed in SEEDS]


def csv_rows(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def without_times(rows):
    return [{k: v for k, v in r.items() if k not in ("train_seconds", "eval_seconds")} for r in rows]


def mtimes(out: Path) -> dict[str, int]:
    """Modification times of every file of every run directory."""
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for name in names()
            for p in (out / name).rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    """The grid run locally in two invocations: 2 rounds, then resumed to 3."""
    out = tmp_path_factory.mktemp("grid") / "out"
    assert compare.main([*GRID, "--rounds", "2", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    first = {name: csv_rows(out / name / "rounds.csv") for name in names()}
    first_status = json.loads((out / "compare.json").read_text())["runs"]
    assert compare.main([*GRID, "--rounds", "3", "--workers", "2", "--out", str(out), "--quiet"]) == 0
    return out, first, first_status


@pytest.mark.slow
def test_local_grid_runs_and_resumes(local_grid):
    out, first, first_status = local_grid
    assert sorted(r["status"] for r in first_status) == ["done"] * 4
    assert not any(r["resumed"] for r in first_status)
    runs = json.loads((out / "compare.json").read_text())["runs"]
    assert sorted(r["run_name"] for r in runs) == sorted(names())
    assert all(r["status"] == "done" and r["resumed"] and r["rounds"] == 3 for r in runs)
    assert all(r["pid"] != os.getpid() for r in runs)  # ran in worker processes
    assert json.loads((out / "failures.json").read_text()) == []
    for name in names():
        rows = csv_rows(out / name / "rounds.csv")
        assert [r["round"] for r in rows] == ["1", "2", "3"]
        assert rows[:2] == first[name]  # the resumed run kept its first rounds
        assert (out / name / "checkpoint" / "LATEST").read_text().strip() == "round_003"
        config = json.loads((out / name / "config.json").read_text())
        assert config["env_resolved"]["max_steps"] == 40 and config["preset_resolved"]["actor_hidden"] == [16]


def test_report_and_figures_match_the_run_directories(local_grid):
    out, _, _ = local_grid
    for name in ("report.md", "report_tables.csv", "claims.csv", "fig_reward_difference_speed0.05.png",
                 "fig3_trajectories_speed0.05_semi-static.png", "fig3_trajectories_speed0.05_simultaneous.png"):
        assert (out / name).is_file(), name
    for png in out.glob("*.png"):
        with Image.open(png) as image:
            assert image.format == "PNG" and image.size[0] > 200 and image.size[1] > 200

    summaries = {}
    for name in names():
        rows = read_rounds(out / name / "rounds.csv")
        summaries[name] = (rows, summarize(rows))
    table = csv_rows(out / "report_tables.csv")
    label_mode = {"MADDPG": "simultaneous", "S-MADDPG": "semi-static"}
    seen = set()
    for row in table:
        name = f"{label_mode[row['algorithm']]}_maddpg_v{row['obstacle_speed']}_seed{row['seed']}"
        rows, summary = summaries[name]
        seen.add(name)
        getter = {m: g for m, g, _ in METRICS}[row["metric"]]
        expected = getter(summary)
        if expected is None:
            assert row["ours"] == ""
        else:
            assert float(row["ours"]) == pytest.approx(expected, rel=1e-12, abs=1e-12), (name, row["metric"])
        # a few recomputed by hand from rounds.csv
        direct = {
            "rounds": len(rows),
            "r_wins_all": sum(r["winner"] == "red" for r in rows),
            "b_wins_all": sum(r["winner"] == "blue" for r in rows),
            "conv_all": sum(a["winner"] != b["winner"] for a, b in zip(rows, rows[1:])),
            "optimal_reward": max(max(r["red_reward"], r["blue_reward"]) for r in rows),
            "avg_reward_diff_all": sum(abs(r["red_reward"] - r["blue_reward"]) for r in rows) / len(rows),
            "avg_train_time_s": sum(r["train_seconds"] for r in rows) / len(rows),
        }
        if row["metric"] in direct:
            assert float(row["ours"]) == pytest.approx(direct[row["metric"]], rel=1e-9)
    assert seen == set(names())
    assert "S-MADDPG" in (out / "report.md").read_text() and "Figure 3" in (out / "report.md").read_text()

    # Figure 3: first seed of each group, final round, and the episode it shows replays to its numbers
    figures = json.loads((out / "figure3.json").read_text())
    assert sorted(f["figure"] for f in figures) == ["fig3_trajectories_speed0.05_semi-static.png",
                                                    "fig3_trajectories_speed0.05_simultaneous.png"]
    for fig in figures:
        assert fig["seed"] == SEEDS[0] and fig["round"] == 3 and fig["episode_seed"] == episode_seed(SEEDS[0])
        run = out / f"{fig['mode']}_maddpg_v0.05_seed{SEEDS[0]}"
        assert Path(fig["red_snapshot"]) == run / "snapshots" / "red" / "round_003.safetensors"
        env = json.loads((run / "config.json").read_text())["env_resolved"]
        again = record_match(fig["red_snapshot"], fig["blue_snapshot"], env, seed=fig["episode_seed"])
        assert again["rewards"] == fig["rewards"] and again["winner"] == fig["winner"]
        assert fig["teams"]["red"]["destroyed"] == again["blue_kills"]
        assert fig["teams"]["blue"]["reached"] == again["blue_arrivals"]


@pytest.mark.slow
def test_a_finished_grid_is_not_redone(local_grid, capsys):
    out, _, _ = local_grid
    before = mtimes(out)
    assert compare.main([*GRID, "--rounds", "3", "--workers", "2", "--out", str(out)]) == 0
    assert mtimes(out) == before
    runs = json.loads((out / "compare.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["skipped"] * 4
    assert "0 ran, 4 already finished, 0 failed" in capsys.readouterr().out


def corrupt_cell(out: Path, mode: str, seed: int) -> str:
    """A partly finished run whose checkpoint folder has vanished: resuming it fails inside the worker."""
    config = LeagueConfig(mode=mode, seed=seed, obstacle_speed=0.05, rounds=3, env=dict(TINY_ENV),
                          preset_overrides=dict(TINY_PRESET), quiet=True)
    run = out / config.run_name
    (run / "checkpoint").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(config.to_dict()))
    (run / "checkpoint" / "LATEST").write_text("round_002")
    return config.run_name


@pytest.mark.slow
def test_ray_grid_reports_a_failing_run_and_completes_the_others(ray_session, local_grid, tmp_path, capsys):
    out = tmp_path / "ray"
    bad = corrupt_cell(out, "simultaneous", SEEDS[1])
    rc = compare.main([*GRID, "--rounds", "3", "--backend", "ray", "--out", str(out)])
    assert rc == 1
    captured = capsys.readouterr()
    assert f"failed: {bad}: FAILED" in captured.err
    failures = json.loads((out / "failures.json").read_text())
    assert [f["run_name"] for f in failures] == [bad]
    assert failures[0]["error_type"] == "FileNotFoundError" and "state.json" in failures[0]["traceback"]
    runs = {r["run_name"]: r for r in json.loads((out / "compare.json").read_text())["runs"]}
    local_out = local_grid[0]
    for name in names():
        if name == bad:
            assert runs[name]["status"] == "failed"
            continue
        assert runs[name]["status"] == "done" and runs[name]["rounds"] == 3
        assert runs[name]["pid"] != os.getpid()  # ran in a Ray worker
        # the same runs as the local grid (which ran 2 rounds, then resumed): identical outcomes
        assert without_times(csv_rows(out / name / "rounds.csv")) == \
            without_times(csv_rows(local_out / name / "rounds.csv"))
    report = (out / "report.md").read_text()
    assert "## Failed runs" in report and bad in report
    table = csv_rows(out / "report_tables.csv")
    assert len({(r["algorithm"], r["seed"]) for r in table}) == 3
    assert (out / "fig3_trajectories_speed0.05_simultaneous.png").is_file()  # from seed 2, which ran


@pytest.mark.slow
def test_local_failure_is_reported_and_others_go_on(tmp_path, capsys):
    out = tmp_path / "local"
    bad = corrupt_cell(out, "semi-static", SEEDS[0])
    rc = compare.main(["--seeds", str(SEEDS[0]), "--obstacle-speeds", "0.05", "--modes", *MODES, *TINY,
                       "--rounds", "3", "--workers", "2", "--out", str(out)])
    assert rc == 1
    failures = json.loads((out / "failures.json").read_text())
    assert [f["run_name"] for f in failures] == [bad]
    good = f"simultaneous_maddpg_v0.05_seed{SEEDS[0]}"
    assert len(csv_rows(out / good / "rounds.csv")) == 3
    assert "1 ran, 0 already finished, 1 failed" in capsys.readouterr().out


def test_run_one_reports_divergence(monkeypatch, tmp_path):
    def diverge(*args, **kwargs):
        raise DivergenceError("training diverged: the red team's policy holds NaN")

    monkeypatch.setattr(compare, "run_league", diverge)
    config = LeagueConfig(seed=1, rounds=2, env=dict(TINY_ENV), preset_overrides=dict(TINY_PRESET), quiet=True)
    record = compare.run_one(config, str(tmp_path / "run"))
    assert record["status"] == "failed" and record["error_type"] == "DivergenceError"
    assert "NaN" in record["error"] and record["rounds"] == 0


@pytest.mark.parametrize("bad", [
    ["--modes", "bogus"],
    ["--algo", "ppo"],
    ["--env", "nokey=1"],
    ["--env", "obstacle_max_speed=0.1"],
    ["--preset", "actor_hidden=[0]"],
    ["--preset", "nofield=1"],
    ["--seeds", "x"],
    ["--seeds", "-1"],
    ["--obstacle-speeds", "nan"],
    ["--rounds", "0"],
    ["--backend", "spark"],
    ["--address", "auto"],
    ["--workers", "0"],
    ["--n-envs", "0"],
    ["--training", "zero_sum=maybe"],
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, bad):
    out = tmp_path / "out"
    assert compare.main([*GRID, "--rounds", "2", "--out", str(out), *bad]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err
    assert not out.exists()


def test_a_run_directory_of_another_config_is_refused(local_grid, capsys):
    out, _, _ = local_grid
    before = mtimes(out)
    report = (out / "report.md").stat().st_mtime_ns
    # max_steps is not in the run name: the run directories exist but hold another scenario
    argv = [*GRID, "--rounds", "3", "--out", str(out), "--env", "max_steps=41"]
    assert compare.main(argv) == 2
    assert "differs" in capsys.readouterr().err
    assert mtimes(out) == before and (out / "report.md").stat().st_mtime_ns == report


def test_plan_grid_states(tmp_path):
    configs = compare.grid_configs([1, 1, 2], [0.05], ["semi-static"], rounds=2, env=dict(TINY_ENV),
                                   preset_overrides=dict(TINY_PRESET), quiet=True)
    assert [c.seed for c in configs] == [1, 2]  # a seed listed twice runs once
    assert [p.state for p in compare.plan_grid(configs, tmp_path)] == ["new", "new"]
    assert not any(tmp_path.iterdir())
    assert math.isclose(configs[0].obstacle_speed, 0.05)


def test_n_envs_reaches_every_run_of_the_grid():
    args = compare.build_parser().parse_args(["--seeds", "2", "3", "--n-envs", "4", *TINY])
    assert {c.n_envs for c in compare.configs_from_args(args)} == {4}
    plain = compare.configs_from_args(compare.build_parser().parse_args(["--seeds", "2", *TINY]))
    assert {c.n_envs for c in plain} == {1}


@pytest.mark.slow
def test_equal_compute_gives_semi_static_the_gradient_steps_of_simultaneous(tmp_path):
    args = compare.build_parser().parse_args(["--seeds", "2", "--obstacle-speeds", "0.05", "--rounds", "4",
                                              "--episodes-per-round", "1", "--equal-compute", *TINY])
    configs = {c.mode: c for c in compare.configs_from_args(args)}
    assert configs["semi-static"].episodes_per_round == 2 and configs["simultaneous"].episodes_per_round == 1
    plain = compare.configs_from_args(compare.build_parser().parse_args(["--seeds", "2", *TINY]))
    assert {c.episodes_per_round for c in plain} == {1}
    steps = {}
    for mode, config in configs.items():
        from selfplay.league import run_league

        rows = run_league(config, tmp_path / mode)
        # rounds after the first where one team trained (semi-static) or both (simultaneous)
        steps[mode] = [(r["gradient_steps"], r["env_steps"]) for r in rows[1:] if "+" not in r["trained"]
                       or mode == "simultaneous"]
    assert steps["semi-static"] and steps["simultaneous"]
    # 40-step episodes: two of the loser's against one per team, the same env steps a round, and the same
    # gradient steps up to SB3's train_freq rounding at the end of each learn() call (measured: 15 against 14)
    assert {e for _, e in steps["semi-static"]} == {e for _, e in steps["simultaneous"]} == {80}
    semi, simul = (sum(s for s, _ in steps[m]) / len(steps[m]) for m in ("semi-static", "simultaneous"))
    assert simul > 0 and abs(semi - simul) <= 2


def test_training_settings_reach_every_run_of_the_grid():
    args = compare.build_parser().parse_args(["--seeds", "2", "3", "--training", "zero_sum=false", *TINY])
    assert {c.training().zero_sum for c in compare.configs_from_args(args)} == {False}
    default = compare.build_parser().parse_args(["--seeds", "2", *TINY])
    assert {c.training().zero_sum for c in compare.configs_from_args(default)} == {True}


def test_longest_first_orders_runs_by_the_work_left(tmp_path):
    configs = compare.grid_configs([1, 2], [0.05], list(MODES), rounds=10, env=dict(TINY_ENV),
                                   preset_overrides=dict(TINY_PRESET), quiet=True)
    plan = compare.plan_grid(configs, tmp_path)
    assert [p.config.mode for p in plan] == ["semi-static", "semi-static", "simultaneous", "simultaneous"]
    ordered = compare.longest_first(plan)
    # simultaneous rounds train two teams: those runs go first, each mode in the plan's order
    assert [p.config.run_name for p in ordered] == [plan[2].config.run_name, plan[3].config.run_name,
                                                    plan[0].config.run_name, plan[1].config.run_name]
    # a resumed simultaneous run with one round left comes after the fresh semi-static ones
    (plan[2].run_dir / "checkpoint").mkdir(parents=True)
    (plan[2].run_dir / "checkpoint" / "LATEST").write_text("round_009")
    resumed = compare.GridRun(plan[2].config, plan[2].run_dir, "resume")
    assert compare.expected_cost(resumed) == 1 * (2 + 1)
    assert compare.expected_cost(plan[0]) == 10 * (1 + 1)
    assert compare.longest_first([resumed, plan[0], plan[1]])[-1] is resumed


@pytest.mark.slow
def test_the_local_backend_starts_the_longest_runs_first(tmp_path):
    out = tmp_path / "out"
    seen: list[str] = []
    configs = compare.grid_configs([2], [0.05], list(MODES), rounds=1, env=dict(TINY_ENV),
                                   preset_overrides=dict(TINY_PRESET), quiet=True)
    records = compare.run_grid(compare.plan_grid(configs, out), workers=1,
                               report=lambda record: seen.append(record["run_name"]))
    assert seen == ["simultaneous_maddpg_v0.05_seed2", "semi-static_maddpg_v0.05_seed2"]  # one worker: in turn
    assert [r["run_name"] for r in records] == ["semi-static_maddpg_v0.05_seed2", "simultaneous_maddpg_v0.05_seed2"]
    assert all(r["status"] == "done" for r in records)


@pytest.mark.slow
def test_the_grid_plays_the_modes_head_to_head_and_reports_it(local_grid):
    from selfplay.analysis.head_to_head import read_head_to_head, summarize

    out = local_grid[0]
    rows = read_head_to_head(out / "head_to_head.csv")
    # 2 semi-static runs x 2 simultaneous runs x 2 seats x 2 episodes, at the last round both have
    assert len(rows) == 16 and {r["round"] for r in rows} == {3}
    assert {r["semi_static_seat"] for r in rows} == {"red", "blue"}
    assert len({r["seed"] for r in rows}) == 2  # the same seeds for every pairing
    (cell,) = summarize(rows)
    # every run pair's mean over its seats and episodes, from the rows themselves
    semis = sorted({r["semi_static_run"] for r in rows})
    simuls = sorted({r["simultaneous_run"] for r in rows})

    def pair_means(value):
        return np.array([[np.mean([value(r) for r in rows if (r["semi_static_run"], r["simultaneous_run"]) == (s, m)])
                          for m in simuls] for s in semis])

    shares = pair_means(lambda r: r["outcome"])
    margins = pair_means(lambda r: r["semi_static_reward"] - r["simultaneous_reward"])
    np.testing.assert_array_equal(cell.pair_shares, shares)
    # 2 x 2 runs: a resample of both sets is one of 16 equally likely picks, and the lowest (highest) mean, one pair
    # repeated, comes up 1 time in 16, more than the 2.5 % tail: the 95 % interval spans the pair means' range
    for interval, means in ((cell.win_share, shares), (cell.margin, margins)):
        assert interval == pytest.approx((means.mean(), means.min(), means.max()), rel=1e-9, abs=1e-12)
    text = (out / "report.md").read_text()
    assert "## Head to head" in text and (out / "head_to_head_speed0.05.png").is_file()


def test_the_head_to_head_interval_resamples_runs_not_episodes():
    from selfplay.analysis.head_to_head import summarize

    def rows(outcomes):  # outcomes[semi][simul]: every episode of that run pair
        return [{"obstacle_speed": 0.05, "algorithm": "maddpg", "round": 9, "semi_static_run": f"s{i}",
                 "simultaneous_run": f"m{j}", "semi_static_seat": seat, "episode": k, "seed": k,
                 "semi_static_reward": outcome, "simultaneous_reward": 0.0, "outcome": outcome}
                for i, row in enumerate(outcomes) for j, outcome in enumerate(row) for seat in ("red", "blue")
                for k in range(3)]

    (all_won,) = summarize(rows([[1.0, 1.0], [1.0, 1.0]]))
    assert all_won.win_share == (1.0, 1.0, 1.0)
    # one semi-static run always wins, the other always loses: many episodes, but only two runs' worth of evidence
    (split,) = summarize(rows([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]))
    assert split.win_share[0] == 0.5 and split.win_share[1] == 0.0 and split.win_share[2] == 1.0


def test_the_head_to_head_table_keeps_every_cell_before_its_pictures(tmp_path):
    from selfplay.analysis.head_to_head import render, summarize

    rows = [{"obstacle_speed": speed, "algorithm": "maddpg", "round": 9, "semi_static_run": f"s{i}",
             "simultaneous_run": f"m{j}", "semi_static_seat": seat, "episode": 0, "seed": 0,
             "semi_static_reward": float(i), "simultaneous_reward": float(j), "outcome": 0.5}
            for speed in (0.05, 0.1) for i in range(2) for j in range(2) for seat in ("red", "blue")]
    md, pictures = render(summarize(rows), tmp_path)
    table = [i for i, line in enumerate(md) if line.startswith("|")]
    assert len(table) == 4 and table == list(range(table[0], table[0] + 4))  # header, rule, two cells: one table
    assert len(pictures) == 2 and all(line.startswith("![") for line in md[table[-1] + 1:] if line)


@pytest.mark.slow
def test_a_mode_flying_a_stronger_team_wins_the_head_to_head(tmp_path, monkeypatch):
    from types import SimpleNamespace

    import selfplay.teamview.opponents as opponents
    from selfplay.analysis.head_to_head import play_head_to_head, summarize

    def run(mode, seed):
        path = tmp_path / f"{mode}_seed{seed}"
        return SimpleNamespace(path=path, mode=mode, seed=seed, obstacle_speed=0.05, algo="maddpg", is_uav=True,
                               scenario="uav_confrontation_v0", rows=[{}] * 3, config={"eval_noise_used": 0.1})

    runs = [run("semi-static", 1), run("semi-static", 2), run("simultaneous", 1), run("simultaneous", 2)]
    # every semi-static snapshot replaced by the scripted interceptor, every simultaneous one by random actions
    monkeypatch.setattr(opponents, "load_snapshot",
                        lambda path, team, round: "intercept" if "semi-static" in str(path) else "random")
    rows = play_head_to_head(runs, tmp_path, episodes=3)
    assert len(rows) == 2 * 2 * 2 * 3
    assert sum(r["semi_static_seat"] == "red" for r in rows) == sum(r["semi_static_seat"] == "blue" for r in rows)
    (cell,) = summarize(rows)
    assert cell.win_share[0] > 0.6 and cell.margin[0] > 0
