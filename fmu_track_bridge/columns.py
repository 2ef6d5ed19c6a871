"""Sparse copies of a window's compliance columns K*⁻¹e_d over all the window's DOFs.

A column decays fast along the track (on the paper case its entries above 1e-16 of the
largest lie within ±17 m of its DOF: 1 700 of 14 300 window DOFs), so a step's contact
loads are applied as a sparse update u += Σ_d w_d·K*⁻¹e_d instead of a solve
(``TrackBridgeStepper._materialize``), and a late correction of the affine coupling the same
way. Columns are numbered like the window's dense column block ``X`` (append only; a new
window inherits the columns it keeps).
"""

from __future__ import annotations

import numpy as np

from . import kernels

#: entries of a column kept: above this fraction of its largest (the updates equal the
#: solve's to round-off: measured ≤ 1.4e-12 of the wheel forces over a crossing)
SPARSE_CUT = 1e-16


class SparseColumns:
    """Columns 0 … n − 1 in CSC form: ``ptr`` (capacity + 1,), ``idx`` (window positions,
    int32), ``val``."""

    def __init__(self, capacity: int = 64) -> None:
        self.ptr = np.zeros(capacity + 1, dtype=np.int64)
        self.idx = np.zeros(0, dtype=np.int32)
        self.val = np.zeros(0)

    def append(self, Y: np.ndarray, start: int, end: int) -> None:
        """Store columns start … end − 1 from the full columns Y (n_w, end − start)."""
        if end + 1 > self.ptr.size:
            grown = np.full(max(2 * self.ptr.size, end + 1), self.ptr[start], dtype=np.int64)
            grown[:start + 1] = self.ptr[:start + 1]
            self.ptr = grown
        counts, rows, vals = kernels.sparsify(Y, SPARSE_CUT)
        base = int(self.ptr[start])
        top = base + rows.size
        if top > self.idx.size:                         # capacity doubling (amortized)
            cap = max(2 * self.idx.size, top, 1 << 16)
            idx = np.zeros(cap, dtype=np.int32)
            val = np.zeros(cap)
            idx[:base], val[:base] = self.idx[:base], self.val[:base]
            self.idx, self.val = idx, val
        self.idx[base:top] = rows
        self.val[base:top] = vals
        self.ptr[start + 1:end + 1] = base + np.cumsum(counts)
        self.ptr[end + 1:] = self.ptr[end]

    def inherited(self, cols_old: np.ndarray, old_dofs: np.ndarray, new_pos: np.ndarray,
                  capacity: int) -> SparseColumns:
        """The columns ``cols_old`` of this (previous) window as columns 0, 1, … of a new
        one: positions mapped through the global DOFs (``old_dofs`` of this window,
        ``new_pos`` global → new position, −1 outside); entries outside are dropped (they
        lie beyond the decay length: below the cut)."""
        out = SparseColumns(capacity)
        n = cols_old.size
        lens = self.ptr[cols_old + 1] - self.ptr[cols_old]
        pos = np.repeat(self.ptr[cols_old] - np.concatenate([[0], np.cumsum(lens)[:-1]]),
                        lens) + np.arange(int(lens.sum()))
        where = new_pos[old_dofs[self.idx[pos]]]
        which = np.repeat(np.arange(n), lens)
        inside = where >= 0
        out.ptr[1:n + 1] = np.cumsum(np.bincount(which[inside], minlength=n))
        out.ptr[n + 1:] = out.ptr[n]
        out.idx = where[inside].astype(np.int32)
        out.val = self.val[pos][inside]
        return out

    def add_to(self, u: np.ndarray, cols: np.ndarray, weights: np.ndarray) -> None:
        """u += Σ_k weights[k]·column(cols[k]) in place (zero weights skipped)."""
        kernels.scatter_columns(u, self.ptr, self.idx, self.val, cols, weights)

    @property
    def nbytes(self) -> int:
        return int(self.ptr.nbytes + self.idx.nbytes + self.val.nbytes)
