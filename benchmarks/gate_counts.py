"""What a gated league run's gate did, read from its ``rounds.csv``.

Usage::

    python benchmarks/gate_counts.py RUN [RUN ...]

For each league run directory, prints the rounds played, per team the trainings the gate reverted out of those
it judged (``<team>_gate``) and how many of the kept ones came from a round with gradient steps (a warm-up round,
below ``learning_starts``, leaves the actor as it was: the ``wins`` and ``fights`` criteria keep it, ``confident``
reverts it), and the run's training env steps, gradient steps and mean training seconds per
round (``env_steps``, ``gradient_steps``, ``train_seconds``; the gate's own episodes are in the seconds, not in
the steps). A run without gate columns (``--gate-episodes 0``) is reported as ungated.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path


def gate_counts(run: Path) -> dict:
    """The figures of one run directory (see the module docstring).

    :raises ValueError: when ``run`` holds no readable ``rounds.csv`` with rounds in it.
    """
    path = Path(run) / "rounds.csv"
    if not path.is_file():
        raise ValueError(f"{run}: no rounds.csv (not a league run directory)")
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"{path}: no rounds")
    teams = [name[: -len("_gate")] for name in rows[0] if name.endswith("_gate")]
    gates = {}
    for team in teams:
        verdicts = [row[f"{team}_gate"] for row in rows if row[f"{team}_gate"]]
        updated = sum(row[f"{team}_gate"] == "kept" and int(row["gradient_steps"]) > 0 for row in rows)
        gates[team] = {"reverted": verdicts.count("reverted"), "judged": len(verdicts), "kept_updated": updated}
    return {"run": str(run), "rounds": len(rows), "gates": gates,
            "env_steps": sum(int(row["env_steps"]) for row in rows),
            "gradient_steps": sum(int(row["gradient_steps"]) for row in rows),
            "train_seconds_per_round": sum(float(row["train_seconds"]) for row in rows) / len(rows)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/gate_counts.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="league run directories")
    args = parser.parse_args(argv)
    for run in args.runs:
        try:
            figures = gate_counts(run)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        gates = "; ".join(f"{team} reverted {g['reverted']} of {g['judged']} (kept {g['kept_updated']} that made "
                          "gradient steps)" for team, g in figures["gates"].items())
        print(f"{figures['run']}: {figures['rounds']} rounds; {gates or 'ungated'}; {figures['env_steps']:,} training "
              f"env steps, {figures['gradient_steps']:,} gradient steps, "
              f"{figures['train_seconds_per_round']:.1f} s of training a round")
    return 0


if __name__ == "__main__":
    sys.exit(main())
