"""Per-step kernels of the track–bridge stepper, compiled with numba when it is available.

Each kernel has a pure-numpy reference (``*_reference``) with the same arguments and
results; the tests compare the two. ``TTBI_KERNELS=numpy`` in the environment selects the
references (numba absent: the same). The compiled kernels are cached on disk by numba
(``cache=True``), so a process pays the compilation once per machine and source location.
"""

from __future__ import annotations

import os

import numpy as np

try:                                   # pragma: no cover - depends on the environment
    if os.environ.get("TTBI_KERNELS", "").lower() == "numpy":
        raise ImportError("TTBI_KERNELS=numpy")
    from numba import njit
    COMPILED = True
except ImportError:                    # pragma: no cover
    COMPILED = False


def index_ranges(first: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """first[i], first[i] + 1, …, first[i] + counts[i] − 1 for every i, concatenated."""
    counts = np.asarray(counts, dtype=np.int64)
    ends = np.cumsum(counts)
    return (np.arange(int(ends[-1]) if ends.size else 0) - np.repeat(ends - counts, counts)
            + np.repeat(np.asarray(first, dtype=np.int64), counts))


def segment_entries(cseg: np.ndarray, start: np.ndarray, length: np.ndarray,
                    off: np.ndarray, val: np.ndarray, cols: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every stored entry (the zeros of merged gaps too) of the columns ``cols`` of a
    segment store: column c is the segments ``cseg[c] … cseg[c+1] − 1``, segment s the
    values ``val[off[s]:off[s] + length[s]]`` at positions ``start[s] …``
    (:class:`fmu_track_bridge.columns.SparseColumns`). Returns ``(j, positions, values)``,
    j the index into ``cols`` of each entry's column, in store order."""
    cols = np.asarray(cols, dtype=np.int64)
    nseg = cseg[cols + 1] - cseg[cols]
    seg = index_ranges(cseg[cols], nseg)
    n = length[seg].astype(np.int64)
    k = index_ranges(np.zeros(seg.size, dtype=np.int64), n)    # index within the segment
    pos = np.repeat(start[seg].astype(np.int64), n) + k
    vals = val[np.repeat(off[seg], n) + k]
    return np.repeat(np.repeat(np.arange(cols.size), nseg), n), pos, vals


def scatter_segments_reference(u: np.ndarray, cseg: np.ndarray, start: np.ndarray,
                               length: np.ndarray, off: np.ndarray, val: np.ndarray,
                               slots: np.ndarray, w: np.ndarray) -> None:
    """u += Σ_k w[k]·column(slots[k]) in place, the columns of a segment store
    (:func:`segment_entries`)."""
    keep = w != 0.0
    slots, w = slots[keep], w[keep]
    if not slots.size:
        return
    j, pos, vals = segment_entries(cseg, start, length, off, val, slots)
    u += np.bincount(pos, vals * w[j], minlength=u.size)


def newmark_velocity_acceleration_reference(u1: np.ndarray, u: np.ndarray, v: np.ndarray,
                                            a: np.ndarray, a0: float, a2: float, a3: float,
                                            dt: float, gamma: float
                                            ) -> tuple[np.ndarray, np.ndarray]:
    """Newmark's end-of-step a1 = a0(u1 − u) − a2 v − a3 a and v1 = v + dt((1−γ)a + γ a1)."""
    a1 = a0 * (u1 - u) - a2 * v - a3 * a
    v1 = v + dt * ((1 - gamma) * a + gamma * a1)
    return v1, a1


def history_terms_reference(u: np.ndarray, v: np.ndarray, a: np.ndarray,
                            c: tuple[float, float, float, float, float, float]
                            ) -> tuple[np.ndarray, np.ndarray]:
    """(a0 u + a2 v + a3 a, a1 u + a4 v + a5 a): the old state's terms of the Newmark
    right-hand side, multiplied by M and C."""
    a0, a1, a2, a3, a4, a5 = c
    return a0 * u + a2 * v + a3 * a, a1 * u + a4 * v + a5 * a


def gather_dot_reference(X: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                         f: np.ndarray) -> np.ndarray:
    """Σ_k X[rows, cols[k]]·f[k]: the columns ``cols`` of X on ``rows`` weighted by f."""
    return X[rows][:, cols] @ f


def hermite_profile_reference(xs: np.ndarray, values: np.ndarray, slopes: np.ndarray,
                              x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise cubic Hermite interpolation of k profiles sampled at the grid ``xs`` (n,)
    with ``values`` and ``slopes`` (k, n), at ``x`` (m,) inside the grid: (value, d/dx),
    each (k, m). Point x in [xs[e], xs[e+1]) uses interval e (the last interval at the
    grid's end)."""
    e = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, xs.size - 2)
    L = xs[e + 1] - xs[e]
    t = (x - xs[e]) / L
    t2 = t * t
    b0 = np.stack([1 - 3 * t2 + 2 * t2 * t, L * (t - 2 * t2 + t2 * t),
                   3 * t2 - 2 * t2 * t, L * (t2 * t - t2)])
    b1 = np.stack([(6 * t2 - 6 * t) / L, 1 - 4 * t + 3 * t2, (6 * t - 6 * t2) / L,
                   3 * t2 - 2 * t])
    nodal = np.stack([values[:, e], slopes[:, e], values[:, e + 1], slopes[:, e + 1]],
                     axis=1)                                      # (k, 4 basis, m)
    val = nodal[:, 0] * b0[0] + nodal[:, 1] * b0[1] + nodal[:, 2] * b0[2] + nodal[:, 3] * b0[3]
    der = nodal[:, 0] * b1[0] + nodal[:, 1] * b1[1] + nodal[:, 2] * b1[2] + nodal[:, 3] * b1[3]
    return val, der


#: element-local DOFs (of 12) of a 3-D beam element: vertical bending (uz, ry at both nodes,
#: with the sign flips of uz' = −ry), lateral bending (uy, rz), torsion rx
#: (fmu_track_bridge.elements.beam)
W_LOCAL = np.array([2, 4, 8, 10])
V_LOCAL = np.array([1, 5, 7, 11])
FLIP = np.array([1.0, -1.0, 1.0, -1.0])
RX = 3


def contact_tables_reference(x: np.ndarray, x1: np.ndarray, x2: np.ndarray, base: np.ndarray,
                             off: np.ndarray, dy: np.ndarray, fixed: np.ndarray,
                             pos: np.ndarray, row_local: np.ndarray, load_local: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """Interpolation tables of the 2·nw contacts at x (nw,), ordered (wheelset, side).

    Side s runs on the beam elements ``off[s] … off[s+1] − 1`` of the tables ``x1``, ``x2``
    (start and end x, m, sorted) and ``base`` (first global DOF; 12 DOFs follow), at the
    lateral offset ``dy[s]`` (m) from the beam axis. A contact off every element (or over a
    gap) gets zero weights, and so do supported DOFs (``fixed``). ``pos`` maps global DOFs
    to window positions (−1 outside). Returns ``rows`` (nc, R) and ``W`` (nc, 5, R): the
    window positions of ``row_local`` and the weights of the fields (uz, uz', uy, uy', rx)
    on them; ``load`` (nc, P) and ``LW`` (nc, 2, P) likewise for ``load_local`` and the
    weights of [Fz, Fy]; and whether a weighted DOF lies outside the window.
    """
    nw = x.size
    nc = 2 * nw
    e_all = np.empty(nc, dtype=np.int64)
    L = np.empty(nc)
    xi = np.empty(nc)
    inside = np.empty(nc, dtype=bool)
    dys = np.empty(nc)
    for s in range(2):
        a, b = int(off[s]), int(off[s + 1])
        t1, t2 = x1[a:b], x2[a:b]
        e = np.clip(np.searchsorted(t1, x, side="right") - 1, 0, b - a - 1)
        inside[s::2] = (x >= t1[e]) & (x <= t2[e])
        L[s::2] = t2[e] - t1[e]
        xi[s::2] = np.clip((x - t1[e]) / L[s::2], 0.0, 1.0)
        e_all[s::2] = a + e
        dys[s::2] = dy[s]
    x2_ = xi * xi
    x3 = x2_ * xi
    h0 = np.stack([1 - 3 * x2_ + 2 * x3, L * (xi - 2 * x2_ + x3), 3 * x2_ - 2 * x3,
                   L * (x3 - x2_)], axis=1)
    h1 = np.stack([(6 * x2_ - 6 * xi) / L, 1 - 4 * xi + 3 * x2_, (6 * xi - 6 * x2_) / L,
                   3 * x2_ - 2 * xi], axis=1)
    Wf = np.zeros((nc, 5, 12))
    Wf[:, 0, W_LOCAL] = h0 * FLIP
    Wf[:, 1, W_LOCAL] = h1 * FLIP
    Wf[:, 2, V_LOCAL] = h0
    Wf[:, 3, V_LOCAL] = h1
    Wf[:, 4, RX], Wf[:, 4, 6 + RX] = 1.0 - xi, xi
    Wf[:, 0, RX] += (1.0 - xi) * dys              # running line off the axis: uz += rx·dy
    Wf[:, 0, 6 + RX] += xi * dys
    Wf[:, 1, RX] += -dys / L
    Wf[:, 1, 6 + RX] += dys / L
    g = base[e_all][:, None] + np.arange(12)[None, :]
    Wf[~inside] = 0.0
    Wf *= ~fixed[g][:, None, :]
    dofs = pos[g]
    used = np.any(Wf != 0.0, axis=1)
    bad = bool(np.any(dofs[used] < 0))
    dofs = np.where(dofs < 0, 0, dofs)
    return (dofs[:, row_local], Wf[:, :, row_local], dofs[:, load_local],
            Wf[:, [0, 2]][:, :, load_local], bad)


def compliance_from_block_reference(G: np.ndarray, W: np.ndarray, LW: np.ndarray,
                                    L: np.ndarray) -> np.ndarray:
    """The compliance S (5·nc, 2·nc) of the rail outputs at nc contacts to their forces,
    from the gathered block G (nc, R, nc, P) = X[rr[c, r], cols[d, p]] of the window's
    compliance columns X (``regather`` keeps it): ``rr`` (nc, R) the rows of X the outputs
    of contact c read and ``W`` (nc, 5, R) the weights of the 5 fields on them; ``cols``
    (nc, P) the columns of the DOFs contact d loads and ``LW`` (nc, 2, P) the weights of its
    [Fz, Fy] on them; ``L`` (5, 5) maps the fields to the rail outputs:
    S[(k, c), (d, F)] = Σ_f L[k, f] Σ_r W[c, f, r] Σ_p G[c, r, d, p] LW[d, F, p]; rows
    ordered (output, contact), columns (contact, force)."""
    nc = G.shape[0]
    T = np.einsum("crdp,dfp->crdf", G, LW)
    Sg = np.einsum("ckr,crdf->kcdf", W, T).reshape(5, nc * nc * 2)
    return (L @ Sg).reshape(5 * nc, 2 * nc)


def regather_reference(G: np.ndarray, X: np.ndarray, rr: np.ndarray, cols: np.ndarray,
                       new_rows: np.ndarray, new_cols: np.ndarray) -> None:
    """G[c, r, d, p] = X[rr[c, r], cols[d, p]] in place, for the contacts c whose rows
    changed (``new_rows``, bool (nc,)) and the contacts d whose columns changed
    (``new_cols``); the other entries are kept."""
    c = np.flatnonzero(new_rows)
    if c.size:
        G[c] = X[rr[c][:, :, None, None], cols[None, None, :, :]]
    d = np.flatnonzero(new_cols)
    if d.size:
        G[:, :, d] = X[rr[:, :, None, None], cols[d][None, None, :, :]]


def sparsify_reference(Y: np.ndarray, cut: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The entries of each column of Y (n, k) above ``cut`` × the column's largest
    magnitude: ``(counts (k,), rows, values)``, the rows ascending within a column and the
    columns one after the other (CSC order)."""
    big = np.abs(Y) > cut * np.abs(Y).max(axis=0)
    cols, rows = np.nonzero(big.T)                  # column-major: sorted by column
    return np.bincount(cols, minlength=Y.shape[1]), rows, Y[rows, cols]


def segments(col: np.ndarray, rows: np.ndarray, vals: np.ndarray, n_cols: int, gap: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A segment store of the entries ``(col, rows, vals)`` sorted by column, then row:
    segment counts per column (n_cols,), segment start positions and lengths (int32), and
    the values of all segments back to back. Entries of one column whose rows differ by at
    most ``gap`` share a segment, the rows between them hold zeros."""
    if not rows.size:
        return (np.zeros(n_cols, dtype=np.int64), np.zeros(0, dtype=np.int32),
                np.zeros(0, dtype=np.int32), np.zeros(0))
    new = np.ones(rows.size, dtype=bool)
    new[1:] = (col[1:] != col[:-1]) | (rows[1:] - rows[:-1] > gap)
    first = np.flatnonzero(new)
    last = np.append(first[1:] - 1, rows.size - 1)
    start = rows[first]
    length = rows[last] - start + 1
    offset = np.concatenate([[0], np.cumsum(length)[:-1]])
    seg = np.cumsum(new) - 1                            # segment of each entry
    dense = np.zeros(int(length.sum()))
    dense[offset[seg] + rows - start[seg]] = vals
    counts = np.bincount(col[first], minlength=n_cols)
    return counts, start.astype(np.int32), length.astype(np.int32), dense


def remap_segments_reference(cseg: np.ndarray, start: np.ndarray, length: np.ndarray,
                             off: np.ndarray, val: np.ndarray, cols: np.ndarray,
                             old_dofs: np.ndarray, new_pos: np.ndarray, gap: int
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The columns ``cols`` of a segment store (as :func:`scatter_segments_reference`) in a
    new numbering of the positions: position p becomes ``new_pos[old_dofs[p]]`` (−1:
    dropped); stored zeros are dropped too. Returns the new store of columns 0, 1, … as
    ``(segments per column, segment starts (int32), lengths (int32), values)``: runs of
    entries of one column whose positions differ by at most ``gap`` form one segment, the
    positions between them hold zeros (:func:`segments`). The new positions must ascend
    with the old ones (both numberings sorted by global DOF)."""
    cols = np.asarray(cols, dtype=np.int64)
    j, pos, vals = segment_entries(cseg, start, length, off, val, cols)
    where = new_pos[old_dofs[pos]]
    keep = (where >= 0) & (vals != 0.0)
    return segments(j[keep], where[keep], vals[keep], cols.size, gap)


if COMPILED:
    @njit(cache=True)
    def _remap_segments(cseg, start, length, off, val, cols, old_dofs, new_pos,
                        gap):                                   # pragma: no cover
        # pass 1: the kept entries (column index, new position, value), in store order
        total = 0
        for k in range(cols.size):
            c = cols[k]
            for s in range(cseg[c], cseg[c + 1]):
                total += length[s]
        jj = np.empty(total, dtype=np.int64)
        ww = np.empty(total, dtype=np.int64)
        vv = np.empty(total)
        m = 0
        for k in range(cols.size):
            c = cols[k]
            for s in range(cseg[c], cseg[c + 1]):
                a = start[s]
                o = off[s]
                for i in range(length[s]):
                    x = val[o + i]
                    if x != 0.0:
                        w = new_pos[old_dofs[a + i]]
                        if w >= 0:
                            jj[m] = k
                            ww[m] = w
                            vv[m] = x
                            m += 1
        # pass 2: segment sizes; pass 3: the segments and their values
        n_seg = 0
        n_val = 0
        for e in range(m):
            if e == 0 or jj[e] != jj[e - 1] or ww[e] - ww[e - 1] > gap:
                n_seg += 1
                n_val += 1
            else:
                n_val += ww[e] - ww[e - 1]
        counts = np.zeros(cols.size, dtype=np.int64)
        s0 = np.empty(n_seg, dtype=np.int32)
        seg_len = np.empty(n_seg, dtype=np.int32)
        dense = np.zeros(n_val)
        q = -1
        base = 0
        for e in range(m):
            if e == 0 or jj[e] != jj[e - 1] or ww[e] - ww[e - 1] > gap:
                if q >= 0:
                    base += seg_len[q]
                q += 1
                s0[q] = ww[e]
                counts[jj[e]] += 1
            seg_len[q] = ww[e] - s0[q] + 1
            dense[base + ww[e] - s0[q]] = vv[e]
        return counts, s0, seg_len, dense

    @njit(cache=True)
    def _scatter(u, cseg, start, length, off, val, slots, w):   # pragma: no cover
        for k in range(slots.size):
            wk = w[k]
            if wk != 0.0:
                c = slots[k]
                for s in range(cseg[c], cseg[c + 1]):
                    a = start[s]
                    o = off[s]
                    for i in range(length[s]):
                        u[a + i] += wk * val[o + i]

    @njit(cache=True)
    def _velocity_acceleration(u1, u, v, a, a0, a2, a3, dt, gamma):  # pragma: no cover
        n = u1.size
        v1 = np.empty(n)
        a1 = np.empty(n)
        g = 1.0 - gamma
        for i in range(n):           # the reference's operations in its order (same bits)
            ai = a0 * (u1[i] - u[i]) - a2 * v[i] - a3 * a[i]
            a1[i] = ai
            v1[i] = v[i] + dt * (g * a[i] + gamma * ai)
        return v1, a1

    @njit(cache=True)
    def _history(u, v, a, a0, a1, a2, a3, a4, a5):   # pragma: no cover
        n = u.size
        m = np.empty(n)
        c = np.empty(n)
        for i in range(n):
            m[i] = a0 * u[i] + a2 * v[i] + a3 * a[i]
            c[i] = a1 * u[i] + a4 * v[i] + a5 * a[i]
        return m, c

    @njit(cache=True)
    def _gather_dot(X, rows, cols, f):               # pragma: no cover - compiled
        out = np.zeros(rows.size)
        for i in range(rows.size):
            r = rows[i]
            s = 0.0
            for k in range(cols.size):
                s += X[r, cols[k]] * f[k]
            out[i] = s
        return out

    @njit(cache=True)
    def _hermite_profile(xs, values, slopes, x):     # pragma: no cover - compiled
        k, m = values.shape[0], x.size
        val = np.empty((k, m))
        der = np.empty((k, m))
        last = xs.size - 2
        for j in range(m):
            e = min(max(np.searchsorted(xs, x[j], side="right") - 1, 0), last)
            L = xs[e + 1] - xs[e]
            t = (x[j] - xs[e]) / L
            t2 = t * t
            b00, b01 = 1 - 3 * t2 + 2 * t2 * t, L * (t - 2 * t2 + t2 * t)
            b02, b03 = 3 * t2 - 2 * t2 * t, L * (t2 * t - t2)
            b10, b11 = (6 * t2 - 6 * t) / L, 1 - 4 * t + 3 * t2
            b12, b13 = (6 * t - 6 * t2) / L, 3 * t2 - 2 * t
            for i in range(k):
                n0, n1 = values[i, e], slopes[i, e]
                n2, n3 = values[i, e + 1], slopes[i, e + 1]
                val[i, j] = n0 * b00 + n1 * b01 + n2 * b02 + n3 * b03
                der[i, j] = n0 * b10 + n1 * b11 + n2 * b12 + n3 * b13
        return val, der

    @njit(cache=True)
    def _contact_tables(x, x1, x2, base, off, dy, fixed, pos, row_local, load_local):
        nw = x.size                                  # pragma: no cover - compiled
        nc = 2 * nw
        R, P = row_local.size, load_local.size
        rows = np.zeros((nc, R), dtype=np.int64)
        Wr = np.zeros((nc, 5, R))
        load = np.zeros((nc, P), dtype=np.int64)
        LW = np.zeros((nc, 2, P))
        Wf = np.zeros((5, 12))
        h0 = np.empty(4)
        h1 = np.empty(4)
        bad = False
        for c in range(nc):
            s = c % 2
            a, b = off[s], off[s + 1]
            xc = x[c // 2]
            e = a + min(max(np.searchsorted(x1[a:b], xc, side="right") - 1, 0), b - a - 1)
            ins = x1[e] <= xc <= x2[e]
            L = x2[e] - x1[e]
            xi = min(max((xc - x1[e]) / L, 0.0), 1.0)
            d = dy[s]
            x2_ = xi * xi
            x3 = x2_ * xi
            h0[0], h0[1] = 1 - 3 * x2_ + 2 * x3, L * (xi - 2 * x2_ + x3)
            h0[2], h0[3] = 3 * x2_ - 2 * x3, L * (x3 - x2_)
            h1[0], h1[1] = (6 * x2_ - 6 * xi) / L, 1 - 4 * xi + 3 * x2_
            h1[2], h1[3] = (6 * xi - 6 * x2_) / L, 3 * x2_ - 2 * xi
            Wf[:] = 0.0
            if ins:
                for k in range(4):
                    Wf[0, W_LOCAL[k]] = h0[k] * FLIP[k]
                    Wf[1, W_LOCAL[k]] = h1[k] * FLIP[k]
                    Wf[2, V_LOCAL[k]] = h0[k]
                    Wf[3, V_LOCAL[k]] = h1[k]
                Wf[4, RX], Wf[4, 6 + RX] = 1.0 - xi, xi
                Wf[0, RX] += (1.0 - xi) * d
                Wf[0, 6 + RX] += xi * d
                Wf[1, RX] += -d / L
                Wf[1, 6 + RX] += d / L
            g0 = base[e]
            for j in range(12):
                if fixed[g0 + j]:
                    for f in range(5):
                        Wf[f, j] = 0.0
                used = False
                for f in range(5):
                    if Wf[f, j] != 0.0:
                        used = True
                if used and pos[g0 + j] < 0:
                    bad = True
            for k in range(R):
                j = row_local[k]
                rows[c, k] = max(pos[g0 + j], 0)
                for f in range(5):
                    Wr[c, f, k] = Wf[f, j]
            for k in range(P):
                j = load_local[k]
                load[c, k] = max(pos[g0 + j], 0)
                LW[c, 0, k] = Wf[0, j]
                LW[c, 1, k] = Wf[2, j]
        return rows, Wr, load, LW, bad

    @njit(cache=True)
    def _from_block(G, W, LW, L):                    # pragma: no cover - compiled
        nc, R, _, P = G.shape
        Sg = np.zeros((5, nc, 2 * nc))
        acc = np.empty((R, 2))
        for c in range(nc):
            for d in range(nc):
                for r in range(R):
                    s0 = 0.0
                    s1 = 0.0
                    for p in range(P):
                        x = G[c, r, d, p]
                        s0 += x * LW[d, 0, p]
                        s1 += x * LW[d, 1, p]
                    acc[r, 0] = s0
                    acc[r, 1] = s1
                for f in range(5):
                    g0 = 0.0
                    g1 = 0.0
                    for r in range(R):
                        g0 += W[c, f, r] * acc[r, 0]
                        g1 += W[c, f, r] * acc[r, 1]
                    Sg[f, c, 2 * d] = g0
                    Sg[f, c, 2 * d + 1] = g1
        S = np.zeros((5 * nc, 2 * nc))
        for k in range(5):                  # scalar loops: array expressions compile slowly
            for f in range(5):
                lk = L[k, f]
                if lk != 0.0:
                    for c in range(nc):
                        for j in range(2 * nc):
                            S[k * nc + c, j] += lk * Sg[f, c, j]
        return S

    @njit(cache=True)
    def _regather(G, X, rr, cols, new_rows, new_cols):   # pragma: no cover - compiled
        nc, R, _, P = G.shape
        for c in range(nc):
            for r in range(R):
                row = rr[c, r]
                for d in range(nc):
                    if new_rows[c] or new_cols[d]:
                        for p in range(P):
                            G[c, r, d, p] = X[row, cols[d, p]]

    def compliance_from_block(G: np.ndarray, W: np.ndarray, LW: np.ndarray, L: np.ndarray
                              ) -> np.ndarray:
        return _from_block(G, W, LW, L)

    def regather(G: np.ndarray, X: np.ndarray, rr: np.ndarray, cols: np.ndarray,
                 new_rows: np.ndarray, new_cols: np.ndarray) -> None:
        _regather(G, X, rr, cols, new_rows, new_cols)

    def contact_tables(x: np.ndarray, x1: np.ndarray, x2: np.ndarray, base: np.ndarray,
                       off: np.ndarray, dy: np.ndarray, fixed: np.ndarray, pos: np.ndarray,
                       row_local: np.ndarray, load_local: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
        return _contact_tables(x, x1, x2, base, off, dy, fixed, pos, row_local, load_local)

    @njit(cache=True)
    def _sparsify(Y, cut):                           # pragma: no cover - compiled
        n, k = Y.shape
        top = np.zeros(k)
        for i in range(n):
            for j in range(k):
                a = abs(Y[i, j])
                if a > top[j]:
                    top[j] = a
        counts = np.zeros(k, dtype=np.int64)
        for i in range(n):
            for j in range(k):
                if abs(Y[i, j]) > cut * top[j]:
                    counts[j] += 1
        start = np.zeros(k + 1, dtype=np.int64)
        for j in range(k):
            start[j + 1] = start[j] + counts[j]
        rows = np.empty(start[k], dtype=np.int64)
        vals = np.empty(start[k])
        fill = start[:k].copy()
        for i in range(n):                           # rows ascending within each column
            for j in range(k):
                y = Y[i, j]
                if abs(y) > cut * top[j]:
                    rows[fill[j]] = i
                    vals[fill[j]] = y
                    fill[j] += 1
        return counts, rows, vals

    def sparsify(Y: np.ndarray, cut: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _sparsify(np.ascontiguousarray(Y), cut)

    def hermite_profile(xs: np.ndarray, values: np.ndarray, slopes: np.ndarray,
                        x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _hermite_profile(xs, values, slopes, x)

    def gather_dot(X: np.ndarray, rows: np.ndarray, cols: np.ndarray, f: np.ndarray
                   ) -> np.ndarray:
        return _gather_dot(X, rows, cols, f)

    def remap_segments(cseg: np.ndarray, start: np.ndarray, length: np.ndarray,
                       off: np.ndarray, val: np.ndarray, cols: np.ndarray,
                       old_dofs: np.ndarray, new_pos: np.ndarray, gap: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return _remap_segments(cseg, start, length, off, val,
                               np.asarray(cols, dtype=np.int64), old_dofs, new_pos, gap)

    def scatter_segments(u: np.ndarray, cseg: np.ndarray, start: np.ndarray,
                         length: np.ndarray, off: np.ndarray, val: np.ndarray,
                         slots: np.ndarray, w: np.ndarray) -> None:
        _scatter(u, cseg, start, length, off, val, slots, w)

    def newmark_velocity_acceleration(u1: np.ndarray, u: np.ndarray, v: np.ndarray,
                                      a: np.ndarray, a0: float, a2: float, a3: float,
                                      dt: float, gamma: float
                                      ) -> tuple[np.ndarray, np.ndarray]:
        return _velocity_acceleration(u1, u, v, a, a0, a2, a3, dt, gamma)

    def history_terms(u: np.ndarray, v: np.ndarray, a: np.ndarray,
                      c: tuple[float, float, float, float, float, float]
                      ) -> tuple[np.ndarray, np.ndarray]:
        return _history(u, v, a, *c)
else:                                               # pragma: no cover
    scatter_segments = scatter_segments_reference
    remap_segments = remap_segments_reference
    newmark_velocity_acceleration = newmark_velocity_acceleration_reference
    history_terms = history_terms_reference
    gather_dot = gather_dot_reference
    hermite_profile = hermite_profile_reference
    sparsify = sparsify_reference
    contact_tables = contact_tables_reference
    compliance_from_block = compliance_from_block_reference
    regather = regather_reference
