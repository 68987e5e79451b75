"""Compiled per-step kernels (numba), where NumPy's per-call overhead dominates a control step.

A control step at 100 Hz does little arithmetic in many small calls; each NumPy call costs about a
microsecond whatever its size. Where a step's arithmetic is measured to pay (docs/CONTROL.md,
6), it is written once more as a plain loop and compiled here; the NumPy code stays its
reference, and the tests replay both. Without numba, :func:`njit` gives ``None`` and the NumPy path
runs.
"""

from __future__ import annotations

from collections.abc import Callable

try:  # numba is a dependency; the NumPy paths stand in where it cannot be imported
    import numba
except ImportError:  # pragma: no cover - exercised only without numba
    numba = None


def njit(fn: Callable, *, fastmath: bool = False) -> Callable | None:
    """``fn`` compiled by numba (at its first call, then cached on disk), or ``None`` without numba.

    ``fastmath`` lets the compiler reorder sums (the results then differ from NumPy's by round-off)."""
    if numba is None:
        return None
    return numba.njit(cache=True, fastmath=fastmath, nogil=True)(fn)
