"""Sparse copies of a window's compliance columns K*⁻¹e_d over all the window's DOFs.

A column decays fast along the track (on the paper case its entries above 1e-16 of the
largest lie within ±17 m of its DOF: 1 700 of 14 300 window DOFs), so a step's contact
loads are applied as a sparse update u += Σ_d w_d·K*⁻¹e_d instead of a solve
(``TrackBridgeStepper._materialize``), and a late correction of the affine coupling the same
way. Columns are numbered like the window's dense column block ``X`` (append only; a new
window inherits the columns it keeps).

A column's entries lie in a few runs of consecutive window positions (one per rail, slab
and girder block of the DOF numbering: about 10 on the paper case), so each column is
stored as segments of consecutive positions with their values side by side, gaps of up to
``GAP`` positions filled with zeros (10 % more values, no index per entry): the update
reads a quarter less memory and writes contiguous runs. Adding the zeros changes no bit of
the result.
"""

from __future__ import annotations

import numpy as np

from . import kernels

#: entries of a column kept: above this fraction of its largest (the updates equal the
#: solve's to round-off: measured ≤ 1.4e-12 of the wheel forces over a crossing)
SPARSE_CUT = 1e-16
#: gaps between kept entries up to this many positions are stored as zeros in one segment
GAP = 8


class SparseColumns:
    """Columns 0 … n − 1 as segments: column c has the segments ``cseg[c] … cseg[c+1] − 1``;
    segment s covers window positions ``start[s] … start[s] + length[s] − 1`` with the
    values ``val[off[s] …]``."""

    def __init__(self, capacity: int = 64) -> None:
        self.cseg = np.zeros(capacity + 1, dtype=np.int64)
        self.start = np.zeros(0, dtype=np.int32)
        self.length = np.zeros(0, dtype=np.int32)
        self.off = np.zeros(0, dtype=np.int64)
        self.val = np.zeros(0)
        self.n_vals = 0                                 # values in use (val has spare room)

    def _store(self, first: int, counts: np.ndarray, start: np.ndarray, length: np.ndarray,
               dense: np.ndarray) -> None:
        """Append the segments of columns first, first + 1, … (:func:`kernels.segments`' output)."""
        end = first + counts.size
        if end + 1 > self.cseg.size:
            grown = np.full(max(2 * self.cseg.size, end + 1), self.cseg[first], dtype=np.int64)
            grown[:first + 1] = self.cseg[:first + 1]
            self.cseg = grown
        s0 = int(self.cseg[first])
        self.start = np.concatenate([self.start[:s0], start])
        self.length = np.concatenate([self.length[:s0], length])
        base = self.n_vals
        self.off = np.concatenate([self.off[:s0], base + np.concatenate(
            [[0], np.cumsum(length, dtype=np.int64)[:-1]]).astype(np.int64)])
        top = base + dense.size
        if top > self.val.size:                         # capacity doubling (amortized)
            val = np.zeros(max(2 * self.val.size, top, 1 << 16))
            val[:base] = self.val[:base]
            self.val = val
        self.val[base:top] = dense
        self.n_vals = top
        self.cseg[first + 1:end + 1] = s0 + np.cumsum(counts)
        self.cseg[end + 1:] = self.cseg[end]

    def append(self, Y: np.ndarray, start: int, end: int) -> None:
        """Store columns start … end − 1 from the full columns Y (n_w, end − start)."""
        counts, rows, vals = kernels.sparsify(Y, SPARSE_CUT)
        col = np.repeat(np.arange(end - start), counts)
        self._store(start, *kernels.segments(col, rows, vals, end - start, GAP))

    def entries(self, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The stored entries of the columns ``cols`` (the zeros of merged gaps too):
        ``(j, positions, values)``, j the index into ``cols`` of each entry's column."""
        return kernels.segment_entries(self.cseg, self.start, self.length, self.off,
                                       self.val, cols)

    def inherited(self, cols_old: np.ndarray, old_dofs: np.ndarray, new_pos: np.ndarray,
                  capacity: int) -> SparseColumns:
        """The columns ``cols_old`` of this (previous) window as columns 0, 1, … of a new
        one: positions mapped through the global DOFs (``old_dofs`` of this window,
        ``new_pos`` global → new position, −1 outside); entries outside are dropped (they
        lie beyond the decay length: below the cut)."""
        out = SparseColumns(capacity)
        cols_old = np.asarray(cols_old, dtype=np.int64)
        if cols_old.size:                               # (the gap zeros are rebuilt)
            out._store(0, *kernels.remap_segments(self.cseg, self.start, self.length,
                                                  self.off, self.val, cols_old, old_dofs,
                                                  new_pos, GAP))
        return out

    def add_to(self, u: np.ndarray, cols: np.ndarray, weights: np.ndarray) -> None:
        """u += Σ_k weights[k]·column(cols[k]) in place (zero weights skipped)."""
        kernels.scatter_segments(u, self.cseg, self.start, self.length, self.off, self.val,
                                 cols, weights)

    @property
    def nbytes(self) -> int:
        return int(self.cseg.nbytes + self.start.nbytes + self.length.nbytes
                   + self.off.nbytes + self.val.nbytes)
