"""The report's Strength section from a real tiny tournament over a tiny grid (2 modes x 2 seeds)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from selfplay.analysis.ratings import run_tournament
from selfplay.analysis.report import write_report
from selfplay.league import LeagueConfig, run_league
from selfplay.league.metrics import read_rounds

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("grid")
    for mode in ("semi-static", "simultaneous"):
        for seed in (1, 2):
            config = LeagueConfig(mode=mode, seed=seed, rounds=3, env={"max_steps": 40},
                                  preset_overrides=dict(TINY_PRESET), quiet=True)
            run_league(config, root / config.run_name)
    return root


@pytest.mark.slow
def test_report_without_ratings_says_how_to_make_them(grid, tmp_path):
    result = write_report(grid, tmp_path / "report")
    text = Path(result["report_md"]).read_text()
    assert "## Strength" in text and "python -m selfplay.analysis.ratings" in text
    assert result["strength_csv"] is None


@pytest.mark.slow
def test_report_strength_section_from_a_tournament(grid, tmp_path):
    runs = sorted(p for p in grid.iterdir() if p.is_dir())
    run_tournament(runs, grid / "ratings" / "v0.05", rounds=[1, 3], scripted=["idle", "random"], episodes=1,
                   plots=False)
    result = write_report(grid, tmp_path / "report")
    text = Path(result["report_md"]).read_text()
    section = text.split("## Strength", 1)[1].split("## Definitions", 1)[0]
    assert "| semi-static (episodes/round 1) | 2 | 3 |" in section
    assert "| simultaneous (episodes/round 1) | 2 | 3 |" in section
    assert "Win rate vs idle" in section and "Win rate vs random" in section
    assert "semi-static − simultaneous rating" in section and "paired over 2 seeds" in section
    with open(result["strength_csv"], newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4
    with open(grid / "ratings" / "v0.05" / "ratings.csv", newline="") as handle:
        ratings = {r["player"]: r for r in csv.DictReader(handle)}
    for row in rows:
        run = f"{row['mode']}_maddpg_v0.05_seed{row['seed']}"
        red, blue = (float(ratings[f"{run}/{t}/r003"]["mu"]) for t in ("red", "blue"))
        assert float(row["rating"]) == pytest.approx((red + blue) / 2, abs=1e-6)
        steps = sum(r["gradient_steps"] for r in read_rounds(grid / run / "rounds.csv") if r["round"] > 1)
        assert int(row["gradient_steps"]) == steps
        start = sum(float(ratings[f"{run}/{t}/r001"]["mu"]) for t in ("red", "blue")) / 2
        assert float(row["gain_per_round"]) == pytest.approx((float(row["rating"]) - start) / 2, abs=1e-5)
