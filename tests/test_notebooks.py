"""Every notebook executes top to bottom through a real Jupyter kernel (nbclient + ipykernel) on tiny runs."""

from __future__ import annotations

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
WRITES = {  # what each notebook leaves in UAV_NOTEBOOK_RUNS, beside its runs
    "01_quick_start.ipynb": ["quick_start_rounds.png", "quick_start/rounds.csv"],
    "02_snapshots_and_replay.ipynb": ["replay_trajectories.png", "match.gif", "replay_last_step.png"],
    "03_semi_static_vs_simultaneous.ipynb": ["compare_reward_difference.png", "compare/report.md",
                                             "compare/ratings/v0.05/ratings.csv", "compare/ratings/v0.05/matches.csv",
                                             "compare/ratings/v0.05/winrate_heatmap.png", "compare/strength.csv"],
}


def test_the_three_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == sorted(WRITES)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
@pytest.mark.slow
def test_notebook_executes_in_a_kernel(path, tmp_path, monkeypatch):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code), "store notebooks without outputs"

    runs = tmp_path / "runs"
    monkeypatch.setenv("UAV_NOTEBOOK_RUNS", str(runs))
    monkeypatch.setenv("UAV_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    # the kernel is a separate process that inherits this environment; a failing cell raises CellExecutionError
    client = NotebookClient(notebook, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()

    errors = [out for cell in notebook.cells if cell.cell_type == "code" for out in cell.outputs
              if out.output_type == "error"]
    assert not errors
    assert all(cell.execution_count for cell in notebook.cells if cell.cell_type == "code")
    for name in WRITES[path.name]:
        assert (runs / name).stat().st_size > 0, name
    figures = [out for cell in notebook.cells if cell.cell_type == "code" for out in cell.outputs
               if "image/png" in out.get("data", {})]
    assert figures, "the notebook shows its plots"
