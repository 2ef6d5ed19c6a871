"""Multibody train model (``train.model = "multibody"``): n uncoupled 31-DOF cars.

Call order (one step of a co-simulation or of the monolithic solver)::

    model = VehicleModel.from_params(sections)        # static equilibrium, t = 0
    x = model.contact_x(t + dt)                       # where the track must sample the rail
    out = model.trial_step(dt, rail, jacobian=True)   # any number of times (iteration)
    model.commit()                                    # accept the last trial
    # or: out = model.step(dt, rail)                  # trial + commit
    s = model.get_state(); ...; model.set_state(s)    # rollback, bit-identical afterwards
    model.monitors()                                  # accelerations, Q/P, ΔP/P at the state

Each step solves the vehicle's Newmark equations at t+dt with the rail state at t+dt by
Newton iteration (Hertz contact and creep forces evaluated implicitly at the end of the step)
until the largest displacement increment is below ``contact.newton_tol`` (m or rad).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import contact_kernel
from .car import N_DOF, WHEELSET_DOF0, car_matrices, wheelset_offsets
from .contact import RAIL_VARS, KernelConsts, WheelRailContact
from .newmark import Newmark, StepClock
from .params import CarParams, ContactParams, car_params, contact_params
from .stepping import (
    ContactOutput,
    Integrator,
    TrialCommit,
    flat_rail,
    gravity_from_sections,
    rail_arrays,
    speed_from_sections,
)

_NB = WHEELSET_DOF0                  # body + bogie DOFs of a car (eliminated, linear)
_JDOF = np.array([0, 2, 3, 1])       # wheelset DOFs of the Jacobian pass' Newton directions
_LIN_DQ = 1e-11     # final forces by linear update if the last increment is below this (m)
_LIN_GAP = 1e-8     # ... and every wheel is this far from the contact/no-contact switch (m)

_WS = np.arange(WHEELSET_DOF0, N_DOF)  # the 16 wheelset DOFs of a car
# index arrays scattering per-wheelset 4×4 blocks into a car's 31×31 matrix
_K4 = np.arange(4)
_BR = WHEELSET_DOF0 + 4 * _K4[:, None, None] + _K4[None, :, None]   # (wheelset, row, 1)
_BC = WHEELSET_DOF0 + 4 * _K4[:, None, None] + _K4[None, None, :]   # (wheelset, 1, col)


def _solve1_wrapped(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.solve(a, b[..., None])[..., 0]


_solve1: Callable[[np.ndarray, np.ndarray], np.ndarray] = _solve1_wrapped
try:   # the gufunc behind np.linalg.solve, without its per-call Python wrapper (≈ 4 µs)
    from numpy.linalg._umath_linalg import solve1 as _gufunc_solve1

    _solve1 = _gufunc_solve1
except ImportError:  # pragma: no cover - other numpy layouts
    pass


def _solve_min_norm(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A x = b (stacked as numpy.linalg.solve); a singular A (a car without longitudinal
    or lateral primary springs has rigid-body modes that no static load excites) gets the
    minimum-norm solution, which leaves those modes where they are."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(A) @ b


@dataclass(frozen=True)
class _StepData:
    """Everything of a step that depends on dt only (cached per dt).

    ``J0 = c_q·M + c_v·C + K`` is the constant part of the Newton matrix of one car. The
    contact adds to the 16 wheelset DOFs only, and the 15 body/bogie DOFs enter linearly, so
    they are eliminated once: with A = J0 partitioned into b (body, bogies) and w (wheelsets),
    ``S = A_ww − A_wb A_bb⁻¹ A_bw`` (16×16), ``HP = [(A_wb A_bb⁻¹)ᵀ | −A_bb⁻ᵀ]`` (15, 31) and
    ``GT = (A_bb⁻¹ A_bw)ᵀ`` (16, 15). A Newton step is then the 16×16 solve
    (S − ∂Q/∂q) dq_w = A_wb A_bb⁻¹ R_b − R_w, dq_b = −A_bb⁻¹ (R_b + A_bw dq_w) — the same
    increment as the 31×31 solve. ``newton`` / ``jac`` are the contact kernel constants with
    the derivative directions e_q + c_v·e_v of the wheelset DOFs (y, z, φ, ψ), resp. those of
    (φ, ψ, z) followed by the pure wheelset y and ẏ: z, y, ẏ are the negated derivatives
    w.r.t. the rail inputs z, y, vy, and y + c_v·ẏ completes the Newton directions.
    """

    nm: Newmark
    dt: float
    c_q: float
    c_v: float
    gamma: float
    k_a: float            # 1/(2β) − 1
    g1: float             # 1 − γ
    h2: float             # dt²/2
    J0: np.ndarray
    S: np.ndarray
    S_blocks: np.ndarray  # S at the wheelset-block entries of S_e, tiled over the cars
    S_blocks_j: np.ndarray  # the same in the Jacobian-pass direction order
    HP: np.ndarray
    GT: np.ndarray
    newton: KernelConsts
    jac: KernelConsts


class VehicleModel(TrialCommit):
    """Train of ``n_cars`` identical, uncoupled cars at constant speed ``speed`` (m/s).

    Wheelsets are numbered front to rear over the whole train (car 1 = front car, its front
    wheelset at ``start_position`` at t = 0; car centres ``vehicle.car_length`` apart);
    ``n_wheelsets = 4·n_cars``. State arrays ``q, v, a`` have shape (n_cars, 31) (see
    :mod:`fmu_vehicle.car` for the DOF order), displacements from the unstressed
    configuration with the wheels just touching the undisplaced rail.

    Rail inputs used: ``z`` (normal approach), ``y`` (relative lateral displacement: rolling
    radius, creep) and ``vy`` (lateral creepage). ``vz`` and ``phi`` are accepted but do not
    enter the forces (no contact damping; for a cone on a crowned rail the contact angle is set
    by the wheel, see :mod:`fmu_vehicle.geometry`): their Jacobian columns are zero.
    Cars are independent (no couplers). All cars are evaluated together (numpy over cars and
    wheels): one Newton iteration is one pass of the contact kernel (forces and their exact
    derivatives, :meth:`WheelRailContact.kernel`) and a batched 16×16 solve per car — the
    Newton matrix reduced to the wheelset DOFs, the linear body/bogie DOFs being eliminated
    once per dt (:class:`_StepData`); the increments are those of the full 31×31 system.
    When the last increment is ≤ 1e-11 m and no wheel is within 1e-8 m of lifting off or
    landing, the returned forces are the first-order update F + (∂F/∂q)·dq from the last
    iterate instead of a further kernel pass (remainder ≲ 1e-13 of the wheel load, below
    the round-off of the force formulas themselves).
    """

    def __init__(self, car: CarParams, contact: ContactParams, n_cars: int, speed: float,
                 x_front: float = 0.0, gravity: float = 9.81,
                 integrator: Integrator | None = None) -> None:
        if n_cars < 1:
            raise ValueError(f"n_cars = {n_cars}: must be >= 1")
        self.car, self.cp = car, contact
        self.n_cars = int(n_cars)
        self.n_wheelsets = 4 * self.n_cars
        self.speed = float(speed)
        self.gravity = float(gravity)
        self.integrator = integrator or Integrator()
        mats = car_matrices(car, gravity)
        self.M, self.C, self.K, self.f_gravity = mats.M, mats.C, mats.K, mats.f_gravity
        self.contact = WheelRailContact(contact, speed)
        offs = wheelset_offsets(car)
        centres = x_front - offs[0] - car.car_length * np.arange(self.n_cars)
        self.x0 = (centres[:, None] + offs[None, :]).ravel()
        self._steps: dict[float, _StepData] = {}
        self._monitor_names: list[str] | None = None
        #: the step's Newton loop compiled (fmu_vehicle.contact_kernel.newton) with numba;
        #: False runs the numpy loop (the reference the tests compare)
        self.compiled = True
        if not np.array_equal(np.diag(np.diag(self.M)), self.M):
            raise ValueError("the multibody car mass matrix must be diagonal")
        self.static_wheel_load = car.total_mass * gravity / 8.0
        self.n_dofs = self.M.shape[0] * self.n_cars
        self._mdiag = np.tile(np.diag(self.M), (self.n_cars, 1))
        self._CT = np.ascontiguousarray(self.C.T)
        self._KT = np.ascontiguousarray(self.K.T)
        self._fg = np.tile(self.f_gravity, (self.n_cars, 1))
        self._K1 = self.contact.consts(self.n_wheelsets)
        self._init_buffers()
        self.clock = StepClock(0.0)
        self.reset_static()

    def reset_static(self, rail: Mapping[str, Any] | None = None) -> None:
        """Put the train at rest in static equilibrium on a rigid rail state (default flat);
        the time is unchanged."""
        u = rail_arrays(rail, self.n_wheelsets) if rail is not None else self._flat
        self.q, self.v, self.a = self.static_equilibrium(u)
        ev = self.contact.evaluate(self._ws(self.q), self._ws(self.v), u, derivatives=False)
        self._last = (ev.Fz.copy(), ev.Fy.copy(), self.a.copy())
        self._pending: tuple | None = None
        self._last_trial: tuple | None = None    # for last_jacobian()

    @classmethod
    def from_params(cls, sections: Mapping[str, Mapping[str, Any]]) -> VehicleModel:
        """Build from validated scenario sections ``train``, ``vehicle``, ``contact`` and
        ``simulation`` (``speed``, ``gamma``, ``beta``, ``gravity``)."""
        tr = sections["train"]
        return cls(car_params(dict(sections["vehicle"])), contact_params(dict(sections["contact"])),
                   n_cars=int(tr.get("n_cars") or 1), speed=speed_from_sections(sections),
                   x_front=float(tr.get("start_position") or 0.0),
                   gravity=gravity_from_sections(sections),
                   integrator=Integrator.from_sections(sections))

    # ----------------------------------------------------------------- helpers
    @property
    def _flat(self) -> dict[str, np.ndarray]:
        return flat_rail(self.n_wheelsets)

    def _ws(self, q: np.ndarray) -> np.ndarray:
        """Wheelset DOFs (n_wheelsets, 4) [y, z, φ, ψ] from car arrays (n_cars, 31)."""
        return q[:, WHEELSET_DOF0:].reshape(self.n_wheelsets, 4)

    def _scatter_Q(self, Q: np.ndarray) -> np.ndarray:
        f = np.zeros((self.n_cars, N_DOF))
        f[:, WHEELSET_DOF0:] = Q.reshape(self.n_cars, 16)
        return f

    def _contact_jac(self, dQ: np.ndarray) -> np.ndarray:
        """(n_cars, 31, 31) with the wheelset 4×4 blocks of dQ (n_wheelsets, 4, 4)."""
        Jc = np.zeros((self.n_cars, N_DOF, N_DOF))
        Jc[:, _BR, _BC] = dQ.reshape(self.n_cars, 4, 4, 4)
        return Jc

    def _init_buffers(self) -> None:
        """Gather/scatter indices of the contact kernel and work arrays of the iteration.

        The kernel's wheel index is p = 2·(4·car + wheelset) + side. Scatters go through
        ``ufunc.at`` / fancy assignment with flat indices (``ufunc.at`` also sums the two
        wheels of a wheelset), cheaper than strided block views for these small arrays.
        """
        nc, nw = self.n_cars, self.n_wheelsets
        n = 2 * nw
        i = np.repeat(np.arange(nw), 2)                # wheelset of wheel p
        c, w = i // 4, i % 4
        s = np.tile(np.arange(2), nw)                  # side of wheel p
        k4, k3 = np.arange(4), np.arange(3)
        base = c * N_DOF + WHEELSET_DOF0 + 4 * w       # into a flat car array (n_cars·31)
        self._iq = base[None, :] + k4[:, None]         # gather y, z, φ, ψ: (4, n)
        self._iv = base[None, :] + np.array([0, 2, 3])[:, None]   # gather ẏ, φ̇, ψ̇: (3, n)
        self._ir = np.arange(3 * n).reshape(3, n)      # gather rail z, y, vy: (3, n)
        self._gather: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._scQ = np.zeros((4 * n, nc * N_DOF))      # Q contributions (dof, p) → R rows
        self._scQ[np.arange(4 * n), self._iq.ravel()] = 1.0
        # Se[c, 4w + i, 4w + j] ← ∂Q_i/∂q_j (wheelset)
        self._sS = np.ascontiguousarray(((c * 256 + (4 * w) * 17)[None, None, :]
                                         + 16 * k4[:, None, None] + k4[None, :, None])[..., ::2])
        # same for the Jacobian pass, whose Newton directions (Y, Φ, Ψ, Z) are the DOFs _JDOF
        self._sSj = ((c * 256 + (4 * w) * 17)[None, None, :] + 16 * k4[:, None, None]
                     + _JDOF[None, :, None])[..., ::2]
        # A[c, 4w + 2s + f, 4w + d] ← d(Fy, Fz)[k, d, p], f = 1 − k (rows Fz, Fy)
        self._sA = (c * 256 + 16 * (4 * w + 2 * s) + 4 * w)[None, None, :] \
            + 16 * (1 - np.arange(2))[:, None, None] + _JDOF[None, :, None]
        # B[c, 4w + dof, 6w + 3s + k] ← dQ[dof, 4 + k, p]
        self._sB = (c * 384 + 24 * 4 * w + 6 * w + 3 * s)[None, None, :] \
            + 24 * k4[:, None, None] + k3[None, :, None]
        # Jc[c, 4w + 2s + f, 6w + 3s + k] += d(Fy, Fz)[k', 4 + k, p], f = 1 − k'
        self._sD = (c * 384 + 24 * (4 * w + 2 * s) + 6 * w + 3 * s)[None, None, :] \
            + 24 * (1 - np.arange(2))[:, None, None] + k3[None, :, None]
        # full[(c, 16 rows), (c, w', s', k5)] ← Jc[c, row, (w', s', k3)], k5 = (0, 2, 3)[k3]
        cc = np.arange(nc)[:, None, None, None]
        row = np.arange(16)[None, :, None, None]
        ws = np.arange(8)[None, None, :, None]
        k5 = np.array([0, 2, 3])[None, None, None, :]
        self._sF = ((16 * cc + row) * (10 * nw) + 40 * cc + 5 * ws + k5).ravel()
        self._Se = np.empty((nc, 16, 16))
        self._dq = np.empty((nc, N_DOF))
        self._A = np.zeros((nc, 16, 16))               # ∂(Fz, Fy)/∂q_w, block diagonal
        self._B = np.zeros((nc, 16, 24))               # ∂Q/∂(rail z, y, vy), block diagonal

    def _indices(self, D: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gather indices replicated D times: (4, D, n), (3, D, n), (3, D, n)."""
        g = self._gather.get(D)
        if g is None:
            iq, iv, ir = (np.ascontiguousarray(
                np.broadcast_to(ix[:, None, :], (ix.shape[0], D, ix.shape[1])))
                for ix in (self._iq, self._iv, self._ir))
            g = self._gather[D] = (iq, iv, ir)
        return g

    def _step_data(self, dt: float) -> _StepData:
        """The :class:`_StepData` of step size dt (built on first use, cached)."""
        sd = self._steps.get(dt)
        if sd is not None:
            return sd
        if len(self._steps) > 16:         # variable step sizes: keep the cache small
            self._steps.clear()
        nm = Newmark(dt, self.integrator.gamma, self.integrator.beta)
        J0 = self.M * nm.c_q + self.C * nm.c_v + self.K
        Abb, Abw = J0[:_NB, :_NB], J0[:_NB, _NB:]
        Awb, Aww = J0[_NB:, :_NB], J0[_NB:, _NB:]
        Pb = np.linalg.inv(Abb)
        G = Pb @ Abw
        H = Awb @ Pb
        P = np.zeros((8, 4))
        P[_K4, _K4] = 1.0
        P[4 + _K4, _K4] = nm.c_v
        Pj = np.zeros((8, 5))                       # (Φ, Ψ, Z, y, ẏ): the last three are the
        Pj[:, :3] = P[:, [2, 3, 1]]                 # (negated) rail z, y, vy directions, and
        Pj[[0, 4], [3, 4]] = 1.0                    # Y = y + c_v·ẏ
        nw = self.n_wheelsets
        S = np.broadcast_to(Aww - Awb @ G, (self.n_cars, 16, 16)).copy()
        sd = _StepData(nm=nm, dt=float(dt), c_q=nm.c_q, c_v=nm.c_v, gamma=nm.gamma,
                       k_a=0.5 / nm.beta - 1.0, g1=1.0 - nm.gamma, h2=0.5 * dt**2, J0=J0,
                       S=S, S_blocks=S.reshape(-1)[self._sS],
                       S_blocks_j=S.reshape(-1)[self._sSj],
                       HP=np.ascontiguousarray(np.hstack([H.T, -Pb.T])),
                       GT=np.ascontiguousarray(G.T), newton=self.contact.consts(nw, P),
                       jac=self.contact.consts(nw, Pj))
        self._steps[dt] = sd
        return sd

    def _rail_inputs(self, rail: Mapping[str, Any]) -> np.ndarray:
        """Rail z, y, vy as one (3, 2·n_wheelsets) array; validates like :func:`rail_arrays`."""
        shape = (self.n_wheelsets, 2)
        out = np.zeros((3, 2 * self.n_wheelsets))
        j = 0
        for k in RAIL_VARS:
            val = rail[k] if k in rail else None
            used = k != "vz" and k != "phi"
            if val is None:
                if k == "z" or k == "vz":
                    raise KeyError(f"rail input lacks {k!r} (arrays of shape {shape})")
            else:
                a = np.asarray(val, dtype=float)
                if a.shape != shape:
                    a = np.broadcast_to(a, shape)
                if used:
                    out[j] = a.reshape(-1)
            j += used
        return out

    def _forces(self, q: np.ndarray, v: np.ndarray, r3: np.ndarray, K: KernelConsts,
                generalized: bool = True) -> tuple:
        """Contact kernel (``F, dF, N, dn``) at car states q, v (n_cars, 31), rail r3 (3, n)."""
        iq, iv, ir = self._indices(K.shape[0])
        return self.contact.kernel(q.take(iq), v.take(iv), r3.take(ir), K, generalized)

    # ----------------------------------------------------------------- statics
    def static_equilibrium(self, rail: Mapping[str, Any] | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, a) at rest under gravity on a rigid rail (default: flat, undisplaced).

        Damped Newton on K q = f_g + Q(q, 0) from a linear-suspension start with the wheelsets
        seated on the rails; converged to 1e-2·``newton_tol``.
        """
        u = rail_arrays(rail, self.n_wheelsets) if rail is not None else self._flat
        p = self.cp
        dz0 = p.G * self.static_wheel_load ** (2.0 / 3.0)
        # start: wheelsets seated on the rails (mean level, cross level as roll, mean lateral)
        q = np.zeros((self.n_cars, N_DOF))
        ws = np.zeros((self.n_wheelsets, 4))
        ws[:, 0] = u["y"].mean(axis=1)
        ws[:, 1] = dz0 + u["z"].mean(axis=1)
        ws[:, 2] = (u["z"][:, 1] - u["z"][:, 0]) / (2.0 * p.b)
        q[:, WHEELSET_DOF0:] = ws.reshape(self.n_cars, 16)
        free = np.setdiff1d(np.arange(N_DOF), _WS)
        Kff = self.K[np.ix_(free, free)]
        rhs = self.f_gravity[free][None, :] - q[:, _WS] @ self.K[np.ix_(free, _WS)].T
        q[:, free] = _solve_min_norm(Kff, rhs.T).T
        zero = np.zeros_like(q)
        cap = 2.0 * dz0            # damped Newton: wheelset steps limited while contacts settle
        for _ in range(200):
            ev = self.contact.evaluate(self._ws(q), self._ws(zero), u)
            assert ev.dQ_dw is not None
            R = q @ self.K.T - self.f_gravity - self._scatter_Q(ev.Q)
            J = self.K[None] - self._contact_jac(ev.dQ_dw[..., :4])
            dq = _solve_min_norm(J, -R[..., None])[..., 0]
            big = np.max(np.abs(dq[:, _WS]))
            if big > cap:
                dq *= cap / big
            q = q + dq
            if np.max(np.abs(dq)) < 1e-2 * p.tol:
                break
        else:
            raise RuntimeError("static equilibrium: Newton did not converge")
        return q, zero.copy(), zero.copy()

    def linearized_matrices(self, rail: Mapping[str, Any] | None = None
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, C_t, K_t) of one car, each (n_cars, 31, 31), linearized at the committed state:
        suspension plus contact stiffness −∂Q/∂q and creep damping −∂Q/∂v (for eigenvalue
        and stability analyses; rail state default flat)."""
        u = rail_arrays(rail, self.n_wheelsets) if rail is not None else self._flat
        ev = self.contact.evaluate(self._ws(self.q), self._ws(self.v), u)
        assert ev.dQ_dw is not None
        Kt = self.K[None] - self._contact_jac(ev.dQ_dw[..., :4])
        Ct = self.C[None] - self._contact_jac(ev.dQ_dw[..., 4:])
        return np.broadcast_to(self.M, Kt.shape).copy(), Ct, Kt

    # ----------------------------------------------------------------- API
    def contact_x(self, t: float) -> np.ndarray:
        """x (m) of every wheelset's contacts at time t (s), shape (n_wheelsets,), front first."""
        return self.x0 + self.speed * t

    @property
    def time(self) -> float:
        """Time (s) of the committed state."""
        return self.clock.t

    def trial_step(self, dt: float, rail: Mapping[str, Any],
                   jacobian: bool = False) -> ContactOutput:
        """Solve the step t → t+dt with the rail state at t+dt, without committing it.

        Returns forces at t+dt; with ``jacobian`` also d(Fz, Fy)/d(rail inputs).
        Raises RuntimeError if Newton does not converge within ``newton_max_iter``.
        """
        r3 = self._rail_inputs(rail)
        sd = self._step_data(float(dt))
        nw = self.n_wheelsets
        h, c_q, gam = sd.dt, sd.c_q, sd.gamma
        q0, v0, a0 = self.q, self.v, self.a
        dtv0 = h * v0
        ka0 = sd.k_a * a0
        ga0 = sd.g1 * a0
        q = q0 + dtv0 + sd.h2 * a0                      # Newmark predictor
        tol = self.cp.tol
        if contact_kernel.COMPILED and self.compiled:
            iq, iv, ir = self._indices(sd.newton.shape[0])
            q, n_iter, big, F, dF, dn, dq = contact_kernel.newton(
                q, q0, dtv0, ka0, ga0, v0, c_q, h, gam, self._mdiag, self._CT, self._KT,
                self._fg, iq, iv, ir, r3, sd.newton.fwd_stack, sd.newton.der_stack, sd.S,
                self._sS, sd.S_blocks, sd.HP, sd.GT, tol, self.cp.max_iter)
            if big != big:                               # singular matrix (NaN increments)
                raise np.linalg.LinAlgError("singular vehicle Newton matrix")
            if n_iter > self.cp.max_iter:
                raise RuntimeError(
                    f"vehicle step at t={self.clock.time_after(dt):.6g} s: Newton did not "
                    f"converge in {self.cp.max_iter} iterations (last increment {big:.3g})")
        else:
            q, n_iter, big, F, dF, dn, dq = self._newton_numpy(q, q0, v0, dtv0, ka0, ga0,
                                                               r3, sd, dt)
        a = (q - q0 - dtv0) * c_q - ka0
        v = v0 + h * (ga0 + gam * a)
        if not jacobian and big <= _LIN_DQ and abs(dn[0]).min() > _LIN_GAP:
            # forces at q + dq to first order from the last iteration (dv = c_v·dq); the
            # remainder ½F''dq² is below 1e-13 of the wheel load (|dq| ≤ 1e-11 m, no wheel
            # within 1e-8 m of lifting) — the exact evaluation would cost a kernel pass.
            F3 = F[:3, 0] + (dF[:3] * dq.take(self._iq)).sum(1)
        else:
            F, dF, _, _ = self._forces(q, v, r3, sd.jac if jacobian else self._K1,
                                       generalized=False)
            F3 = F[:, 0]
        shape = (nw, 2)
        Fx, Fy, Fz = -F3[0].reshape(shape), -F3[1].reshape(shape), -F3[2].reshape(shape)
        t1 = self.clock.time_after(dt)
        out = ContactOutput(t=t1, x=self.contact_x(t1), Fz=Fz, Fy=Fy, Fx=Fx,
                            iterations=n_iter)
        if jacobian:
            out.jacobian = self._rail_jacobian(dF, sd)
        self._pending = (float(dt), q, v, a, Fz.copy(), Fy.copy())
        self._last_trial = (q, v, r3, sd, out.jacobian)
        return out

    def _newton_numpy(self, q: np.ndarray, q0: np.ndarray, v0: np.ndarray,
                      dtv0: np.ndarray, ka0: np.ndarray, ga0: np.ndarray, r3: np.ndarray,
                      sd: _StepData, dt: float) -> tuple:
        """The Newton loop of :meth:`trial_step` in numpy (the reference of
        :func:`fmu_vehicle.contact_kernel.newton`, same arguments and results)."""
        h, c_q, gam, tol = sd.dt, sd.c_q, sd.gamma, self.cp.tol
        Se, dq, sS, R_shape = self._Se, self._dq, self._sS, self._dq.shape
        Sef = Se.reshape(-1)
        np.copyto(Se, sd.S)                # off-block entries stay S for the whole step
        dqb = dq[:, :_NB]
        for it in range(1, self.cp.max_iter + 1):
            a = (q - q0 - dtv0) * c_q - ka0              # Newmark.acc_vel
            v = v0 + h * (ga0 + gam * a)
            F, dF, _, dn = self._forces(q, v, r3, sd.newton)
            # residual M a + C v + K q − f_g − Q; Q (both wheels of a wheelset summed) is
            # scattered to the wheelset rows by a 0/1 matrix product
            R = a * self._mdiag + v @ self._CT + q @ self._KT - self._fg \
                - (F[1:, 0].reshape(-1) @ self._scQ).reshape(R_shape)
            T = R[:, :_NB] @ sd.HP
            Sef[sS] = sd.S_blocks - (dF[1:, :, ::2] + dF[1:, :, 1::2])  # − ∂Q/∂q
            dqw = _solve1(Se, T[:, :16] - R[:, _NB:])
            dq[:, _NB:] = dqw
            np.subtract(T[:, 16:], dqw @ sd.GT, out=dqb)
            q = q + dq
            big = abs(dq).max()
            if big < tol:
                return q, it, big, F, dF, dn, dq.copy()
            if big != big:                               # singular matrix (NaN increments)
                np.linalg.solve(Se, (T[:, :16] - R[:, _NB:])[..., None])   # LinAlgError
        raise RuntimeError(
            f"vehicle step at t={self.clock.time_after(dt):.6g} s: Newton did not converge "
            f"in {self.cp.max_iter} iterations (last increment {np.max(np.abs(dq)):.3g})")

    def last_jacobian(self) -> np.ndarray:
        """d(Fz, Fy)/d(rail inputs) of the last trial step, shape as ``ContactOutput.jacobian``
        (computed now if that step was made without it: one more kernel pass at its
        converged state). ValueError before any trial step."""
        if self._last_trial is None:
            raise ValueError("no trial step yet")
        q, v, r3, sd, jac = self._last_trial
        if jac is None:
            _, dF, _, _ = self._forces(q, v, r3, sd.jac, generalized=False)
            jac = self._rail_jacobian(dF, sd)
            self._last_trial = (q, v, r3, sd, jac)
        return jac

    def _rail_jacobian(self, dF: np.ndarray, sd: _StepData) -> np.ndarray:
        """Total d(Fz, Fy)/d(rail) through the converged step (implicit function theorem).

        ``dF`` (5, 5, n): kernel derivatives along ``sd.jac`` at the converged state. With
        the wheelset-reduced Newton matrix S_e = S − ∂Q/∂q (the body DOFs carry no rail
        input, so they drop out exactly), per car J = A·S_e⁻¹·B + D with A = ∂F/∂q_w and
        B = ∂Q/∂u block diagonal per wheelset and D = ∂F/∂u diagonal per contact (F the
        wheel→rail forces). Since F = −(force on the wheel) and ∂/∂u = −∂/∂(wheelset z, y, ẏ),
        A and B are built from the wheel-force derivatives with both signs dropped, and D
        from the pure wheelset directions. Only the z, y, vy columns are nonzero.
        """
        nw = self.n_wheelsets
        dq4 = np.empty((5, 4, dF.shape[2]))            # Newton directions (Y, Φ, Ψ, Z)
        np.add(dF[:, 3], sd.c_v * dF[:, 4], out=dq4[:, 0])
        dq4[:, 1:] = dF[:, :3]
        Se = self._Se
        np.copyto(Se, sd.S)
        Se.reshape(-1)[self._sSj] = sd.S_blocks_j - (dq4[1:, :, ::2] + dq4[1:, :, 1::2])
        self._A.reshape(-1)[self._sA] = dq4[1:3]
        self._B.reshape(-1)[self._sB] = dF[1:, 2:]
        # A·S_e⁻¹ = (S_e⁻ᵀ·Aᵀ)ᵀ: 16 right-hand sides instead of B's 24
        X = np.linalg.solve(Se.transpose(0, 2, 1), self._A.transpose(0, 2, 1))
        Jc = X.transpose(0, 2, 1) @ self._B             # (c, (w, s, f), (w, s, k))
        Jc.reshape(-1)[self._sD] += dF[1:3, 2:]
        full = np.zeros((nw, 2, 2, nw, 2, 5))
        full.reshape(-1)[self._sF] = Jc.reshape(-1)
        return full

    def commit(self) -> None:
        """Accept the last trial step (advances the time by its dt)."""
        if self._pending is None:
            raise RuntimeError("commit() without a preceding trial_step()")
        dt, q, v, a, Fz, Fy = self._pending
        self.q, self.v, self.a = q, v, a
        self.clock.advance(dt)
        self._last = (Fz, Fy, a.copy())
        self._pending = None

    def get_state(self) -> dict[str, Any]:
        """Complete state (copies): q, v, a, clock, last forces; a pending trial is dropped."""
        Fz, Fy, acc = self._last
        return {"q": self.q.copy(), "v": self.v.copy(), "a": self.a.copy(),
                "clock": self.clock.get(), "Fz": Fz.copy(), "Fy": Fy.copy(),
                "acc": acc.copy()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        self.q = np.array(state["q"], float)
        self.v = np.array(state["v"], float)
        self.a = np.array(state["a"], float)
        self.clock.set(state["clock"])
        self._last = (np.array(state["Fz"], float), np.array(state["Fy"], float),
                      np.array(state["acc"], float))
        self._pending = None

    # ----------------------------------------------------------------- monitors
    def wheel_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Committed wheel→rail (Fz, Fy), shape (n_wheelsets, 2) (N)."""
        return self._last[0].copy(), self._last[1].copy()

    def derailment_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Q/P, ΔP/P) per wheelset, shape (n_wheelsets,): the worse of the two wheels.

        Q/P = |Fy|/Fz per wheel (inf where the wheel has lifted), ΔP/P = (P0 − Fz)/P0 with
        P0 the static wheel load (positive = unloading).
        """
        Fz, Fy = self._last[0], self._last[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            qp = np.where(Fz > 0.0, np.abs(Fy) / np.where(Fz > 0.0, Fz, 1.0), np.inf)
        dpp = (self.static_wheel_load - Fz) / self.static_wheel_load
        return qp.max(axis=1), dpp.max(axis=1)

    def monitors(self) -> dict[str, float]:
        """Channels at the committed state: accelerations (m/s², z down, y right), wheel
        forces (N), Q/P and ΔP/P (-). Names: ``car1.body.az``, ``car1.bogie2.ay``,
        ``wheelset3.az``, ``wheelset3.left.Fz``, ``wheelset3.QP``, ``wheelset3.dPP``."""
        return dict(zip(self.monitor_names(), self.monitor_vector().tolist()))

    def monitor_names(self) -> list[str]:
        """The channel names of :meth:`monitors`, in its order (built once)."""
        names = self._monitor_names
        if names is None:
            names = []
            for c in range(1, self.n_cars + 1):
                names += [f"car{c}.body.az", f"car{c}.body.ay"]
                for j in (1, 2):
                    names += [f"car{c}.bogie{j}.az", f"car{c}.bogie{j}.ay"]
            for i in range(1, self.n_wheelsets + 1):
                w = f"wheelset{i}"
                names += [f"{w}.az", f"{w}.ay", f"{w}.left.Fz", f"{w}.left.Fy",
                          f"{w}.right.Fz", f"{w}.right.Fy", f"{w}.QP", f"{w}.dPP"]
            self._monitor_names = names
        return names

    def monitor_vector(self) -> np.ndarray:
        """The values of :meth:`monitors` in :meth:`monitor_names` order."""
        Fz, Fy, acc = self._last
        qp, dpp = self.derailment_indices()
        cars = acc[:, [1, 0, 6, 5, 11, 10]]                # body, bogie 1, bogie 2: az, ay
        aw = acc[:, WHEELSET_DOF0:].reshape(self.n_wheelsets, 4)
        ws = np.column_stack([aw[:, 1], aw[:, 0], Fz[:, 0], Fy[:, 0], Fz[:, 1], Fy[:, 1],
                              qp, dpp])
        return np.concatenate([cars.ravel(), ws.ravel()]).astype(float)
