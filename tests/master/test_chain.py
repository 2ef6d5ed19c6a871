"""The chain rule of the interface Jacobian (orchestrator.master.loop.chain_links and
Loop.interface_jacobian) on two linear FMUs, against the Jacobian of the composed map.

Reference (linear algebra, not the master's bookkeeping): FMU A's outputs are y_A = P_A·u_A,
FMU B's are y_B = P_B·u_B. In a Gauss–Seidel sweep A → B the iterates are B's outputs
x = (y_B0, y_B1); A reads u_A = (x0, x0, x1) (two inputs share one source), B reads
u_B = y_A. So G(x) = y_B = P_B·P_A·E·x with E the 3×2 selection, and dG/dx = P_B·P_A·E.
Jacobi (both FMUs read iterates): the iterates are all four outputs, G = (P_A·E_A·x,
P_B·E_B·x).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from orchestrator.master.loop import Loop, chain_links

RNG = np.random.default_rng(7)
P_A = RNG.normal(size=(2, 3))
P_A[1, 2] = 0.0            # an undeclared partial derivative (zero, not exported)
P_B = RNG.normal(size=(2, 2))
SOURCES = ["A.y0", "A.y1", "B.y0", "B.y1"]
CONN_SRC = np.array([2, 2, 3, 0, 1])          # A.in0, A.in1 ← B.y0; A.in2 ← B.y1; B ← A
IN_CONN = {"A": np.array([0, 1, 2]), "B": np.array([3, 4])}
SRC_OF = {"A": np.array([0, 1]), "B": np.array([2, 3])}


class LinearFMU:
    """get_real_vr of the partial derivatives: value reference → entry of P."""

    def __init__(self, P: np.ndarray, first_vr: int) -> None:
        self.entries = {first_vr + k: P[r, c] for k, (r, c) in enumerate(np.argwhere(P))}
        self.rows_cols = [(r, c) for r, c in np.argwhere(P)]
        self.vrs = tuple(self.entries)

    def get_real_vr(self, vrs: tuple[int, ...]) -> np.ndarray:
        return np.array([self.entries[v] for v in vrs])


def _jacobian(backward: np.ndarray, it_src: np.ndarray) -> np.ndarray:
    fmus = {"A": LinearFMU(P_A, 100), "B": LinearFMU(P_B, 200)}
    partials = {n: (np.array([r for r, _ in f.rows_cols]), np.array([c for _, c in f.rows_cols]),
                    f.vrs) for n, f in fmus.items()}
    x_pos = np.full(len(SOURCES), -1)
    x_pos[it_src] = np.arange(it_src.size)
    plan = SimpleNamespace(in_conn=IN_CONN, conn_src=CONN_SRC, src_of=SRC_OF, sources=SOURCES)
    loop = SimpleNamespace(plan=plan, it_src=it_src, slaves=fmus,
                           jac=chain_links(plan, ["A", "B"], partials, backward, x_pos))
    return Loop.interface_jacobian(loop)  # type: ignore[arg-type]


def test_gauss_seidel_chain_matches_the_composed_map():
    backward = np.array([True, True, True, False, False])
    E = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    J = _jacobian(backward, np.array([2, 3]))
    assert J.shape == (2, 2)
    np.testing.assert_allclose(J, P_B @ P_A @ E, rtol=1e-14, atol=1e-14)
    # the shared source: column 0 of A's block is the sum of its two inputs' partials
    assert chain_links(SimpleNamespace(in_conn=IN_CONN, conn_src=CONN_SRC, src_of=SRC_OF),
                       ["A", "B"], {"A": (np.array([0, 0]), np.array([0, 1]), (1, 2)),
                                    "B": (np.zeros(0, int), np.zeros(0, int), ())},
                       backward, np.array([-1, -1, 0, 1]))[0].back_unique is False


def test_jacobi_chain_matches_the_composed_map():
    backward = np.ones(5, dtype=bool)
    J = _jacobian(backward, np.arange(4))
    E_A = np.zeros((3, 4))
    E_A[[0, 1, 2], [2, 2, 3]] = 1.0
    E_B = np.zeros((2, 4))
    E_B[[0, 1], [0, 1]] = 1.0
    np.testing.assert_allclose(J, np.vstack([P_A @ E_A, P_B @ E_B]), rtol=1e-14, atol=1e-14)
