"""How well a grid's workers were kept busy: wall time against the runs' own seconds, from ``compare.json``.

Usage::

    python benchmarks/grid_schedule.py GRID_DIR [GRID_DIR ...]

For each grid directory written by ``python -m selfplay.analysis.compare``, prints the wall time of its runs
(``compare.json``'s ``seconds``, the report excluded), the runs' own seconds summed and divided by the workers (the
wall time if every worker were busy until the end), the scheduling overhead (the first over the second, minus 1),
and the mean seconds of a run per mode. The runs' own seconds drift with the machine's speed; the overhead is what
the order the runs start in decides (``selfplay.analysis.compare.longest_first``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path


def schedule(grid: Path) -> dict[str, float]:
    """Wall seconds, busy seconds per worker, overhead and each mode's mean run seconds of one grid."""
    record = json.loads((grid / "compare.json").read_text())
    runs = [run for run in record["runs"] if run.get("status") == "done"]
    if not runs:
        raise ValueError(f"{grid}: compare.json lists no run that ran")
    busy = sum(run["seconds"] for run in runs) / record["workers"]
    modes: dict[str, list[float]] = {}
    for run in runs:
        modes.setdefault(run["run_name"].split("_")[0], []).append(run["seconds"])
    return {"wall": record["seconds"], "busy": busy, "overhead": record["seconds"] / busy - 1.0,
            **{f"mean {mode}": statistics.mean(seconds) for mode, seconds in sorted(modes.items())}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("grids", nargs="+", help="grid directories holding compare.json")
    args = parser.parse_args(argv)
    for grid in map(Path, args.grids):
        try:
            figures = schedule(grid)
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: {grid}: {exc}", file=sys.stderr)
            return 2
        means = ", ".join(f"{name} run {value:.1f} s" for name, value in figures.items() if name.startswith("mean"))
        print(f"{grid}: runs' wall time {figures['wall']:.1f} s, their seconds per worker {figures['busy']:.1f} s, "
              f"scheduling overhead {100 * figures['overhead']:.1f} %; {means}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
