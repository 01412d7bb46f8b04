"""Small numpy helpers for 3-vectors.

On arrays this small numpy's per-call overhead dominates, and an operation on a strided view (one component
of an ``(..., 3)`` array) costs about three times one on a contiguous block. So the step's kernels keep
vectors **component-first**: an array of 3-vectors is ``(3, ...)``, ``x[0]`` is the contiguous block of x
components, and a dot product is three contiguous multiplies. :func:`components` and :func:`vectors` switch
between that layout and the usual trailing-axis ``(..., 3)`` one as views, without copying.
"""

from functools import lru_cache

import numpy as np


def norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis (of length 3)."""
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


def cnorm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of component-first vectors ``(3, ...)`` -> ``(...)``."""
    squares = x * x  # one call for all three components
    return np.sqrt(squares[0] + squares[1] + squares[2])


def cdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product of component-first vectors ``(3, ...)`` -> ``(...)`` (either may broadcast)."""
    products = a * b  # one call for all three components
    return products[0] + products[1] + products[2]


@lru_cache(maxsize=None)
def _last_to_front(ndim: int) -> tuple[int, ...]:
    return (ndim - 1,) + tuple(range(ndim - 1))


@lru_cache(maxsize=None)
def _front_to_last(ndim: int) -> tuple[int, ...]:
    return tuple(range(1, ndim)) + (0,)


def components(x: np.ndarray) -> np.ndarray:
    """View of trailing-axis vectors ``(..., 3)`` as component-first ``(3, ...)`` (no copy)."""
    return x.T if x.ndim == 2 else x.transpose(_last_to_front(x.ndim))


def vectors(x: np.ndarray) -> np.ndarray:
    """View of component-first vectors ``(3, ...)`` as trailing-axis ``(..., 3)`` (no copy)."""
    return x.T if x.ndim == 2 else x.transpose(_front_to_last(x.ndim))
