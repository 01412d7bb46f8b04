"""Small numpy helpers shared by the physics modules (on tiny arrays, multiply-and-sum beats einsum)."""

import numpy as np


def norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis."""
    return np.sqrt((x * x).sum(axis=-1))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis."""
    return (a * b).sum(axis=-1)
