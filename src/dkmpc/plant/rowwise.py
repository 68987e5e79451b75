"""Products over a batch of rows whose every row comes out the same, bit for bit, whatever the batch.

A matrix product through BLAS (``x @ c`` with ``x (B, K)``) sums in an order that
depends on the number of rows and on the CPU's kernel: on an AVX2 machine
OpenBLAS's tail kernels give a vehicle another last bit when it is flown
alone than in a batch of four. The batched SE3 controller and the quaternion
rotations of the batched plant therefore form their products here, from element-wise NumPy
operations only (each one correctly rounded, the same on every lane), summed
over ``k = 0, 1, ...`` in a fixed order. A row's result then depends on that
row alone: the same in a batch of 1 or 60 and at any place in it, by
construction, on every CPU (the bits may still differ from one CPU to another).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class RowwiseMatrix:
    """A constant ``(K, N)`` matrix ``c`` applied to rows: ``x (B, K) -> x @ c (B, N)``.

    Only the non-zero entries of each column are multiplied, gathered in one call and summed in
    the order of ``k``. Columns with fewer entries are padded with a zero coefficient (adding
    ``x * 0`` leaves a finite sum as it is).

    Args:
        matrix: ``(K, N)`` finite constants.

    Attributes:
        shape: ``(K, N)``.
        rows: ``(N, m)`` the ``k`` of each column's terms, ``m`` the most terms of any column.
        coefs: ``(N, m)`` their coefficients (0 for padding).
    """

    matrix: np.ndarray
    shape: tuple[int, int] = field(init=False)
    rows: np.ndarray = field(init=False, repr=False)
    coefs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = np.array(self.matrix, dtype=float)
        if c.ndim != 2 or not np.all(np.isfinite(c)):
            raise ValueError(f"a RowwiseMatrix needs a finite 2-D matrix; got shape {c.shape}")
        c.setflags(write=False)
        terms = [np.flatnonzero(c[:, n]) for n in range(c.shape[1])]
        m = max([1, *(len(t) for t in terms)])
        rows = np.zeros((c.shape[1], m), dtype=np.intp)
        coefs = np.zeros((c.shape[1], m))
        for n, t in enumerate(terms):
            rows[n, : len(t)] = t
            coefs[n, : len(t)] = c[t, n]
        rows.setflags(write=False)
        coefs.setflags(write=False)
        object.__setattr__(self, "matrix", c)
        object.__setattr__(self, "shape", c.shape)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "coefs", coefs)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``x @ matrix`` for ``x (B, K)``; returns ``(B, N)``, each row from its own row of ``x`` only."""
        if x.ndim != 2 or x.shape[1] != self.shape[0]:
            raise ValueError(f"x has shape {x.shape}; expected (B, {self.shape[0]})")
        return _sum_in_order(x[:, self.rows] * self.coefs, axis=2)  # (B, N, m) terms


def _sum_in_order(terms: np.ndarray, axis: int) -> np.ndarray:
    """The sum of ``terms`` along ``axis``, added in index order: ``((t0 + t1) + t2) + ...``.

    ``np.add.accumulate`` (``np.cumsum``) is an accumulation, each partial sum the previous one plus
    the next term, so its last entry is that sum whatever the array's shape or memory layout (a
    reduction such as ``np.sum`` may pair the terms another way, and chooses by the layout). One
    call, not one per term.
    """
    last = (slice(None),) * axis + (-1,)
    return np.add.accumulate(terms, axis=axis)[last]


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(B,)`` the dot product of each row of ``a`` and ``b`` (``(B, K)`` each), summed in the order of ``k``."""
    return _sum_in_order(a * b, axis=1)


def norm_rows(a: np.ndarray) -> np.ndarray:
    """``(B,)`` the Euclidean norm of each row of ``a (B, K)``."""
    return np.sqrt(dot_rows(a, a))


def matvec_rows(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(B, n)`` per row ``m[b] @ v[b]`` for ``m (B, n, K)`` and ``v (B, K)``."""
    return _sum_in_order(m * v[:, None, :], axis=2)


def vecmat_rows(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``(B, n)`` per row ``v[b] @ m[b]`` for ``v (B, K)`` and ``m (B, K, n)``."""
    return _sum_in_order(v[:, :, None] * m, axis=1)


def matmul_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(B, n, p)`` per row ``a[b] @ b[b]`` for ``a (B, n, K)`` and ``b (B, K, p)``."""
    return _sum_in_order(a[:, :, :, None] * b[:, None, :, :], axis=2)


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(..., 3)`` cross products of ``(..., 3)`` arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
