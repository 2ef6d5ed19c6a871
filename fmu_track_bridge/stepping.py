"""Time stepping of the track–bridge under wheel–rail contact forces, with the moving-window
matrix truncation of the paper (§2.4). One object serves the FMU slave and the monolithic
solver.

Call order (the co-simulation / FMU view)::

    tb = TrackBridgeStepper.from_params(sections, n_wheelsets)
    rail = tb.initialize(x0, Fz0, Fy0)           # static equilibrium at t = 0
    rail = tb.trial_step(dt, x1, Fz1, Fy1)       # end-of-step positions and forces → rail
    tb.commit()                                  # (trial_step any number of times first)
    s = tb.get_state(); ...; tb.set_state(s)     # rollback, bit for bit

The monolithic solver splits a step so that the contact forces can be solved with the
track eliminated exactly::

    p = tb.predict(dt, x1)        # one solve: the response without contact forces
    rail = p.rail(F)              # rail state for any forces F (nw, 2, 2): no solve
    p.S                           # d(rail)/dF, the track's dynamic compliance
    tb.finish(p, F); tb.commit()  # the end-of-step state under F (its solve made lazily)

Forces ``Fz`` (N, + pushes the rail down) and ``Fy`` (N, + to the right) act at the rail
centroid; rail outputs at each contact (arrays (n_wheelsets, 2), side 0 = left) are ``z``,
``y`` (m, irregularity included), ``vz``, ``vy`` (their total time derivatives along the
moving contact, m/s) and ``phi`` (rail roll, rad). The truncation (window, held DOFs and
their holding load, re-extraction) and the cached compliance columns are described in
docs/models.md ("The track–bridge stepper").
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import kernels
from .columns import SparseColumns
from .elements.beam import RX, RY, RZ, UY, UZ
from .irregularity import FadeIn, Irregularity, fade_in
from .model import TrackBridgeModel
from .newmark import factorize

RAIL_KEYS = ("z", "vz", "y", "vy", "phi")


def rail_dict(r: np.ndarray) -> dict[str, np.ndarray]:
    """Rail outputs (5, nw, 2) in RAIL_KEYS order as a dict of (nw, 2) views."""
    return {k: r[i] for i, k in enumerate(RAIL_KEYS)}


#: the quasi-static velocity v0 = d/dt u_st(x(t)) at t = 0 of :meth:`TrackBridgeStepper.
#: initialize`, from the static solutions u_st for the loads shifted by multiples of h = v·dt:
#: ``backward`` (3 u_st(x) − 4 u_st(x − h) + u_st(x − 2h)) / (2 dt), the velocity the state
#: had as the loads arrived (second order): structure the loads have not reached yet — a
#: girder whose support the first wheel is only now reaching — starts at rest; ``central``
#: (u_st(x + h) − u_st(x − h)) / (2 dt), which also gives that structure the velocity of
#: loads it has not carried yet (the earlier default)
START_VELOCITIES = ("backward", "central")
#: contact positions closer than this (m) count as the same in the prediction cache: the
#: iterates of a co-simulation differ from the vehicle's positions by roundoff (1e-13 m at
#: x ~ 100 m), which changes the rail outputs by ~1e-16 m
X_SAME = 1e-10
_SALT = os.urandom(6).hex()
_COUNTER = itertools.count()


def _new_version() -> str:
    """A token naming one committed state (unique across instances and processes)."""
    return f"{_SALT}-{next(_COUNTER)}"
#: the interpolated fields at a contact, in the order of the rows of ``Prediction.S``
_FIELDS = (("uz", 0), ("uz", 1), ("uy", 0), ("uy", 1), ("rx", 0))


@dataclass(frozen=True)
class Truncation:
    """Moving-window truncation settings (m); see the module docstring."""

    enabled: bool = False
    boundary_length: float = 40.0
    update_length: float = 20.0
    #: window edges that fall on a girder moved outward to its ends (a girder is in the
    #: window whole or not at all: no cut through a vibrating girder)
    whole_spans: bool = True

    @classmethod
    def from_sections(cls, sections: Mapping[str, Any]) -> Truncation:
        t = sections.get("truncation") or {}
        ws = t.get("whole_spans")
        return cls(bool(t.get("enabled", False)), float(t.get("boundary_length", 40.0)),
                   float(t.get("update_length", 20.0)), True if ws is None else bool(ws))


class Window:
    """The active DOF set of one window, its matrices, factor and compliance columns."""

    def __init__(self, stepper: TrackBridgeStepper, lo: float, hi: float) -> None:
        self.lo, self.hi = lo, hi
        s = stepper
        x = s.dof_x
        keep = np.zeros(s.n, dtype=bool)
        keep[s.model.free] = True
        if s.truncation.enabled:
            keep &= np.isnan(x) | ((x >= lo) & (x <= hi))
        self.dofs = np.flatnonzero(keep)
        self.pos = np.full(s.n, -1, dtype=np.int64)
        self.pos[self.dofs] = np.arange(self.dofs.size)
        d = self.dofs
        self.M = s.M[d][:, d].tocsr()
        self.C = s.C[d][:, d].tocsr()
        self.K = s.K[d][:, d].tocsr()
        t0 = time.perf_counter()
        self.factor = factorize(s.K_eff[d][:, d], spd=True)
        #: counters (shared with the stepper's window_log): steps committed in this window,
        #: solves made by those steps, column solves, factorization time
        self.stats = {"lo": lo, "hi": hi, "dofs": int(self.dofs.size),
                      "factor_time_s": time.perf_counter() - t0, "steps": 0,
                      "step_solves": 0, "column_solves": 0, "columns_kept": 0}
        self._static = None
        self.W: Any = None        # monitor matrix on the window's DOFs (built when needed)
        self.K_rows: Any = None   # K rows of the window's DOFs (for the holding load)
        # compliance columns, stored on the contact DOFs and the monitored DOFs of the window
        # only (monitors of a lazily committed step then need no solve)
        mon = np.unique(s.W.indices)
        rows = self.pos[np.union1d(s.contact_dofs, mon)]
        self.rows = rows[rows >= 0]
        mpos = self.pos[mon]
        self.mon_dofs = mpos[mpos >= 0]                 # window positions of monitored DOFs
        self.row_of = np.full(self.dofs.size, -1, dtype=np.int64)
        self.row_of[self.rows] = np.arange(self.rows.size)
        self.mon_rows: np.ndarray | None = None         # rows of X of mon_dofs (on demand)
        self.W_mon: Any = None                          # monitor matrix on mon_dofs
        self.cols: dict[int, int] = {}
        #: kept column blocks (gathered()): use → (block, rows, columns, matrix)
        self._gathers: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.X = np.zeros((self.rows.size, 64))
        self.col_of = np.full(self.dofs.size, -1, dtype=np.int64)
        self.n_columns = 0
        # the same columns over the whole window, sparse (a column decays within ±17 m of
        # its DOF on the paper case): a step's contact loads are applied without a solve
        self.sparse = SparseColumns()
        self.sparse_Z: SparseColumns | None = None      # Z likewise (affine coupling)
        # with the affine coupling (stepper.z_columns): Z = K*⁻¹ Q K*⁻¹ e_d beside X, the
        # next step's free response to a late unit load (fmu_track_bridge.affine)
        self.Z: np.ndarray | None = None
        self.Q: Any = None
        if s.z_columns:
            cM, cC = s.late_load_coefficients()
            self.Q = (cM * self.M + cC * self.C).tocsr()
            self.Z = np.zeros_like(self.X)
            self.sparse_Z = SparseColumns()

    def inherit(self, prev: Window, reach: float, dof_x: np.ndarray) -> int:
        """Take over the compliance columns of ``prev`` for DOFs farther than ``reach`` (m)
        from every boundary that moved (there the columns are unchanged to round-off:
        ``reach`` is where a column has decayed below 1e-16 of its peak). Returns how many
        columns were kept."""
        g_new, g_old = self.dofs[self.rows], prev.dofs[prev.rows]
        _, i_new, i_old = np.intersect1d(g_new, g_old, assume_unique=True,
                                         return_indices=True)
        near = []
        if self.lo != prev.lo:
            near.append((min(self.lo, prev.lo), max(self.lo, prev.lo)))
        if self.hi != prev.hi:
            near.append((min(self.hi, prev.hi), max(self.hi, prev.hi)))
        k_old = np.fromiter(prev.cols.keys(), dtype=np.int64, count=len(prev.cols))
        j_old = np.fromiter(prev.cols.values(), dtype=np.int64, count=len(prev.cols))
        g = prev.dofs[k_old]
        xg = dof_x[g]
        k_new = self.pos[g]
        ok = (k_new >= 0) & ~np.isnan(xg)
        for a, b in near:
            ok &= (xg < a - reach) | (xg > b + reach)
        k_new, cols_old = k_new[ok], j_old[ok]
        n_keep = int(k_new.size)
        if not n_keep:
            return 0
        width = max(64, 2 * n_keep)

        def take(old: np.ndarray) -> np.ndarray:
            new = np.zeros((self.rows.size, width))
            new[i_new, :n_keep] = np.take(old, cols_old, axis=1)[i_old]
            return new

        self.X = take(prev.X)
        if self.Z is not None and prev.Z is not None:
            self.Z = take(prev.Z)
        self.sparse = prev.sparse.inherited(cols_old, prev.dofs, self.pos, width)
        if self.sparse_Z is not None and prev.sparse_Z is not None:
            self.sparse_Z = prev.sparse_Z.inherited(cols_old, prev.dofs, self.pos, width)
        self.cols = dict(zip(k_new.tolist(), range(n_keep)))
        self.col_of[:] = -1
        self.col_of[k_new] = np.arange(n_keep)
        self.n_columns = n_keep
        return n_keep

    def static_factor(self):
        if self._static is None:
            self._static = factorize(self.K, spd=True)
        return self._static

    def gathered(self, rr: np.ndarray, cols: np.ndarray, use: str = "S",
                 A: np.ndarray | None = None) -> np.ndarray:
        """The block G (nc, R, nc, P) = A[rr[c, r], cols[d, p]] of the columns (A = X by
        default, or Z) between the contacts' output rows ``rr`` and load columns ``cols``,
        kept between steps per ``use`` (the prediction's S, the affine coupling's D): a
        contact's rows and columns change only when it enters another element, and only
        those are gathered again (the columns never change once solved). The copy is
        contiguous, so assembling S from it reads no scattered memory."""
        A = self.X if A is None else A
        kept = self._gathers.get(use)
        if kept is None or kept[0].shape != rr.shape + cols.shape or kept[3] is not A:
            G = np.empty(rr.shape + cols.shape)
            new_r = np.ones(rr.shape[0], dtype=bool)
            new_c = np.ones(cols.shape[0], dtype=bool)
        else:
            G = kept[0]
            new_r = np.any(rr != kept[1], axis=1)
            new_c = np.any(cols != kept[2], axis=1)
        if new_r.any() or new_c.any():
            kernels.regather(G, A, rr, cols, new_r, new_c)
        self._gathers[use] = (G, rr, cols, A)
        return G

    def columns(self, d: np.ndarray) -> np.ndarray:
        """Column numbers in ``X`` of window DOFs d (any shape); missing ones are solved."""
        flat = d.ravel()
        have = self.col_of[flat]
        if not have.size or have.min() >= 0:     # usually: every column solved already
            return have.reshape(d.shape)
        missing = np.unique(flat[have < 0]).tolist()
        if missing:
            B = np.zeros((self.dofs.size, len(missing)))
            B[missing, np.arange(len(missing))] = 1.0
            Y = self.factor.solve(B)
            if Y.ndim == 1:
                Y = Y[:, None]
            start, end = self.n_columns, self.n_columns + len(missing)
            if end > self.X.shape[1]:
                width = max(2 * self.X.shape[1], end)
                grown = np.zeros((self.rows.size, width))
                grown[:, :start] = self.X[:, :start]
                self.X = grown
                if self.Z is not None:
                    grown = np.zeros((self.rows.size, width))
                    grown[:, :start] = self.Z[:, :start]
                    self.Z = grown
            self.X[:, start:end] = Y[self.rows]
            self.sparse.append(Y, start, end)
            if self.Z is not None and self.sparse_Z is not None:
                Zf = self.factor.solve(np.ascontiguousarray(self.Q @ Y))
                Zf = Zf[:, None] if Zf.ndim == 1 else Zf
                self.Z[:, start:end] = Zf[self.rows]
                self.sparse_Z.append(Zf, start, end)
                self.stats["column_solves"] += len(missing)
            for j, k in enumerate(missing):
                self.cols[k] = start + j
            self.col_of[missing] = np.arange(start, end)
            self.n_columns = end
            self.stats["column_solves"] += len(missing)
        return self.col_of[flat].reshape(d.shape)


@dataclass
class _Contacts:
    """Interpolation at the nc = 2·nw contacts (ordered wheelset, side): ``rows`` (nc, R)
    window positions of the element DOFs the outputs read, ``W`` (nc, 5, R) weights of the
    5 fields (_FIELDS) on them; ``load`` (nc, P) positions of the DOFs the forces load and
    ``LW`` (nc, 2, P) the weights of Fz and Fy on them."""

    rows: np.ndarray
    W: np.ndarray
    load: np.ndarray
    LW: np.ndarray
    cols: np.ndarray | None = None      # columns of the load DOFs in the window's X

    def fields(self, u: np.ndarray) -> np.ndarray:
        """The 5 fields at every contact, (5, nc), of a window vector u."""
        return self.fields_of(u[self.rows])

    def fields_of(self, at_rows: np.ndarray) -> np.ndarray:
        """The 5 fields, (5, nc), from the values (nc, R) of a vector at ``rows``."""
        return (self.W @ at_rows[:, :, None])[:, :, 0].T

    def load_vector(self, F: np.ndarray, n: int) -> np.ndarray:
        """Window load vector of forces F (nc, 2) [Fz, Fy]."""
        return np.bincount(np.broadcast_to(self.load[:, None, :], self.LW.shape).ravel(),
                           (self.LW * F[:, :, None]).ravel(), minlength=n)


@dataclass
class Prediction:
    """One step's response without contact forces and the compliance to add them.

    ``r0`` (5, nw, 2): rail outputs (RAIL_KEYS order) for zero contact forces; ``S``
    (5·nw·2, 2·nw·2): d(rail outputs)/d(F) with F ordered as (wheelset, side, [Fz, Fy]) and
    rows as (key, wheelset, side). ``rail(F)`` evaluates both.
    """

    t: float
    x: np.ndarray
    r0: np.ndarray
    S: np.ndarray
    u_free: np.ndarray = field(repr=False)
    contacts: _Contacts = field(repr=False)
    window: Any = field(repr=False, default=None)

    def rail_vector(self, F: np.ndarray) -> np.ndarray:
        """Rail outputs (5, nw, 2) for forces F (nw, 2, 2)."""
        return self.r0 + (self.S @ np.asarray(F, float).ravel()).reshape(self.r0.shape)

    def rail(self, F: np.ndarray) -> dict[str, np.ndarray]:
        return rail_dict(self.rail_vector(F))


class TrackBridgeStepper:
    """Newmark-β (constant dt) of the track–bridge model under moving contact forces."""

    def __init__(self, model: TrackBridgeModel, dt: float, n_wheelsets: int, speed: float,
                 gamma: float = 0.5, beta: float = 0.25,
                 irregularity: Callable[[np.ndarray], Mapping[str, np.ndarray]] | None = None,
                 truncation: Truncation | None = None,
                 output: Mapping[str, Any] | None = None,
                 start_velocity: str = "backward") -> None:
        if dt <= 0:
            raise ValueError(f"dt = {dt:g} s: must be > 0")
        if start_velocity not in START_VELOCITIES:
            raise ValueError(f"start_velocity = {start_velocity!r}: one of "
                             f"{', '.join(START_VELOCITIES)}")
        #: how :meth:`initialize` forms the quasi-static velocity (see START_VELOCITIES)
        self.start_velocity = start_velocity
        self.model = model
        self.dt, self.gamma, self.beta = float(dt), float(gamma), float(beta)
        self.n_wheelsets = int(n_wheelsets)
        self.speed = float(speed)
        self.irregularity = irregularity
        self.truncation = truncation or Truncation()
        self.n = model.n_dofs
        #: cache the Z columns of the affine coupling in every window (enable_affine)
        self.z_columns = False
        #: apply a step's contact loads from the sparse compliance columns (False: a solve)
        self.sparse_columns = True
        self.M, self.C, self.K = model.M.tocsr(), model.C.tocsr(), model.K.tocsr()
        b, g = self.beta, self.gamma
        self.c = {"a0": 1 / (b * dt * dt), "a1": g / (b * dt), "a2": 1 / (b * dt),
                  "a3": 1 / (2 * b) - 1, "a4": g / b - 1, "a5": dt * (g / (2 * b) - 1)}
        c = self.c
        self._cvec = (c["a0"], c["a1"], c["a2"], c["a3"], c["a4"], c["a5"])
        self.K_eff = (self.K + self.c["a0"] * self.M + self.c["a1"] * self.C).tocsr()
        self.dof_x = model.dof_x()
        self.contact_dofs = model.contact_dofs()
        self._fixed = np.zeros(self.n, dtype=bool)
        self._fixed[model.fixed] = True
        # element-local DOFs (of 12) that contact outputs read and that contact forces load
        comps = [UY, UZ, RX, RY, RZ]
        self._row_local = np.array(comps + [6 + c for c in comps])
        lc = [UY, UZ, RY, RZ] if model.track is not None else [UY, UZ, RX, RY, RZ]
        self._load_local = np.array(lc + [6 + c for c in lc])
        self.channels_ = model.default_channels(dict(output or {}))
        self.W = model.channel_matrix(self.channels_, self.n, np.arange(self.n))
        self.is_acc = np.array([c.kind == "a" for c in self.channels_])
        # the state lives on the current window's DOFs; DOFs outside are held at rest at
        # the displacement _u_held (0 until a DOF has been in a window, then its last value)
        self._uw = self._vw = self._aw = np.zeros(0)
        self._u_held = np.zeros(self.n)
        self._f_hold: np.ndarray | None = None
        self._mon_hold = np.zeros(self.W.shape[0])
        self._hold_cache: tuple | None = None
        self.step_index = 0
        self.x = np.zeros(self.n_wheelsets)
        self.F = np.zeros((self.n_wheelsets, 2, 2))
        self._windows: dict[tuple[float, float], Window] = {}
        self._decay: float | None = None
        #: the counters of every window built (see Window.stats)
        self.window_log: list[dict[str, Any]] = []
        self.window: Window | None = None
        self._pending: tuple | None = None
        self._last_S: np.ndarray | None = None       # for last_compliance()
        # A committed step is applied lazily (its solve happens when the state is next
        # needed), the last prediction is cached by state version and contact x, and its
        # free response by state version and window (an iterate that moves x by roundoff
        # needs no new solve): an iterative co-simulation that rolls back and repeats a step
        # pays one solve per step, not two per iteration.
        self._lazy: tuple | None = None
        self._version = _new_version()
        self._pred_cache: tuple | None = None
        self._free_cache: tuple | None = None     # ((version, window), u_free)
        self._rail = np.zeros((5, self.n_wheelsets, 2))
        # rail outputs from the fields (uz, uz', uy, uy', rx) of u_next:
        # z = uz, vz = a1·uz + v·uz' (+ terms of the old state), y, vy alike, phi = rx
        L = np.zeros((5, 5))
        L[0, 0] = L[2, 2] = L[4, 4] = 1.0
        L[1, 0] = L[3, 2] = self.c["a1"]
        L[1, 1] = L[3, 3] = self.speed
        self._L = L

    @classmethod
    def from_params(cls, sections: Mapping[str, Any], n_wheelsets: int,
                    irregularity: Irregularity | None = None) -> TrackBridgeStepper:
        """Build from validated scenario sections ([simulation], [bridge], [piers],
        [track], [irregularity], [truncation], [output], [train] start_position).

        ``irregularity`` overrides the one generated from [irregularity] (e.g. a profile
        read from a file by the caller); it is faded in over 20 m from the first wheelset's
        start position.
        """
        sim = sections["simulation"]
        model = TrackBridgeModel.from_params(dict(sections))
        start = float((sections.get("train") or {}).get("start_position") or 0.0)
        irr = irregularity
        p = sections.get("irregularity") or {}
        if irr is None and p.get("spectrum", "none") not in ("none", "file"):
            irr = Irregularity.from_params(dict(p), (model.x_begin - 100.0,
                                                     model.x_end + 100.0))
        f = None if irr is None else fade_in(irr, start)
        return cls(model, float(sim["dt"]), n_wheelsets, float(sim["speed"]),
                   float(sim.get("gamma", 0.5)), float(sim.get("beta", 0.25)), f,
                   Truncation.from_sections(sections), sections.get("output"),
                   str(sim.get("start_velocity") or "backward"))

    def enable_affine(self) -> None:
        """Cache, beside the compliance columns X, the columns Z of the affine coupling in
        every window from now on (the windows built so far are dropped)."""
        if not self.z_columns:
            self.z_columns = True
            self._windows.clear()
            self._pred_cache = self._free_cache = self._hold_cache = None
            if self.window is not None:
                lo, hi = self.window.lo, self.window.hi
                state = self.get_state()
                self.window = None
                self.set_state(state)
                assert self.window is not None and (self.window.lo, self.window.hi) == (lo, hi)

    def late_load_coefficients(self) -> tuple[float, float]:
        """(c_M, c_C): a change δu of the committed displacements that comes with δv =
        a1·δu and δa = a0·δu (a late change of the last step's forces) changes the next
        step's right-hand side by (c_M·M + c_C·C)·δu and its old-state velocity term
        −a1·u − a4·v − a5·a by −c_C·δu (docs/coupling.md, Eq. 6)."""
        c = self.c
        return (c["a0"] + c["a1"] * c["a2"] + c["a0"] * c["a3"],
                c["a1"] + c["a1"] * c["a4"] + c["a0"] * c["a5"])

    def correct_last_step(self, w1: Window, contacts: _Contacts, S: np.ndarray,
                          dF: np.ndarray) -> None:
        """The forces of the last committed step (made in window ``w1`` with the contact
        tables ``contacts`` and the compliance ``S`` of its prediction) change by dF
        (nw, 2, 2):
        u += K*⁻¹·B·dF, v += a1·δu, a += a0·δu in the window where the forces acted (exact:
        the step is linear in its forces), mapped onto the current window, which a later
        prediction may have changed (DOFs that left it keep their increment as held
        displacement). δu from the window's sparse columns (else one solve). A cached
        prediction of the next step in the same window is corrected too, its free response
        by K*⁻¹Q·δu from the sparse Z columns (the affine coupling's), so that it needs no
        new solve."""
        self._materialize()
        dF = np.asarray(dF, float)
        weights = np.einsum("cfp,cf->cp", contacts.LW, dF.reshape(-1, 2)).ravel()
        sparse = self.sparse_columns and contacts.cols is not None
        if sparse:
            assert contacts.cols is not None
            du = np.zeros(w1.dofs.size)
            w1.sparse.add_to(du, contacts.cols.ravel(), weights)
        else:
            du = w1.factor.solve(contacts.load_vector(dF.reshape(-1, 2), w1.dofs.size))
            w1.stats["step_solves"] += 1
        w2 = self.window
        assert w2 is not None
        if w2 is w1:
            d2 = du
        else:
            full = np.zeros(self.n)
            full[w1.dofs] = du
            d2 = full[w2.dofs]
            full[w2.dofs] = 0.0
            self._u_held = self._u_held + full        # DOFs that left keep their increment
            self._f_hold = self._holding_load(w2)
        c = self.c
        self._uw, self._vw, self._aw = (self._uw + d2, self._vw + c["a1"] * d2,
                                        self._aw + c["a0"] * d2)
        self._rail = self._rail + (S @ dF.ravel()).reshape(self._rail.shape)
        self.F = self.F + dF
        old, self._version = self._version, _new_version()
        cached, self._pred_cache, self._free_cache = self._pred_cache, None, None
        if (sparse and w2 is w1 and w1.sparse_Z is not None and cached is not None
                and cached[0] == old and cached[1].window is w1):
            assert contacts.cols is not None
            p = cached[1]
            u_free = p.u_free.copy()
            w1.sparse_Z.add_to(u_free, contacts.cols.ravel(), weights)
            ct = p.contacts
            u, v, a = self._uw, self._vw, self._aw
            r = ct.rows
            gq = ct.fields_of(-c["a1"] * u[r] - c["a4"] * v[r] - c["a5"] * a[r])
            p = Prediction(t=p.t, x=p.x, r0=self._outputs(ct.fields(u_free), gq,
                                                          self._irregularity(p.x)),
                           S=p.S, u_free=u_free, contacts=ct, window=w1)
            self._pred_cache = (self._version, p)
            self._free_cache = ((self._version, w1), u_free)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Time (s) of the committed state: t_n = n·dt."""
        return self.step_index * self.dt

    def get_state(self) -> dict[str, Any]:
        """Complete committed state (a pending, uncommitted step is not part of it).

        The arrays are shared with the stepper, which never modifies an array in place
        (every step makes new ones), and are marked read-only: taking a state costs no
        copy of the 3 × n DOF vectors, and restoring it is bit for bit.
        """
        self._materialize()
        w = self.window
        for arr in (self._uw, self._vw, self._aw, self._u_held):
            arr.flags.writeable = False
        return {"uw": self._uw, "vw": self._vw, "aw": self._aw, "held": self._u_held,
                "step": self.step_index, "x": self.x.copy(), "F": self.F.copy(),
                "rail": self._rail.copy(),
                "window": None if w is None else (w.lo, w.hi), "version": self._version}

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state of :meth:`get_state` (also one that went through pickling)."""
        self._lazy = None
        self._pending = None
        self._version = str(state.get("version") or _new_version())
        self.step_index = int(state["step"])
        self.x = np.array(state["x"], float)
        self.F = np.array(state["F"], float)
        self._rail = np.array(state["rail"], float)
        w = state["window"]
        self.window = None if w is None else self._get_window(float(w[0]), float(w[1]))
        n_w = 0 if self.window is None else self.window.dofs.size
        arrays = []
        for key in ("uw", "vw", "aw"):
            a = np.asarray(state[key], dtype=float)
            if a.shape != (n_w,):
                raise ValueError(f"state[{key!r}] has shape {a.shape}, expected ({n_w},)")
            arrays.append(a)
        self._uw, self._vw, self._aw = arrays
        self._u_held = np.asarray(state["held"], dtype=float)
        self._f_hold = self._holding_load(self.window) if self.window is not None else None

    def _materialize(self) -> None:
        """Apply a lazily committed step: one solve with its contact loads."""
        if self._lazy is None:
            return
        p, F = self._lazy
        self._lazy = None
        w = p.window
        ct = p.contacts
        Fc = F.reshape(-1, 2)
        if self.sparse_columns and ct.cols is not None:
            u1 = p.u_free.copy()           # + K*⁻¹·B·F from the sparse columns: no solve
            w.sparse.add_to(u1, ct.cols.ravel(), np.einsum("cfp,cf->cp", ct.LW, Fc).ravel())
        else:
            f = ct.load_vector(Fc, w.dofs.size)
            if np.any(f):
                u1 = p.u_free + w.factor.solve(f)
                w.stats["step_solves"] += 1
            else:
                u1 = p.u_free.copy()
        c = self.c
        self._vw, self._aw = kernels.newmark_velocity_acceleration(
            u1, self._uw, self._vw, self._aw, c["a0"], c["a2"], c["a3"], self.dt, self.gamma)
        self._uw = u1

    def _full(self, k: int) -> np.ndarray:
        """Full-length u (k = 0), v (1) or a (2) of the committed state."""
        self._materialize()
        w_vec = (self._uw, self._vw, self._aw)[k]
        out = self._u_held.copy() if k == 0 else np.zeros(self.n)
        if self.window is not None:
            out[self.window.dofs] = w_vec
        return out

    @property
    def u(self) -> np.ndarray:
        """Displacements (m, rad) of all DOFs at the committed state (a new array)."""
        return self._full(0)

    @property
    def v(self) -> np.ndarray:
        """Velocities of all DOFs at the committed state (a new array)."""
        return self._full(1)

    @property
    def a(self) -> np.ndarray:
        """Accelerations of all DOFs at the committed state (a new array)."""
        return self._full(2)

    # ------------------------------------------------------------------ window
    def _get_window(self, lo: float, hi: float) -> Window:
        key = (lo, hi)
        w = self._windows.get(key)
        if w is None:
            if len(self._windows) >= 2:          # keep the current and the previous one
                self._windows.pop(next(iter(self._windows)))
            w = Window(self, lo, hi)
            if self.window is not None and self.truncation.enabled:
                w.stats["columns_kept"] = w.inherit(self.window,
                                                    self._decay_length(self.window), self.dof_x)
            self._windows[key] = w
            self.window_log.append(w.stats)
        return w

    def _decay_length(self, w: Window) -> float:
        """Distance (m) beyond which the response to a unit rail load in one step has
        decayed below 1e-16 of its peak (measured once on a rail DOF of window w, times a
        safety factor of 1.5); columns are reused across windows beyond it."""
        if self._decay is None:
            rails = w.dofs[w.rows]
            xr = self.dof_x[rails]
            mid = rails[np.argmin(np.abs(xr - 0.5 * (np.nanmin(xr) + np.nanmax(xr))))]
            e = np.zeros(w.dofs.size)
            e[w.pos[mid]] = 1.0
            col = np.abs(w.factor.solve(e))
            big = col > 1e-16 * col.max()
            xd = self.dof_x[w.dofs[big]]
            self._decay = 1.5 * float(np.nanmax(np.abs(xd - self.dof_x[mid])))
        return self._decay

    def _window_for(self, x: np.ndarray) -> Window:
        """The window for contacts at x: the current one while it covers them with l_b to
        spare, else a new one."""
        tr = self.truncation
        if not tr.enabled:
            return self.window or self._get_window(-np.inf, np.inf)
        w = self.window
        lb = tr.boundary_length
        x0, x1 = self.model.x_begin, self.model.x_end
        need_lo, need_hi = max(float(x.min()) - lb, x0), min(float(x.max()) + lb, x1)
        if w is not None and need_lo >= w.lo - 1e-9 and need_hi <= w.hi + 1e-9:
            return w
        lo = need_lo
        hi = min(float(x.max()) + lb + tr.update_length, x1)
        if tr.whole_spans:
            lo, hi = self._snap_to_girders(lo, hi)
        if w is not None:
            lo = max(lo, w.lo)                  # the window only moves forward
        return self._get_window(lo, hi)

    def _snap_to_girders(self, lo: float, hi: float) -> tuple[float, float]:
        """Window edges (m) moved outward to the ends of the girders they fall on: lo in
        (x_a, x_b] of a girder becomes x_a, hi in [x_a, x_b) becomes x_b."""
        for g in self.model.bridge.girders:
            a, b = float(g.x_nodes[0]), float(g.x_nodes[-1])
            if a < lo <= b:
                lo = a
            if a <= hi < b:
                hi = b
        return lo, hi

    def _enter(self, w: Window) -> None:
        """Make w current: DOFs outside it are held at rest at their displacement."""
        if w is self.window:
            return
        u, v, a = self.u, self.v, self.a
        self.window = w
        self._u_held = u
        self._uw, self._vw, self._aw = u[w.dofs], v[w.dofs], a[w.dofs]
        self._f_hold = self._holding_load(w)

    def _holding_load(self, w: Window) -> np.ndarray | None:
        """−K_io·u_o on the window's DOFs from the held displacements outside it (None when
        they are all zero); also sets the monitors of the held DOFs. Cached for the last
        (window, held displacements) pair: the held array is never modified in place, and a
        rollback (set_state) restores the same pair, so it costs no sparse product."""
        c = self._hold_cache
        if c is not None and c[0] is w and c[1] is self._u_held:
            self._mon_hold = c[3]
            return c[2]
        out = self._u_held.copy()
        out[w.dofs] = 0.0
        mon = self.W @ out                     # monitors of the held DOFs
        f = None
        if np.any(out):
            if w.K_rows is None:
                w.K_rows = self.K[w.dofs].tocsr()
            f = -(w.K_rows @ out)
        self._hold_cache = (w, self._u_held, f, mon)
        self._mon_hold = mon
        return f

    def active_dofs(self) -> np.ndarray:
        """Global DOFs integrated in the current window."""
        return self.window.dofs if self.window is not None else self.model.free

    # ------------------------------------------------------------------ contacts
    def _contact_tables(self, w: Window, x: np.ndarray) -> _Contacts:
        """Interpolation weights of the contacts at x in window positions (see _Contacts):
        off the structure (or over a gap between girders) no load and no displacement, on
        supported DOFs (held at zero) no contribution."""
        x1, x2, base, off, dy = self.model.contact_elements()
        rows, W, load, LW, bad = kernels.contact_tables(
            np.ascontiguousarray(x, dtype=float), x1, x2, base, off, dy, self._fixed, w.pos,
            self._row_local, self._load_local)
        if bad:
            raise RuntimeError(
                f"a wheel at x = {x.min():.3f} … {x.max():.3f} m is outside the "
                f"truncation window [{w.lo:.2f}, {w.hi:.2f}] m")
        return _Contacts(rows, W, load, LW)

    def _irregularity(self, x: np.ndarray) -> np.ndarray:
        """(4, nw, 2): z, dz/dx, y, dy/dx of the irregularity at the contacts."""
        out = np.zeros((4, self.n_wheelsets, 2))
        prof = self.irregularity
        if prof is None:
            return out
        if isinstance(prof, FadeIn):
            val, der = prof.arrays(x)                   # (RAILS, nw)
            out[0], out[1] = val[0:2].T, der[0:2].T
            out[2], out[3] = val[2:4].T, der[2:4].T
            return out
        d = prof(x)
        for s, side in enumerate(("left", "right")):
            for k, key in enumerate((f"z_{side}", f"z_{side}_dx", f"y_{side}",
                                     f"y_{side}_dx")):
                if key in d:
                    out[k, :, s] = d[key]
        return out

    # ------------------------------------------------------------------ stepping
    def _check_dt(self, dt: float) -> None:
        if abs(dt - self.dt) > 1e-12 * self.dt:
            raise ValueError(f"step dt = {dt:g} s differs from the integrator's "
                             f"simulation.dt = {self.dt:g} s")

    def _outputs(self, g: np.ndarray, gq: np.ndarray, irr: np.ndarray) -> np.ndarray:
        """Rail outputs (5, nw, 2) from the fields g (5, nc) of u_next, the fields gq of the
        velocity part not depending on u_next, and the irregularity (4, nw, 2)."""
        r = (self._L @ g).reshape(5, self.n_wheelsets, 2)
        r[0] += irr[0]
        r[1] += gq[0].reshape(self.n_wheelsets, 2) + self.speed * irr[1]
        r[2] += irr[2]
        r[3] += gq[2].reshape(self.n_wheelsets, 2) + self.speed * irr[3]
        return r

    def predict(self, dt: float, x: np.ndarray) -> Prediction:
        """The step t → t+dt with contacts at x (nw,) at t+dt: free response (one solve)
        and the compliance S of the rail outputs to the contact forces."""
        self._check_dt(dt)
        x = np.asarray(x, float)
        key = self._version
        cached = self._pred_cache
        if cached is not None and cached[0] == key and \
                np.abs(cached[1].x - x).max() <= X_SAME:
            p = cached[1]
            self._materialize()
            self._enter(p.window)        # a rollback may have restored an older window
            return p
        self._materialize()
        w = self._window_for(x)
        self._enter(w)
        c = self.c
        u, v, a = self._uw, self._vw, self._aw
        free = self._free_cache
        if free is not None and free[0] == (self._version, w):
            u_free = free[1]              # same state, other x (an iterate of the positions)
        else:
            hm, hc = kernels.history_terms(u, v, a, self._cvec)
            rhs = w.M @ hm
            if self._f_hold is not None:
                rhs += self._f_hold
            if w.C.nnz:
                rhs += w.C @ hc
            u_free = w.factor.solve(rhs)
            w.stats["step_solves"] += 1
            self._free_cache = ((self._version, w), u_free)
        ct = self._contact_tables(w, x)
        # compliance of the fields to F: G K*⁻¹ Bᵀ from the cached columns K*⁻¹ e_d
        used = np.any(ct.LW != 0.0, axis=1)
        cols = np.zeros(ct.load.shape, dtype=np.int64)
        cols[used] = w.columns(ct.load[used])
        ct.cols = cols
        S = kernels.compliance_from_block(w.gathered(np.maximum(w.row_of[ct.rows], 0), cols),
                                          ct.W, ct.LW, self._L)
        r = ct.rows                       # the velocities' old-state term at the contacts
        gq = ct.fields_of(-c["a1"] * u[r] - c["a4"] * v[r] - c["a5"] * a[r])
        r0 = self._outputs(ct.fields(u_free), gq, self._irregularity(x))
        p = Prediction(t=(self.step_index + 1) * self.dt, x=x.copy(), r0=r0, S=S,
                       u_free=u_free, contacts=ct, window=w)
        self._pred_cache = (key, p)
        return p

    def finish(self, p: Prediction, F: np.ndarray) -> None:
        """End the step under contact forces F (nw, 2, 2) [Fz, Fy]: pending until
        ``commit``; its solve with the contact loads is made when the state is next used."""
        F = np.array(F, float).reshape(self.n_wheelsets, 2, 2)
        self._pending = (p, F, p.rail_vector(F))
        self._last_S = p.S

    def last_compliance(self) -> np.ndarray:
        """d(rail outputs)/dF of the last finished step (``Prediction.S``), shaped
        (nw, 2, 5, nw, 2, 2): (wheelset, side, RAIL_KEYS) × (wheelset, side, [Fz, Fy]).
        The rail outputs are linear in F, so this is exact. ValueError before any step."""
        if self._last_S is None:
            raise ValueError("no step yet")
        nw = self.n_wheelsets
        return self._last_S.reshape(5, nw, 2, nw, 2, 2).transpose(1, 2, 0, 3, 4, 5)

    def trial_step(self, dt: float, x: np.ndarray, Fz: np.ndarray, Fy: np.ndarray
                   ) -> dict[str, np.ndarray]:
        """Step t → t+dt under end-of-step contact forces at x; rail outputs at t+dt
        (not committed)."""
        p = self.predict(dt, x)
        F = np.empty((self.n_wheelsets, 2, 2))
        F[..., 0] = np.reshape(Fz, (self.n_wheelsets, 2))
        F[..., 1] = np.reshape(Fy, (self.n_wheelsets, 2))
        self.finish(p, F)
        assert self._pending is not None
        return rail_dict(self._pending[2].copy())   # finish computed it; the state keeps its own

    def commit(self) -> None:
        """Accept the pending step."""
        if self._pending is None:
            raise RuntimeError("commit() without a preceding trial_step()/finish()")
        p, F, rail = self._pending
        p.window.stats["steps"] += 1
        self._lazy = (p, F)
        self.x, self.F, self._rail = p.x.copy(), F, rail
        self.step_index += 1
        self._version = _new_version()
        self._pending = None

    # ------------------------------------------------------------------ statics
    def initialize(self, x: np.ndarray, Fz: np.ndarray, Fy: np.ndarray
                   ) -> dict[str, np.ndarray]:
        """Equilibrium at t = 0 under forces (nw, 2) at contacts x (nw,) moving with the
        train (quasi-static): v0 the velocity of the static deflection as the loads arrived
        at x (``start_velocity``, see START_VELOCITIES: by default a backward difference of
        the static solutions with the forces shifted back by v·dt and 2v·dt, so structure
        not yet loaded starts at rest and the track under the train in its steady moving
        state), u0 = K⁻¹(f − C v0) and a0 = 0, so the equation of motion holds at t = 0.
        Returns the rail outputs at x."""
        x = np.asarray(x, float)
        F = np.stack([np.asarray(Fz, float), np.asarray(Fy, float)], axis=-1)
        self.window = None
        self._lazy = None
        self._pred_cache = self._free_cache = None
        self._version = _new_version()
        self._u_held = np.zeros(self.n)
        w = self._window_for(x)
        self._enter(w)
        self.step_index = 0
        self._uw, self._vw, self._aw = self._initial_state(w, x, F)
        self.x, self.F = x.copy(), F
        ct = self._contact_tables(w, x)
        gu, gv = ct.fields(self._uw), ct.fields(self._vw)
        r = gu.reshape(5, self.n_wheelsets, 2).copy()
        irr = self._irregularity(x)
        g = lambda k: k.reshape(self.n_wheelsets, 2)  # noqa: E731
        r[0] = g(gu[0]) + irr[0]
        r[1] = g(gv[0]) + self.speed * (g(gu[1]) + irr[1])
        r[2] = g(gu[2]) + irr[2]
        r[3] = g(gv[2]) + self.speed * (g(gu[3]) + irr[3])
        self._rail = r
        self._pending = None
        return self.rail_outputs()

    def _initial_state(self, w: Window, x: np.ndarray, F: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u0, v0, a0) on window w of the quasi-static state under forces F (nw, 2, 2) at
        contacts x (see :meth:`initialize`); linear in F."""
        d = w.dofs
        Ks = w.static_factor()

        def static(xx: np.ndarray) -> np.ndarray:
            f = self._contact_tables(w, xx).load_vector(F.reshape(-1, 2), d.size)
            return Ks.solve(f)

        h = self.speed * self.dt
        u0 = static(x)
        if self.start_velocity == "central":
            v0 = (static(x + h) - static(x - h)) / (2 * self.dt)
        else:                             # backward: the loads' past positions only
            v0 = (3.0 * u0 - 4.0 * static(x - h) + static(x - 2 * h)) / (2 * self.dt)
        if w.C.nnz:                       # damping forces of the moving deflection
            u0 = u0 - Ks.solve(w.C @ v0)
        a0 = np.zeros(d.size)             # so that K u0 + C v0 = f: equilibrium at t = 0
        return u0, v0, a0

    # ------------------------------------------------------------------ outputs
    def rail_outputs(self) -> dict[str, np.ndarray]:
        """Rail outputs (RAIL_KEYS, arrays (nw, 2)) at the committed state."""
        return rail_dict(self._rail.copy())

    def channels(self) -> list[tuple[str, str, str]]:
        """(name, unit, description) of every monitor."""
        return [(c.name, c.unit, c.description) for c in self.channels_]

    def monitor_vector(self) -> np.ndarray:
        """Monitor values at the committed state, in ``channels()`` order (a lazily
        committed step is evaluated on the monitored DOFs only, from the cached columns)."""
        if self._lazy is not None and self._lazy[0].contacts.cols is not None:
            return self._lazy_monitors()
        self._materialize()
        w = self.window
        if w is None:
            return np.zeros(len(self.channels_))
        if w.W is None:
            w.W = self.W[:, w.dofs].tocsr()
        return np.where(self.is_acc, w.W @ self._aw, w.W @ self._uw + self._mon_hold)

    def _lazy_monitors(self) -> np.ndarray:
        assert self._lazy is not None
        p, F = self._lazy
        w, ct = p.window, p.contacts
        assert ct.cols is not None
        if w.mon_rows is None:
            w.mon_rows = w.row_of[w.mon_dofs]
            w.W_mon = self.W[:, w.dofs[w.mon_dofs]].tocsr()
        f = np.einsum("cFp,cF->cp", ct.LW, F.reshape(-1, 2))         # (nc, P) DOF loads
        m = w.mon_dofs
        u1 = p.u_free[m] + kernels.gather_dot(w.X, w.mon_rows, ct.cols.ravel(),
                                              f.ravel())
        c = self.c
        a1 = c["a0"] * (u1 - self._uw[m]) - c["a2"] * self._vw[m] - c["a3"] * self._aw[m]
        return np.where(self.is_acc, w.W_mon @ a1, w.W_mon @ u1 + self._mon_hold)

    def monitors(self) -> dict[str, float]:
        return dict(zip([c.name for c in self.channels_], self.monitor_vector().tolist()))

    def energy(self) -> dict[str, float]:
        """Kinetic ½vᵀMv and strain ½uᵀKu energy (J) of the committed state."""
        u, v = self.u, self.v
        return {"kinetic": 0.5 * float(v @ (self.M @ v)), "strain": 0.5 * float(u @ (self.K @ u))}
