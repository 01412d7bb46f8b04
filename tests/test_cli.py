"""The ``selfplay`` command: its help, one-line refusals of bad input, and every subcommand end to end on a
tiny league (one league run, a tiny grid and its report, a tournament, a replay and the snapshot listing)."""

from __future__ import annotations

import csv
import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from selfplay.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--env", "max_steps=30", "--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[16]",
        "--preset", "learning_starts=10", "--preset", "buffer_size=2000"]


def call(capsys, *argv: str) -> tuple[int, str, str]:
    status = main([str(arg) for arg in argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def snap(run: Path, team: str, r: int) -> Path:
    return run / "snapshots" / team / f"round_{r:03d}.safetensors"


# ----------------------------------------------------------------------------------------------- help
def test_help_lists_every_subcommand_with_its_summary(capsys):
    status, out, err = call(capsys, "--help")
    assert status == 0 and err == ""
    assert out.startswith("usage: selfplay SUBCOMMAND")
    lines = out.splitlines()
    for name, command in COMMANDS.items():
        assert any(line.split() == [name, *command.summary.split()] for line in lines), name
    assert list(COMMANDS) == ["league", "compare", "report", "ratings", "exploit", "curves", "generations", "replay",
                             "snapshots"]


@pytest.mark.parametrize("name", list(COMMANDS))
def test_each_subcommand_prints_its_module_help_under_its_prog(name, capsys):
    status, out, err = call(capsys, name, "--help")
    assert status == 0 and err == ""
    assert out.startswith(f"usage: selfplay {name} ")
    parser = importlib.import_module(COMMANDS[name].module).build_parser()
    flags = {flag for action in parser._actions for flag in action.option_strings}
    assert flags and all(flag in out for flag in flags)  # the module's own flags
    assert parser.description.split()[0] in out
    assert parser.prog.startswith("python -m selfplay.")  # the module keeps its own name


def test_a_subcommand_of_snapshots_keeps_the_prog(capsys):
    status, out, _ = call(capsys, "snapshots", "list", "--help")
    assert status == 0 and out.startswith("usage: selfplay snapshots list ")


def test_the_command_starts_without_torch_and_python_m_selfplay_runs_it():
    code = ("import sys; from selfplay.cli import main; status = main(['--help']); "
            "print(status, sorted(m for m in ('torch', 'stable_baselines3', 'matplotlib') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.stdout.splitlines()[-1] == "0 []", proc.stderr
    proc = subprocess.run([sys.executable, "-m", "selfplay", "reprot"], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") == 1
    assert "'reprot' (did you mean 'report'?)" in proc.stderr


def test_the_console_script_is_declared():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    module, _, function = scripts["selfplay"].partition(":")
    assert getattr(importlib.import_module(module), function) is main


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("argv, named", [
    ([], "missing subcommand"),
    (["leage"], "unknown subcommand 'leage' (did you mean 'league'?)"),
    (["--verbose"], "unknown option '--verbose'"),
    (["league", "--rounds", "x"], "--rounds: invalid int value: 'x'"),
    (["league", "--no-such-flag"], "--no-such-flag"),
    (["league", "--threads", "0"], "--threads"),
    (["league", "--preset", "actor_hidden", "--out", "{tmp}/run"], "'actor_hidden'"),
    (["compare", "--seeds", "a", "--out", "{tmp}/grid"], "'a'"),
    (["report"], "RUNS_DIR"),
    (["report", "{tmp}/missing"], "missing"),
    (["ratings", "{tmp}/missing"], "missing"),
    (["replay", "idle", "idle", "--out", "{tmp}/match.txt"], "match.txt"),
    (["replay", "{tmp}/red.safetensors", "idle", "--out", "{tmp}/match.gif"], "red.safetensors"),
    (["snapshots", "lst"], "'lst'"),
    (["snapshots", "list", "{tmp}/missing"], "missing"),
], ids=lambda value: " ".join(value) if isinstance(value, list) else None)
def test_bad_input_exits_2_with_one_line_naming_it(argv, named, capsys, tmp_path):
    status, out, err = call(capsys, *(arg.format(tmp=tmp_path) for arg in argv))
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and named in err, err
    assert not any(tmp_path.iterdir())  # refused before writing anything


# --------------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def league_run(tmp_path_factory) -> Path:
    """``selfplay league``: a tiny 2-round run."""
    out = tmp_path_factory.mktemp("league") / "run"
    assert main(["league", "--rounds", "2", "--seed", "3", "--out", str(out), *TINY]) == 0
    return out


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """``selfplay compare``: one seed, one obstacle speed, both modes, 2 rounds, with its report."""
    out = tmp_path_factory.mktemp("grid") / "grid"
    assert main(["compare", "--seeds", "1", "--obstacle-speeds", "0.05", "--modes", "semi-static", "simultaneous",
                 "--rounds", "2", "--workers", "2", "--out", str(out), "--quiet", *TINY]) == 0
    return out


@pytest.mark.slow
def test_league_runs(league_run, capsys):
    run = league_run
    with open(run / "rounds.csv", newline="") as handle:
        assert [row["round"] for row in csv.DictReader(handle)] == ["1", "2"]
    assert snap(run, "red", 2).is_file() and snap(run, "blue", 2).is_file()
    # resuming a finished run with the same flags is a no-op that still succeeds
    status, out, _ = call(capsys, "league", "--rounds", "2", "--seed", "3", "--out", run, "--resume", *TINY)
    assert status == 0 and "2 rounds in" in out


@pytest.mark.slow
def test_snapshots_lists_the_run(league_run, capsys):
    run = league_run
    status, out, _ = call(capsys, "snapshots", "list", run)
    assert status == 0
    listed = [line.split("\t") for line in out.splitlines()]
    assert [(team, r) for team, r, _ in listed] == [("blue", "1"), ("blue", "2"), ("red", "1"), ("red", "2")]
    assert all(Path(path).is_file() for _, _, path in listed)


@pytest.mark.slow
def test_ratings_rates_the_snapshots(league_run, tmp_path, capsys):
    run = league_run
    status, out, _ = call(capsys, "ratings", run, "--rounds", "1", "2", "--scripted", "idle", "--episodes", "1",
                          "--no-plots", "--out", tmp_path / "ratings")
    assert status == 0 and "players" in out
    with open(tmp_path / "ratings" / "ratings.csv", newline="") as handle:
        players = {row["player"] for row in csv.DictReader(handle)}
    assert {f"{run.name}/{team}/r{r:03d}" for team in ("red", "blue") for r in (1, 2)} | {"idle"} <= players


@pytest.mark.slow
def test_replay_writes_a_gif(league_run, tmp_path, capsys):
    run = league_run
    gif = tmp_path / "match.gif"
    status, out, _ = call(capsys, "replay", snap(run, "red", 2), snap(run, "blue", 1), "--out", gif,
                          "--every", "10")
    assert status == 0 and out.startswith(f"wrote {gif}")
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")


@pytest.mark.slow
def test_compare_runs_the_grid_and_reports_it(grid):
    assert sorted(p.name for p in grid.iterdir() if (p / "rounds.csv").is_file()) == [
        "semi-static_maddpg_v0.05_seed1", "simultaneous_maddpg_v0.05_seed1"]
    assert "## Obstacle max speed 0.05 m/s — MADDPG vs S-MADDPG" in (grid / "report.md").read_text()


@pytest.mark.slow
def test_report_on_the_grid(grid, tmp_path, capsys):
    out = tmp_path / "report"
    status, printed, _ = call(capsys, "report", grid, "--out", out)
    assert status == 0 and printed.strip() == str(out / "report.md")
    assert "## Obstacle max speed 0.05 m/s — MADDPG vs S-MADDPG" in (out / "report.md").read_text()
    for name in ("report_tables.csv", "claims.csv"):  # the grid's own report has the same numbers
        assert (out / name).read_text() == (grid / name).read_text()
