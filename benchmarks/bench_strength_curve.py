"""Strength over rounds: every run's snapshots of several rounds against the scripted anchor panel, with intervals.

A thin script over :mod:`selfplay.analysis.curves` (``selfplay curves``), kept because the docs and results cite
its commands; it takes the same flags, and its module docstring is the spec sheet (what is played, the columns,
the figures, the tie rule, the interval's unit, the resume rule)::

    python benchmarks/bench_strength_curve.py RUN [RUN ...] --out DIR [--rounds 1 10 25 50 75 100]
        [--against idle intercept pursuit] [--episodes 10] [--noise 0.1] [--workers 2]
    python benchmarks/bench_strength_curve.py --from-csv DIR/episodes.csv [--rounds 1 50 100]   # reprint the summary
    python benchmarks/bench_strength_curve.py --from-csv A/episodes.csv --versus B/episodes.csv   # A against B
    (``--from-csv`` and ``--versus`` also read a gzipped ``episodes.csv.gz``)

Nothing is asserted.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from selfplay.analysis import curves
from selfplay.analysis.curves import (COLUMNS, CURVE_PURPOSE, episode_seeds, play_snapshot, read_episodes,
                                      seed_dominance, summarize, versus)

__all__ = ["COLUMNS", "CURVE_PURPOSE", "episode_seeds", "main", "play_snapshot", "read_episodes", "seed_dominance",
           "summarize", "versus"]
"""The script's names before the move, now the package's."""


def main(argv: Sequence[str] | None = None) -> int:
    return curves.main(argv, prog="bench_strength_curve.py")


if __name__ == "__main__":
    sys.exit(main())
