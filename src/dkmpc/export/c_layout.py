"""How the C step stores its matrices: panels of 8-row blocks for its products (``matvec_p``) and, for the
column-major products (``matvec_from_t``), the first row each group of four columns reaches."""

from __future__ import annotations

import numpy as np

#: Blocks of 8 rows per panel (``DK_PB`` in the C step).
PANEL_BLOCKS = 4


def panels(a: np.ndarray) -> np.ndarray:
    """``a (rows, cols)`` as the C step's panels (``matvec_p``), flat: the rows padded with zeros to a multiple
    of 8, cut into panels of up to :data:`PANEL_BLOCKS` blocks of 8 rows; each panel holds its columns one
    after the other. Size ``ceil(rows / 8) * 8 * cols``."""
    a = np.asarray(a, float)
    rows, cols = a.shape
    nvec = -(-rows // 8)
    padded = np.zeros((nvec * 8, cols))
    padded[:rows] = a
    parts = [padded[8 * p : 8 * min(p + PANEL_BLOCKS, nvec)].T.reshape(-1) for p in range(0, nvec, PANEL_BLOCKS)]
    return np.concatenate(parts) if parts else np.zeros(0)


def row_starts(a: np.ndarray) -> np.ndarray:
    """For the C step's ``matvec_from_t``: of each group of four columns of ``a`` (rows x cols; the last group
    the columns left), the first row that is not zero in any of them (``rows`` where all are zero)."""
    a = np.asarray(a)
    rows, cols = a.shape
    starts = []
    for j in range(0, max(cols, 1), 4):
        nz = np.flatnonzero(np.any(a[:, j : j + 4] != 0.0, axis=1))
        starts.append(int(nz[0]) if nz.size else rows)
    return np.array(starts, int)
