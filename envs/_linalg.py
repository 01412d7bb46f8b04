"""Small numpy helpers for 3-vectors on a trailing axis.

On arrays this small numpy's per-call overhead dominates, so written-out component sums beat ``einsum``
and reductions.
"""

import numpy as np


def norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (of length 3)."""
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis (of length 3)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
