"""The track–bridge side of the affine coupling: at every communication point it hands the
vehicle an affine model of the rail state at the contacts for the vehicle's coming step, so
that a master without iteration or rollback reproduces the monolithic run (docs/coupling.md).

The track–bridge is linear. For the step t_m → t_{m+1} the rail state at the contacts at
t_{m+1} is ``r̃0 + D·(F_m − F̃_m) + S·F_{m+1}``: ``r̃0`` the free response computed with the
forces F̃_m the track assumed for t_m, ``D`` its sensitivity to those forces (they may
arrive one step late, Jacobi), ``S`` the compliance to the forces at t_{m+1}. A late force is
corrected exactly when it arrives (:meth:`TrackBridgeStepper.correct_last_step`). Arrays:
``r0`` (5, nw, 2) in RAIL_KEYS order; ``S``, ``D`` (5·2nw, 2·2nw), rows (key, wheelset, side),
columns (wheelset, side, [Fz, Fy]); forces (nw, 2, 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import kernels
from .stepping import Prediction, TrackBridgeStepper, Window, _Contacts


@dataclass
class AffineModel:
    """The track's model for the step from ``t``: rail(t + dt) = r0 + D·(F(t) − F_assumed)
    + S·F(t + dt)."""

    t: float
    r0: np.ndarray
    S: np.ndarray
    D: np.ndarray
    F_assumed: np.ndarray

    def rail(self, F_now: np.ndarray) -> np.ndarray:
        """The free response (5, nw, 2) for the true forces ``F_now`` at ``t``."""
        dF = (np.asarray(F_now, float) - self.F_assumed).ravel()
        return self.r0 + (self.D @ dF).reshape(self.r0.shape)


@dataclass
class _Step:
    """What a late force of a committed step needs: its window, contacts and compliance."""

    window: Window
    contacts: _Contacts
    S: np.ndarray
    x: np.ndarray


def rail_of(tb: TrackBridgeStepper, ct: _Contacts, U: np.ndarray, V: np.ndarray
            ) -> np.ndarray:
    """Rail outputs (5·nc, ncol) of window increments U (displacements) and V (velocities)
    (n_w, ncol) at contacts ct, without irregularity: z = uz, vz = v_z + speed·uz',
    y = uy, vy = v_y + speed·uy', phi = rx."""
    gu = np.einsum("ckr,crj->kcj", ct.W, U[ct.rows])
    gv = np.einsum("ckr,crj->kcj", ct.W, V[ct.rows])
    s = tb.speed
    out = np.stack([gu[0], gv[0] + s * gu[1], gu[2], gv[2] + s * gu[3], gu[4]])
    return out.reshape(5 * ct.W.shape[0], -1)


def load_matrix(ct: _Contacts, n: int) -> np.ndarray:
    """(n, 2·nc) window load vectors of the unit forces, columns (wheelset, side, [Fz, Fy])."""
    nc = ct.load.shape[0]
    B = np.zeros((n, 2 * nc))
    for c in range(nc):
        for f in range(2):
            np.add.at(B[:, 2 * c + f], ct.load[c], ct.LW[c, f])
    return B


def D_from_columns(tb: TrackBridgeStepper, p1: Prediction, p2: Prediction) -> np.ndarray:
    """D = d r̃0_{m+2} / d F_{m+1} from the window's cached columns X = K*⁻¹e_d and
    Z = K*⁻¹QK*⁻¹e_d (p1 the step whose forces may be late, p2 the next one, same window):
    D = L·G₂·Z·B₁ − c_C·E·G₂·X·B₁ (docs/coupling.md, Eq. 7)."""
    w = p1.window
    assert w is p2.window and w.Z is not None
    ct1, ct2 = p1.contacts, p2.contacts
    assert ct1.cols is not None
    nc = ct1.load.shape[0]
    rr = np.maximum(w.row_of[ct2.rows], 0)
    cols = ct1.cols
    eye = np.eye(5)

    def fields(A: np.ndarray, use: str) -> np.ndarray:  # the 5 fields at ct2 of ct1's loads
        G = w.gathered(rr, cols, use, A)
        return kernels.compliance_from_block(G, ct2.W, ct1.LW, eye).reshape(5, nc, 2 * nc)

    gz, gx = fields(w.Z, "DZ"), fields(w.X, "DX")
    a1, s = tb.c["a1"], tb.speed
    cC = tb.late_load_coefficients()[1]
    D = np.stack([gz[0], a1 * gz[0] + s * gz[1] - cC * gx[0], gz[2],
                  a1 * gz[2] + s * gz[3] - cC * gx[2], gz[4]])
    return D.reshape(5 * nc, 2 * nc)


def propagate(tb: TrackBridgeStepper, steps: list[tuple[Window, _Contacts]],
              weights: list[float]) -> np.ndarray:
    """Brute force: the rail outputs at the end of ``steps`` (consecutive dt-steps, each its
    window and contacts) per unit force column acting with weight ``weights[j]`` in step j,
    from a state at rest; window changes included (DOFs that leave keep their increment and
    load the new window through −K_io·δu_o). (5·nc, 2·nc)."""
    c, dt, g = tb.c, tb.dt, tb.gamma
    nc = 2 * tb.n_wheelsets
    j0 = int(np.flatnonzero(np.asarray(weights) != 0.0)[0])
    cur = steps[j0][0]
    du = dv = da = np.zeros((cur.dofs.size, 2 * nc))
    held: np.ndarray | None = None
    for j in range(j0, len(steps)):
        w, ct = steps[j]
        if w is not cur:
            full_u = np.zeros((tb.n, 2 * nc)) if held is None else held.copy()
            full_u[cur.dofs] = du
            full_v = np.zeros((tb.n, 2 * nc))
            full_v[cur.dofs] = dv
            full_a = np.zeros((tb.n, 2 * nc))
            full_a[cur.dofs] = da
            held = full_u
            du, dv, da = full_u[w.dofs], full_v[w.dofs], full_a[w.dofs]
            cur = w
        rhs = w.M @ (c["a0"] * du + c["a2"] * dv + c["a3"] * da)
        if w.C.nnz:
            rhs += w.C @ (c["a1"] * du + c["a4"] * dv + c["a5"] * da)
        if held is not None:
            out = held.copy()
            out[w.dofs] = 0.0
            if np.any(out):
                rhs -= tb.K[w.dofs] @ out
        if weights[j] != 0.0:
            rhs += weights[j] * load_matrix(ct, w.dofs.size)
        u1 = w.factor.solve(np.ascontiguousarray(rhs))
        w.stats["column_solves"] += rhs.shape[1]
        a1 = c["a0"] * (u1 - du) - c["a2"] * dv - c["a3"] * da
        v1 = dv + dt * ((1 - g) * da + g * a1)
        du, dv, da = u1, v1, a1
    return rail_of(tb, steps[-1][1], du, dv)


def initial_sensitivity(tb: TrackBridgeStepper, x0: np.ndarray, p1: Prediction
                        ) -> np.ndarray:
    """D_0 = d r̃0_1 / d F_0 through the static initialization (u0, v0 linear in F_0, a0 = 0)
    and the free first step p1. (5·nc, 2·nc)."""
    w0 = tb.window
    assert w0 is not None
    nc = 2 * tb.n_wheelsets
    U, V, A = (np.zeros((w0.dofs.size, 2 * nc)) for _ in range(3))
    for j in range(2 * nc):
        e = np.zeros(2 * nc)
        e[j] = 1.0
        U[:, j], V[:, j], A[:, j] = tb._initial_state(w0, x0, e.reshape(-1, 2, 2))
    w = p1.window
    if w is not w0:
        maps = []
        for M in (U, V, A):
            full = np.zeros((tb.n, 2 * nc))
            full[w0.dofs] = M
            maps.append(full[w.dofs])
        U, V, A = maps
    c = tb.c
    rhs = w.M @ (c["a0"] * U + c["a2"] * V + c["a3"] * A)
    if w.C.nnz:
        rhs += w.C @ (c["a1"] * U + c["a4"] * V + c["a5"] * A)
    U1 = w.factor.solve(np.ascontiguousarray(rhs))
    w.stats["column_solves"] += 2 * nc
    A1 = c["a0"] * (U1 - U) - c["a2"] * V - c["a3"] * A
    V1 = V + tb.dt * ((1 - tb.gamma) * A + tb.gamma * A1)
    return rail_of(tb, p1.contacts, U1, V1)


class AffineTrack:
    """The track's side of the affine coupling, on a :class:`TrackBridgeStepper`.

    :meth:`start` after the static initialization, then :meth:`step` once per dt with the
    vehicle's latest forces, contact positions and their time: forces of the track's own
    time t_m are late (Jacobi, Gauss–Seidel track first: corrected), forces of t_{m+1} are
    fresh (Gauss–Seidel vehicle first). Positions are extrapolated at the train's constant
    speed from the last ones received.
    """

    def __init__(self, tb: TrackBridgeStepper) -> None:
        tb.enable_affine()
        self.tb = tb
        self.dt = tb.dt
        self.tol_t = 1e-6 * tb.dt
        nw = tb.n_wheelsets
        self.x_ref = (np.zeros(nw), 0.0)
        zero = np.zeros((nw, 2, 2))
        self.hist = [zero, zero, zero]
        self.F_assumed = zero
        self.last: _Step | None = None
        self.x0 = np.zeros(nw)
        self.monitors = np.zeros(len(tb.channels()))
        self.monitor_time = 0.0
        self.model: AffineModel | None = None
        #: solves of the late-force corrections and brute-force D's made (counters)
        self.stats = {"corrections": 0, "D_brute_force": 0}

    def xpos(self, m: int) -> np.ndarray:
        """Contact positions at t_m, extrapolated at the train speed."""
        x, tx = self.x_ref
        return x + self.tb.speed * (m * self.dt - tx)

    def start(self, x0: np.ndarray, F0: np.ndarray, sensitivity: bool = True
              ) -> dict[str, np.ndarray]:
        """Static initialization under F0 (nw, 2, 2) at x0 (the stepper's ``initialize``)
        and the model of the first step; ``sensitivity`` computes its D (through the static
        state: 2·2nw static solves), else D = 0. Returns the rail outputs."""
        tb = self.tb
        x0 = np.asarray(x0, float)
        F0 = np.asarray(F0, float)
        rail = tb.initialize(x0, F0[..., 0], F0[..., 1])
        self.x0, self.x_ref = x0.copy(), (x0.copy(), 0.0)
        self.hist = [F0, F0, F0]
        self.F_assumed = F0.copy()
        self.last = None
        self.monitors, self.monitor_time = tb.monitor_vector(), 0.0
        p1 = tb.predict(self.dt, self.xpos(1))
        D = initial_sensitivity(tb, x0, p1) if sensitivity else np.zeros_like(p1.S)
        self.model = AffineModel(0.0, p1.r0.copy(), p1.S, D, F0.copy())
        return rail

    def step(self, F: np.ndarray, t_force: float, x: np.ndarray) -> AffineModel:
        """One step t_m → t_{m+1} with the vehicle's forces F (nw, 2, 2) and contact
        positions x of time ``t_force`` (t_m: late, t_{m+1}: fresh); the model of the next
        step. ValueError for forces of any other time."""
        tb = self.tb
        m = tb.step_index
        tm = m * self.dt
        F = np.asarray(F, float)
        if abs(t_force - tm) <= self.tol_t:                   # late (Jacobi, GS track first)
            if not np.array_equal(F, self.F_assumed):
                if self.last is None:                          # t = 0: the static state
                    tb.initialize(self.x0, F[..., 0], F[..., 1])
                else:
                    s = self.last
                    tb.correct_last_step(s.window, s.contacts, s.S, F - self.F_assumed)
                    self.stats["corrections"] += 1
            self.hist = [self.hist[1], self.hist[2], F]
            F_step = 3.0 * self.hist[2] - 3.0 * self.hist[1] + self.hist[0]
            self.monitors, self.monitor_time = tb.monitor_vector(), tm
            fresh = False
        elif abs(t_force - (tm + self.dt)) <= self.tol_t:     # fresh (GS vehicle first)
            F_step = F.copy()
            self.hist = [self.hist[1], self.hist[2], F]
            fresh = True
        else:
            raise ValueError(
                f"the vehicle's forces are of t = {t_force:.9g} s, but the track–bridge is "
                f"at t = {tm:.9g} s: the affine coupling takes the forces of the track's "
                f"time (late) or of the end of the step (fresh), not of t = {t_force:.9g} s")
        self.x_ref = (np.asarray(x, float).copy(), float(t_force))
        p1 = tb.predict(self.dt, self.xpos(m + 1))
        tb.finish(p1, F_step)
        tb.commit()
        self.last = _Step(p1.window, p1.contacts, p1.S, p1.x.copy())
        self.F_assumed = F_step.copy()
        if fresh:
            self.monitors, self.monitor_time = tb.monitor_vector(), tm + self.dt
        p2 = tb.predict(self.dt, self.xpos(m + 2))
        if p2.window is p1.window:
            D = D_from_columns(tb, p1, p2)
        else:                                    # the window moved between the two steps
            D = propagate(tb, [(p1.window, p1.contacts), (p2.window, p2.contacts)],
                          [1.0, 0.0])
            self.stats["D_brute_force"] += 1
        self.model = AffineModel(tm + self.dt, p2.r0.copy(), p2.S, D, F_step.copy())
        return self.model

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict[str, Any]:
        """The coupling's state beside the stepper's (arrays copied)."""
        mdl = self.model
        last = self.last
        return {"x_ref": [self.x_ref[0].copy(), self.x_ref[1]],
                "hist": [h.copy() for h in self.hist], "F_assumed": self.F_assumed.copy(),
                "x0": self.x0.copy(), "monitors": self.monitors.copy(),
                "monitor_time": self.monitor_time,
                "last": None if last is None else {
                    "window": [last.window.lo, last.window.hi], "x": last.x.copy(),
                    "S": last.S.copy()},
                "model": None if mdl is None else {
                    "t": mdl.t, "r0": mdl.r0.copy(), "S": mdl.S.copy(), "D": mdl.D.copy(),
                    "F_assumed": mdl.F_assumed.copy()}}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state` (after the stepper's own ``set_state``)."""
        tb = self.tb
        self.x_ref = (np.array(state["x_ref"][0], float), float(state["x_ref"][1]))
        self.hist = [np.array(h, float) for h in state["hist"]]
        self.F_assumed = np.array(state["F_assumed"], float)
        self.x0 = np.array(state["x0"], float)
        self.monitors = np.array(state["monitors"], float)
        self.monitor_time = float(state["monitor_time"])
        last = state["last"]
        if last is None:
            self.last = None
        else:
            w = tb._get_window(float(last["window"][0]), float(last["window"][1]))
            x = np.array(last["x"], float)
            self.last = _Step(w, tb._contact_tables(w, x), np.array(last["S"], float), x)
        mdl = state["model"]
        self.model = None if mdl is None else AffineModel(
            float(mdl["t"]), np.array(mdl["r0"], float), np.array(mdl["S"], float),
            np.array(mdl["D"], float), np.array(mdl["F_assumed"], float))
