"""The league's ``--threads``: torch's threads for the run, recorded in config.json, not part of the run's
identity, and not changing its numbers (here with small networks; BENCHMARKS.md checks the paper preset)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch as th

from selfplay.analysis import compare
from selfplay.league import main

TIMING = ("train_seconds", "eval_seconds")
TINY = ["--env", "max_steps=40", "--preset", "actor_hidden=[16]", "--preset", "critic_hidden=[64]",
        "--preset", "learning_starts=10", "--preset", "buffer_size=5000", "--preset", "batch_size=64",
        "--seed", "6"]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


@pytest.mark.slow
def test_threads_are_recorded_restored_and_leave_the_numbers_alone(tmp_path):
    before = th.get_num_threads()
    runs = {}
    for threads in (1, 2):
        out = tmp_path / f"t{threads}"
        assert main(TINY + ["--rounds", "3", "--threads", str(threads), "--out", str(out)]) == 0
        assert th.get_num_threads() == before  # main() puts the caller's setting back
        config = json.loads((out / "config.json").read_text())
        assert config["torch_threads"] == threads and "threads" not in config
        runs[threads] = _rows(out / "rounds.csv")
    assert any(int(row["gradient_steps"]) for row in runs[1])
    assert runs[1] == runs[2]


@pytest.mark.slow
def test_threads_default_to_one_and_a_resume_may_change_them(tmp_path):
    out = tmp_path / "run"
    assert main(TINY + ["--rounds", "1", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["torch_threads"] == 1
    assert main(TINY + ["--rounds", "2", "--threads", "2", "--resume", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["torch_threads"] == 2
    assert len(_rows(out / "rounds.csv")) == 2


@pytest.mark.parametrize("value", ["0", "-1"])
def test_bad_threads_exit_2(tmp_path, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(TINY + ["--threads", value, "--out", str(tmp_path / "run")])
    assert exc.value.code == 2
    assert "--threads" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("requested, used", [(None, 1), (3, 3)])
def test_compare_runs_each_cell_on_one_thread_by_default(tmp_path, monkeypatch, requested, used):
    from selfplay.league import LeagueConfig

    seen = []

    def run_local(todo, workers, threads, collect):
        seen.append(threads)
        for item in todo:
            collect({"run_name": item.config.run_name, "run_dir": str(item.run_dir), "status": "done"})
    monkeypatch.setattr(compare, "_run_local", run_local)
    plan = compare.plan_grid([LeagueConfig(rounds=1, seed=1, quiet=True)], tmp_path)
    compare.run_grid(plan, workers=2, torch_threads=requested)
    assert seen == [used]
