"""Seeds derived from one run seed: every random stream of the tool comes from :func:`derive_seed`."""

from __future__ import annotations

import numpy as np

__all__ = ["derive_seed"]


def derive_seed(seed: int, *path: int) -> int:
    """A 32-bit seed derived from the run seed and a path of integers (``numpy.random.SeedSequence``): the same
    path always gives the same seed, different paths independent streams."""
    return int(np.random.SeedSequence([int(seed), *[int(p) for p in path]]).generate_state(1)[0])
