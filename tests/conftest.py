"""Shared pytest setup: make the repository root importable without an installed package."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


FIXTURE_REL = 1e-7
"""Relative tolerance of a pinned float against a fixture written on another machine: numpy's and torch's CPU
kernels (SIMD width, BLAS dispatch) round differently from one CPU to another in the last bits
(docs/design.md#reproducibility); a change of the arithmetic itself moves the numbers far more."""


def _same_value(a, b) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(_same_value(x, y) for x, y in zip(a, b)))
    if isinstance(a, dict) or isinstance(b, dict):
        return isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys() and all(
            _same_value(a[k], b[k]) for k in a)
    if isinstance(a, str) and isinstance(b, str):
        try:
            return int(a) == int(b)
        except ValueError:
            pass
        try:
            x, y = float(a), float(b)
        except ValueError:
            return a == b
        return _same_value(x, y)
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(a, b, rel_tol=FIXTURE_REL, abs_tol=1e-9)
    return a == b


def assert_matches_fixture(got, expected) -> None:
    """``got`` equals the fixture ``expected``: integers and text exactly, floats (also written as text, as in a
    ``rounds.csv``) to :data:`FIXTURE_REL`; lists and dicts item by item. The first differing item is named."""
    if isinstance(got, list) and isinstance(expected, list) and len(got) == len(expected):
        for index, (row, want) in enumerate(zip(got, expected)):
            assert _same_value(row, want), f"item {index} differs from the fixture:\n  got  {row}\n  want {want}"
        return
    assert _same_value(got, expected), f"differs from the fixture:\n  got  {got}\n  want {expected}"


@pytest.fixture
def matches_fixture():
    """:func:`assert_matches_fixture`, for the tests that pin numbers against files in ``tests/data``."""
    return assert_matches_fixture
