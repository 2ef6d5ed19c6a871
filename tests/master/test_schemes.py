"""orchestrator.coupling without FMUs: scheme strings, extrapolation, accelerators.

References: polynomial extrapolation is exact for polynomials of its order; on a linear
fixed point x = A x + b (n unknowns) Aitken's Δ² factor of a scalar problem is exact after one
update, and IQN-ILS (Degroote et al. 2009) reaches the solution in at most n + 1 updates, as
the least-squares Jacobian becomes exact once n independent differences are known.
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import master as cp


@pytest.mark.parametrize("text, kind, order, relax, omega, fixed_point", [
    ("jacobi", "jacobi", None, None, 0.5, "jacobi"),
    ("gauss-seidel", "gauss-seidel", None, None, 0.5, "gauss-seidel"),
    ("Gauss-Seidel:reverse", "gauss-seidel", "reverse", None, 0.5, "gauss-seidel"),
    ("gauss-seidel:b,a", "gauss-seidel", ("b", "a"), None, 0.5, "gauss-seidel"),
    ("iterative", "iterative", None, "aitken", 0.5, "gauss-seidel"),
    ("iterative:constant:0.3", "iterative", None, "constant", 0.3, "gauss-seidel"),
    ("iterative:iqn-ils:reverse", "iterative", "reverse", "iqn-ils", 0.5, "gauss-seidel"),
    ("iterative:newton", "iterative", None, "newton", 0.5, "gauss-seidel"),
    ("iterative:aitken:jacobi", "iterative", None, "aitken", 0.5, "jacobi"),
])
def test_parse_scheme(text, kind, order, relax, omega, fixed_point):
    s = cp.SchemeSpec.parse(text)
    assert (s.kind, s.order, s.method, s.option("omega", 0.5), s.fixed_point) == (
        kind, order, relax, omega, fixed_point)
    assert cp.SchemeSpec.parse(str(s)) == s


@pytest.mark.parametrize("text, match", [
    ("gauss", "unknown coupling scheme 'gauss'; known: jacobi"),
    ("jacobi:2", "jacobi takes no options"),
    ("iterative:constant:3", r"ω = 3.0 outside \(0, 2\]"),
    ("iterative:aitken:0.4", "a number is only allowed after 'constant'"),
    ("iterative:broyden!", "cannot read 'broyden!'"),
    ("iterative:aitken:jacobi:reverse", "no meaning for the Jacobi fixed point"),
])
def test_parse_errors(text, match):
    with pytest.raises(cp.SchemeError, match=match):
        cp.SchemeSpec.parse(text)


def test_resolve_order():
    assert cp.resolve_order(None, ["a", "b"]) == ["a", "b"]
    assert cp.resolve_order("reverse", ["a", "b", "c"]) == ["c", "b", "a"]
    assert cp.resolve_order(("B", "a"), ["a", "B"]) == ["B", "a"]
    with pytest.raises(cp.SchemeError, match="not a permutation"):
        cp.resolve_order(("a", "c"), ["a", "b"])


@pytest.mark.parametrize("order", [0, 1, 2])
def test_extrapolation_is_exact_for_polynomials_of_its_order(order):
    coef = np.array([0.7, -1.3, 2.1])[: order + 1]
    f = np.polynomial.polynomial.Polynomial(coef)
    hist = [np.array([f(t)]) for t in (0.0, -1.0, -2.0)]  # newest first, H = 1
    assert cp.extrapolate(hist, order)[0] == pytest.approx(f(1.0), rel=1e-14)
    assert cp.extrapolate(hist[:1], order)[0] == hist[0][0]  # start of a run: hold


def test_group_of_and_scales():
    assert cp.group_of("vehicle.wheelset[3].left.Fz") == "vehicle:Fz"
    assert cp.group_of("track.wheelset[12].rail_z") == "track:rail_z"
    groups = ["v:Fz", "v:Fz", "t:z"]
    s = cp.group_scales(groups, np.array([1e5, 2e5, 0.0]), np.array([3e5, 0.0, 1e-20]),
                        {"t:z": 1e-9}, 1e-12)
    assert s.tolist() == [3e5, 3e5, 1e-9]
    rng = np.random.default_rng(0)            # many groups, magnitudes 1e-12 … 1e6, unsorted
    names = [f"g{k}" for k in rng.integers(0, 5, 40)]
    run, cur = rng.normal(size=(2, 40)) * 10.0 ** rng.integers(-12, 6, (2, 40))
    floors = {"g1": 1e3, "g3": 1e-15}
    got = cp.GroupScales(names, floors, 1e-9)(np.abs(run), cur)
    for i, g in enumerate(names):
        members = [j for j, h in enumerate(names) if h == g]
        want = max(max(max(abs(run[j]), abs(cur[j])) for j in members), floors.get(g, 1e-9))
        assert got[i] == want


def _solve(relax, A, b, x0, tol=1e-12, max_iter=100):
    relax.start_step()
    x = x0
    for k in range(1, max_iter + 1):
        g = A @ x + b
        if np.max(np.abs(g - x)) <= tol:
            relax.end_step()
            return x, k
        x = relax.update(x, g, np.ones_like(x))
    raise AssertionError("no convergence")


def test_aitken_scalar_linear_map_converges_after_one_update():
    A, b = np.array([[-3.0]]), np.array([2.0])  # plain iteration diverges (|a| = 3)
    x, k = _solve(cp.AitkenRelaxation(omega=0.1), A, b, np.zeros(1))
    assert x[0] == pytest.approx(0.5, rel=1e-12) and k <= 3


def test_iqn_ils_converges_in_n_plus_1_updates_and_reuses_columns():
    rng = np.random.default_rng(1)
    n = 5
    A = rng.normal(size=(n, n)) * 0.8 - 1.5 * np.eye(n)  # strongly non-contracting
    b = rng.normal(size=n)
    exact = np.linalg.solve(np.eye(n) - A, b)
    q = cp.IQNILS(omega=0.1, reuse=4, filter_eps=1e-8)
    x, k = _solve(q, A, b, np.zeros(n), tol=1e-10)
    assert np.allclose(x, exact, atol=1e-9) and k <= n + 2
    # the next "macro step" (another right-hand side) profits from the reused columns
    x, k2 = _solve(q, A, b + 1.0, np.zeros(n), tol=1e-10)
    assert np.allclose(x, np.linalg.solve(np.eye(n) - A, b + 1.0), atol=1e-9)
    assert k2 <= 3 < k


def test_iqn_ils_filter_drops_dependent_columns():
    v = np.array([1.0, 2.0, 3.0])
    V = np.column_stack([v, 2.0 * v + 1e-6, [0.0, 1.0, 0.0]])
    W = np.eye(3)
    Vf, Wf = cp.qr_filter(V, W, 1e-2)
    assert Vf.shape[1] == 2 and np.array_equal(Wf, W[:, [0, 2]])
