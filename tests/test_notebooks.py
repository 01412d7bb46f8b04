"""The notebooks run top to bottom (their code cells, in order, in one namespace) on a tiny demo run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(notebook, tmp_path, monkeypatch):
    cells = json.loads(notebook.read_text())["cells"]
    assert all(not c.get("outputs") for c in cells if c["cell_type"] == "code"), "commit notebooks without outputs"
    monkeypatch.setenv("UAV_NOTEBOOK_RUNS", str(tmp_path / "runs"))
    namespace: dict = {}
    for cell in cells:
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{notebook.name}", "exec"), namespace)
    assert (tmp_path / "runs" / "notebook_trajectories.png").stat().st_size > 0
    assert (tmp_path / "runs" / "notebook_reward_difference.png").stat().st_size > 0


def test_there_is_a_notebook():
    assert NOTEBOOKS
