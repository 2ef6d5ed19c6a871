"""The compiled per-step kernels against their numpy references, and the one-solve step
(contact loads from the sparse compliance columns) against the step that solves for them.

References: the numpy formulas of each kernel (``*_reference``, and
``WheelRailContact.kernel_reference``), evaluated on random data; the two-solve Newmark step
(u = K*⁻¹(free right-hand side) + K*⁻¹(contact loads)), which is the definition the sparse
update must reproduce to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from fmu_track_bridge import kernels
from fmu_track_bridge.columns import SparseColumns
from fmu_vehicle import contact_kernel, make_vehicle
from fmu_vehicle.contact import WheelRailContact
from orchestrator.scenario import load
from orchestrator.solvers.monolithic import MonolithicSolver

from .cosim.conftest import SMALL

pytestmark = pytest.mark.skipif(not (kernels.COMPILED and contact_kernel.COMPILED),
                                reason="numba not available: only the references run")


def test_scatter_and_newmark_kernels_equal_their_references():
    rng = np.random.default_rng(3)
    n = 500
    Y = rng.normal(size=(n, 40)) * (rng.random((n, 40)) < 0.2)
    for got, want in zip(kernels.sparsify(Y, 1e-3), kernels.sparsify_reference(Y, 1e-3),
                         strict=True):
        np.testing.assert_array_equal(got, want)
    cols = SparseColumns()
    cols.append(Y, 0, 40)
    slots = rng.integers(0, 40, 25)
    w = rng.normal(size=25)
    w[::5] = 0.0
    a, b, seq = np.zeros(n), np.zeros(n), np.zeros(n)
    store = (cols.cseg, cols.start, cols.length, cols.off, cols.val)
    kernels.scatter_segments(a, *store, slots, w)
    kernels.scatter_segments_reference(b, *store, slots, w)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(a, Y[:, slots] @ w, rtol=1e-12, atol=1e-12)   # the columns
    for k, c in enumerate(slots):       # entry by entry, in order: the stored gap zeros
        if w[k] != 0.0:                 # change no bit
            for i in np.flatnonzero(Y[:, c]):
                seq[i] += w[k] * Y[i, c]
    np.testing.assert_array_equal(a, seq)
    # a new window keeping columns 3, 7, 7, 0 with positions shifted by −100 (entries that
    # fall outside are dropped)
    new_pos = np.arange(n) - 100
    moved = cols.inherited(np.array([3, 7, 7, 0]), np.arange(n), new_pos, 64)
    for j, c in enumerate([3, 7, 7, 0]):
        jj, pos, vals = moved.entries(np.array([j]))
        dense = np.zeros(n)
        dense[pos] = vals
        want = np.zeros(n)
        want[:n - 100] = Y[100:, c]
        np.testing.assert_array_equal(dense, want)
    u1, u, v, acc = rng.normal(size=(4, n))
    got = kernels.newmark_velocity_acceleration(u1, u, v, acc, 4e6, 2e3, 1.0, 5e-4, 0.5)
    want = kernels.newmark_velocity_acceleration_reference(u1, u, v, acc, 4e6, 2e3, 1.0,
                                                           5e-4, 0.5)
    for g, r in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, r)                # the same operations: same bits
    c = (4e6, 4e3, 2e3, 1.0, 1.0, 0.0)
    for g, r in zip(kernels.history_terms(u, v, acc, c),
                    kernels.history_terms_reference(u, v, acc, c), strict=True):
        np.testing.assert_array_equal(g, r)


def test_remap_segments_equals_its_reference_and_the_columns_it_keeps():
    """A window's sparse columns carried into a new window (``SparseColumns.inherited``):
    compiled against reference bit for bit, and both against the definition, the dense
    columns re-indexed. Old window: every other global DOF of 0…1 199 (positions 0…599); new
    window: global DOFs 300…1 499 (so old positions below 150 fall outside); kept columns
    5, 2, 2, 11 (a repeated one too)."""
    rng = np.random.default_rng(11)
    n_old, k = 600, 16
    Y = rng.normal(size=(n_old, k)) * (rng.random((n_old, k)) < 0.3)
    Y[:, 4] = 0.0                                         # a column with no entry
    store = SparseColumns()
    store.append(Y, 0, k)
    old_dofs = 2 * np.arange(n_old)
    new_dofs = np.arange(300, 1500)
    new_pos = np.full(2000, -1, dtype=np.int64)
    new_pos[new_dofs] = np.arange(new_dofs.size)
    cols = np.array([5, 2, 2, 11, 4])
    args = (store.cseg, store.start, store.length, store.off, store.val, cols, old_dofs,
            new_pos, 8)
    got = kernels.remap_segments(*args)
    want = kernels.remap_segments_reference(*args)
    for g, r in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, r)
        assert g.dtype == r.dtype
    moved = SparseColumns()
    moved._store(0, *got)
    for j, c in enumerate(cols):
        _, pos, vals = moved.entries(np.array([j]))
        dense = np.zeros(new_dofs.size)
        dense[pos] = vals
        want_col = np.zeros(new_dofs.size)
        inside = new_pos[old_dofs] >= 0
        want_col[new_pos[old_dofs[inside]]] = Y[inside, c]
        np.testing.assert_array_equal(dense, want_col)
    assert got[0][-1] == 0 and got[0].size == cols.size


def _s_definition(X, rr, cols, W, LW, L):
    """S[(k, c), (d, F)] = Σ_f L[k, f] Σ_r W[c, f, r] Σ_p X[rr[c, r], cols[d, p]] LW[d, F, p]
    written out with one einsum, straight from the columns X."""
    nc = rr.shape[0]
    G = X[rr[:, :, None, None], cols[None, None]]
    return np.einsum("kf,cfr,crdp,dFp->kcdF", L, W, G, LW).reshape(5 * nc, 2 * nc)

def test_compliance_and_gather_kernels_equal_their_references():
    """The compliance block S of 6 contacts (R = 10 output rows, P = 8 load DOFs each) from
    random columns, and the weighted gather, against the numpy references; S also against
    its definition written out as nested sums."""
    rng = np.random.default_rng(11)
    nc, R, P = 6, 10, 8
    X = rng.normal(size=(300, 70))
    rr = rng.integers(0, 300, (nc, R))
    cols = rng.integers(0, 70, (nc, P))
    W = rng.normal(size=(nc, 5, R))
    LW = rng.normal(size=(nc, 2, P))
    L = rng.normal(size=(5, 5)) * (rng.random((5, 5)) < 0.5)
    G = np.empty((nc, R, nc, P))
    kernels.regather(G, X, rr, cols, np.ones(nc, bool), np.ones(nc, bool))
    got = kernels.compliance_from_block(G, W, LW, L)
    want = _s_definition(X, rr, cols, W, LW, L)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    k, c, d, F = 3, 4, 1, 1
    direct = sum(L[k, f] * W[c, f, r] * X[rr[c, r], cols[d, p]] * LW[d, F, p]
                 for f in range(5) for r in range(R) for p in range(P))
    assert got[k * nc + c, 2 * d + F] == pytest.approx(direct, rel=1e-12, abs=1e-12)
    # the kept block: gathered whole, then again for 2 contacts that moved to other
    # rows and 1 to other columns; S from it equals S from X
    for regather in (kernels.regather, kernels.regather_reference):
        G = np.empty((nc, R, nc, P))
        regather(G, X, rr, cols, np.ones(nc, bool), np.ones(nc, bool))
        rr2, cols2 = rr.copy(), cols.copy()
        rr2[[1, 4]] = rng.integers(0, 300, (2, R))
        cols2[2] = rng.integers(0, 70, P)
        regather(G, X, rr2, cols2, np.isin(np.arange(nc), [1, 4]), np.arange(nc) == 2)
        np.testing.assert_array_equal(G, X[rr2[:, :, None, None], cols2[None, None]])
        want2 = _s_definition(X, rr2, cols2, W, LW, L)
        for from_block in (kernels.compliance_from_block,
                           kernels.compliance_from_block_reference):
            np.testing.assert_allclose(from_block(G, W, LW, L), want2, rtol=1e-12,
                                       atol=1e-12 * np.abs(want2).max())
    rows = rng.integers(0, 300, 40)
    f = rng.normal(size=cols.size)
    np.testing.assert_allclose(kernels.gather_dot(X, rows, cols.ravel(), f),
                               kernels.gather_dot_reference(X, rows, cols.ravel(), f),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kernels.gather_dot(X, rows, cols.ravel(), f),
                               [sum(X[i, j] * fk for j, fk in zip(cols.ravel(), f))
                                for i in rows], rtol=1e-12, atol=1e-12)


def test_hermite_profile_kernel_equals_scipy_and_the_reference():
    """Irregularity interpolation: the compiled kernel against scipy's CubicHermiteSpline
    (an independent implementation of the same interpolant), the numpy reference, and
    the grid's end points (x = xs[0], x = xs[-1] use the first and last interval)."""
    from scipy.interpolate import CubicHermiteSpline

    rng = np.random.default_rng(5)
    xs = np.cumsum(rng.uniform(0.1, 0.4, 60))
    values, slopes = rng.normal(size=(2, 4, 60)) * 1e-3
    x = np.concatenate([[xs[0], xs[-1]], rng.uniform(xs[0], xs[-1], 200), xs[10:13]])
    val, der = kernels.hermite_profile(xs, values, slopes, x)
    ref_val, ref_der = kernels.hermite_profile_reference(xs, values, slopes, x)
    spline = CubicHermiteSpline(xs, values, slopes, axis=1)
    for got, ref, indep in ((val, ref_val, spline(x)), (der, ref_der, spline(x, 1))):
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(got, indep, rtol=1e-9, atol=1e-15)


def test_irregularity_arrays_equal_the_dict_evaluation():
    """The stepper's array path (FadeIn.arrays) against the dict path, across the fade-in
    ramp (before, inside, after)."""
    from fmu_track_bridge.irregularity import RAILS, Irregularity, fade_in

    irr = Irregularity.from_spectrum("german_low", (-10.0, 90.0), seed=4)
    f = fade_in(irr, 5.0, 20.0)
    x = np.linspace(-5.0, 60.0, 131)
    val, der = f.arrays(x)
    d = f(x)
    for i, name in enumerate(RAILS):
        np.testing.assert_allclose(val[i], d[name], rtol=1e-13, atol=1e-20)
        np.testing.assert_allclose(der[i], d[name + "_dx"], rtol=1e-13, atol=1e-20)
    assert np.all(val[:, x < 5.0] == 0.0) and np.any(val[:, x > 30.0] != 0.0)


@pytest.mark.parametrize("case", ["slab_track", "girder"])
def test_contact_tables_kernel_equals_the_reference(case):
    """The contact interpolation tables, compiled against numpy, for wheels on the rails
    and on the girder (lateral offset dy ≠ 0), including positions before, between and
    after the elements; and a rigid translation (every node uz = 2 mm, uy = −1 mm,
    rx = 3 mrad, no other rotation) read back as uz = 2 mm + rx·dy, uy = −1 mm, rx, with
    zero slopes, where a contact is on an element and no DOF of it is supported."""
    from fmu_track_bridge.elements.beam import _FLIP, _V_LOCAL, _W_LOCAL, RX, UY, UZ
    from fmu_track_bridge.stepping import TrackBridgeStepper

    assert np.array_equal(kernels.W_LOCAL, _W_LOCAL) and kernels.RX == RX
    assert np.array_equal(kernels.V_LOCAL, _V_LOCAL) and np.array_equal(kernels.FLIP, _FLIP)
    path = SMALL if case == "slab_track" else SMALL.with_name("girder.toml")
    sc = load(path)
    tb = TrackBridgeStepper.from_params(sc, 6)
    m = tb.model
    x1, x2, base, off, dy = m.contact_elements()
    pos = np.arange(m.n_dofs)
    rng = np.random.default_rng(2)
    x = np.concatenate([[x1.min() - 1.0, x2.max() + 1.0],
                        rng.uniform(x1.min(), x2.max(), 4)])
    args = (x, x1, x2, base, off, dy, tb._fixed, pos, tb._row_local, tb._load_local)
    got, want = kernels.contact_tables(*args), kernels.contact_tables_reference(*args)
    for g, r in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, r)
    rows, W, _, _, bad = got
    assert not bad
    u = np.zeros(m.n_dofs)
    u[UZ::6], u[UY::6], u[RX::6] = 2e-3, -1e-3, 3e-3
    fields = (W @ u[rows][:, :, None])[:, :, 0]             # (nc, 5): uz, uz', uy, uy', rx
    side = np.arange(x.size * 2) % 2
    g = np.array([base[off[s] + max(np.searchsorted(x1[off[s]:off[s + 1]], xc) - 1, 0)]
                  for xc in x for s in (0, 1)])
    on = np.repeat(x, 2) > x1.min()
    on &= np.repeat(x, 2) < x2.max()
    clean = on & ~np.array([tb._fixed[b:b + 12].any() for b in g])
    assert clean.sum() >= 4
    want_f = np.stack([2e-3 + 3e-3 * dy[side], 0 * side, -1e-3 + 0 * side, 0 * side,
                       3e-3 + 0 * side], axis=1)
    np.testing.assert_allclose(fields[clean], want_f[clean], rtol=1e-12, atol=1e-15)
    assert np.all(fields[~on] == 0.0)


@pytest.mark.parametrize("jacobian", [False, True])
def test_compiled_vehicle_newton_equals_the_numpy_loop(jacobian):
    """A vehicle step of the small case's car against rails displaced by random amounts
    (0.1 mm vertical, 0.5 mm lateral, 1 mm/s lateral velocity): forces, iterations and the
    rail Jacobian of the compiled Newton loop against the numpy loop."""
    veh = make_vehicle(load(SMALL))
    nw = veh.n_wheelsets
    rng = np.random.default_rng(9)
    rail = {"z": rng.normal(size=(nw, 2)) * 1e-4, "vz": np.zeros((nw, 2)),
            "y": rng.normal(size=(nw, 2)) * 5e-4, "vy": rng.normal(size=(nw, 2)) * 1e-3,
            "phi": np.zeros((nw, 2))}
    out = {}
    for compiled in (True, False):
        veh.compiled = compiled
        out[compiled] = veh.trial_step(5e-4, rail, jacobian=jacobian)
    a, b = out[True], out[False]
    assert a.iterations == b.iterations >= 2
    for key in ("Fz", "Fy", "Fx"):
        ga, gb = getattr(a, key), getattr(b, key)
        np.testing.assert_allclose(ga, gb, rtol=1e-12, atol=1e-12 * np.abs(b.Fz).max())
    if jacobian:
        np.testing.assert_allclose(a.jacobian, b.jacobian, rtol=1e-10,
                                   atol=1e-12 * np.abs(b.jacobian).max())


@pytest.mark.parametrize("which", ["newton", "jac", "forces"])
def test_compiled_contact_kernel_equals_the_reference(which):
    veh = make_vehicle(load(SMALL))
    sd = veh._step_data(5e-4)
    K = {"newton": sd.newton, "jac": sd.jac, "forces": veh._K1}[which]
    D, n = K.shape
    rng = np.random.default_rng(7)
    scale = np.array([1e-3, 1e-4, 1e-3, 1e-3])[:, None, None]
    Xq = np.broadcast_to(rng.normal(size=(4, 1, n)) * scale
                         + np.array([0.0, 2e-4, 0.0, 0.0])[:, None, None], (4, D, n)).copy()
    Xq[1, :, 1] = -1e-3                                 # one wheel off the rail (no contact)
    Xv = np.broadcast_to(rng.normal(size=(3, 1, n)) * 1e-2, (3, D, n)).copy()
    Xr = np.broadcast_to(rng.normal(size=(3, 1, n)) * 1e-5, (3, D, n)).copy()
    Xv[0, :, 4] = 5.0                                   # one creep beyond saturation (β > 3)
    for generalized in (True, False):
        got = WheelRailContact.kernel(Xq, Xv, Xr, K, generalized)
        want = WheelRailContact.kernel_reference(Xq, Xv, Xr, K, generalized)
        for g, r in zip(got, want, strict=True):
            if r is None:
                assert g is None
                continue
            np.testing.assert_allclose(g, r, rtol=1e-12, atol=1e-12 * np.abs(r).max())


def test_one_solve_step_equals_the_two_solve_step():
    """The small slab-track case over 200 steps: wheel forces and every monitor."""
    out = []
    for sparse in (False, True):
        s = MonolithicSolver.from_params(load(SMALL, ["simulation.duration=0.1"]))
        s.track.sparse_columns = sparse
        s.initialize()
        F, M = [], []
        for _ in range(200):
            s.step()
            F.append(s.forces())
            M.append(s.track.monitor_vector())
        solves = sum(w["step_solves"] for w in s.track.window_log)
        out.append((np.array(F), np.array(M), solves))
    (F2, M2, n2), (F1, M1, n1) = out
    # one solve per step (the free response); the two-solve step adds the contact loads
    # solve for every step but the last (applied lazily, when the state is next needed)
    assert n1 == 200 and n2 == 399
    assert np.abs(F1 - F2).max() <= 1e-11 * np.abs(F2).max()
    scale = np.maximum(np.abs(M2).max(axis=0), 1e-30)
    assert (np.abs(M1 - M2) / scale).max() <= 1e-8     # accelerations: a0 = 4/dt² × round-off
