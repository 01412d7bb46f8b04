"""The thread rule: every tool that plays or trains runs torch on :data:`TORCH_THREADS` threads unless told
otherwise, and records the count it ran with (``torch_threads``) beside its results.

Torch may sum in another order on another number of threads, so a figure is reproducible bit for bit only at the
same count; one thread is also the fastest for the presets' small networks (BENCHMARKS.md).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["TORCH_THREADS", "check_threads", "pinned_threads"]

TORCH_THREADS = 1
"""The torch intra-op thread count every tool plays and trains with by default."""


def check_threads(threads: object) -> int:
    """``threads`` as an int.

    :raises ValueError: unless it is an integer >= 1.
    """
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"torch threads must be an integer >= 1, got {threads!r}")
    return threads


@contextmanager
def pinned_threads(threads: int = TORCH_THREADS) -> Iterator[int]:
    """Run the block on ``threads`` torch threads and restore the count after; yields the count."""
    import torch

    threads = check_threads(threads)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield threads
    finally:
        torch.set_num_threads(before)
