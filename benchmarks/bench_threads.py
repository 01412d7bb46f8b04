"""Whether the torch thread count changes a league's numbers: the same league run on each thread count, compared.

Usage::

    python3 benchmarks/bench_threads.py [--rounds 30] [--threads 1 2] [--seed 1] [--out DIR]

Runs ``selfplay league --rounds R --seed S --threads T --out DIR/tT`` for each ``T`` (the default learner and
settings otherwise) and prints, for each count after the first, whether its ``rounds.csv`` equals the first's
(timing columns left out), the first round that differs, and the gradient steps the runs took.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

TIMING = ("train_seconds", "eval_seconds")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default=None, help="folder of the runs (default: a temporary one)")
    args = parser.parse_args(argv)
    if len(args.threads) < 2 or min(args.threads) < 1:
        parser.error("--threads takes two or more counts >= 1")
    from selfplay.league import main as league

    out = Path(args.out or tempfile.mkdtemp(prefix="bench_threads_"))
    rows = {}
    for threads in args.threads:
        run = out / f"t{threads}"
        status = league(["--rounds", str(args.rounds), "--seed", str(args.seed), "--threads", str(threads),
                         "--out", str(run)])
        if status != 0:
            print(f"the league on {threads} threads exited with {status}", file=sys.stderr)
            return 1
        rows[threads] = _rows(run / "rounds.csv")
    first = args.threads[0]
    steps = sum(int(row["gradient_steps"]) for row in rows[first])
    print(f"{args.rounds} rounds, seed {args.seed}, {steps} gradient steps on {first} thread(s)")
    for threads in args.threads[1:]:
        differ = [int(a["round"]) for a, b in zip(rows[first], rows[threads]) if a != b]
        verdict = "equal" if rows[first] == rows[threads] else f"differs from round {differ[0] if differ else '?'}"
        print(f"  {threads} threads against {first}: rounds.csv {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
