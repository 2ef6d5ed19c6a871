"""The time loop of one master run: FMU instances, interface history, macro steps.

Per macro step (t → t + H): predict the iterated values x by extrapolation → sweep the FMUs
(set inputs, doStep, get outputs) → for an iterative scheme let its iteration method compare
G(x) with x and sweep again from the saved FMU states until converged → check → pass the
recorded row to the observers (the :class:`Recorder` that builds the result, and the
caller's callback).
"""

from __future__ import annotations

import math
import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..fmi import FMIError, Slave, parse_partial, partial_name
from .convergence import GroupScales
from .extrapolation import extrapolate
from .plan import MasterError, NonConvergenceError, Plan, split_name
from .result import MasterResult, StepInfo
from .schemes import InterfaceJacobianNewton, SchemeSpec

if TYPE_CHECKING:
    from .master import Master

Observer = Callable[[float, np.ndarray, StepInfo], None]


class Diverged(Exception):
    """Raised inside the loop when values blow up (also by an observer that sees the run
    fail physically); becomes status "unstable"."""


def interface_partials(master: Master, order: Sequence[str], iterated: np.ndarray) -> dict[
        str, tuple[np.ndarray, np.ndarray, tuple[int, ...]]]:
    """Per FMU the partial-derivative outputs ``'d(out)/d(in)'`` between its coupled outputs
    and its coupled inputs that the chain rule needs: (rows into its coupled outputs, columns
    into its coupled inputs, value references). An output's row is needed when the output is
    iterated or feeds an input that has partial derivatives of its own. MasterError if no
    FMU has any."""
    plan = master.plan
    found: dict[str, list[tuple[int, int, int]]] = {}
    differentiable: set[int] = set()          # connections into inputs with partials
    for n in order:
        info = master.infos[n]
        src_pos = {split_name(plan.sources[j])[1]: r for r, j in enumerate(plan.src_of[n])}
        in_pos = {split_name(plan.conns[c].dst)[1]: q for q, c in enumerate(plan.in_conn[n])}
        entries = []
        for name in info.names("output"):
            pair = parse_partial(name)
            if pair and pair[0] in src_pos and pair[1] in in_pos:
                entries.append((src_pos[pair[0]], in_pos[pair[1]], info.variables[name].vr))
                differentiable.add(int(plan.in_conn[n][in_pos[pair[1]]]))
        found[n] = entries
    if not any(found.values()):
        raise MasterError("scheme iterative:jacobian needs FMUs with partial-derivative "
                          "outputs named " + partial_name("<output>", "<input>") +
                          " for their coupled variables; none of "
                          f"{', '.join(order)} has one (use iterative:newton for a "
                          "finite-difference Jacobian)")
    needed = set(int(i) for i in iterated) | {int(plan.conn_src[c]) for c in differentiable}
    out = {}
    for n in order:
        keep = [e for e in found[n] if int(plan.src_of[n][e[0]]) in needed]
        out[n] = (np.array([e[0] for e in keep], dtype=int),
                  np.array([e[1] for e in keep], dtype=int), tuple(e[2] for e in keep))
    return out


@dataclass(frozen=True)
class ChainLink:
    """One FMU's factor of the chain rule of :meth:`Loop.interface_jacobian`, its index
    arithmetic done once per run. The FMU's outputs o depend on its inputs through its
    partial derivatives P (value references ``vrs``): a forward input is another FMU's
    output of this sweep (``y[fwd_src]``), a backward input is an iterate itself. So
    do/dx = P_fwd · dy[fwd_src]/dx + P_back scattered into the iterates' columns."""

    name: str
    out_rows: np.ndarray    # its coupled outputs' positions in y, (n_out,)
    vrs: tuple[int, ...]    # its partial-derivative outputs, in the order of the masks
    fwd: np.ndarray         # bool over vrs: the partial is with respect to a forward input
    fwd_flat: np.ndarray    # flat positions of those in P_fwd, (n_out, fwd_src.size)
    fwd_src: np.ndarray     # positions in y of the sources of the forward inputs
    back_flat: np.ndarray   # flat positions of the others in do/dx, (n_out, n_x)
    back_unique: bool       # no two backward partials land on one entry (else summed)


def chain_links(plan: Plan, order: Sequence[str], partials: dict[str, tuple[
        np.ndarray, np.ndarray, tuple[int, ...]]], backward: np.ndarray,
        x_pos: np.ndarray) -> list[ChainLink]:
    """The :class:`ChainLink` of every FMU with coupled inputs, in sweep order.
    ``partials`` as :func:`interface_partials` returns it, ``backward`` per connection,
    ``x_pos`` the iterate index of each source (−1 if not iterated)."""
    n_x = int(np.count_nonzero(x_pos >= 0))
    links = []
    for n in order:
        idx = plan.in_conn[n]
        if not idx.size:
            continue
        rows, cols, vrs = partials[n]
        src, back = plan.conn_src[idx], backward[idx]
        fwd_inputs = np.flatnonzero(~back)
        fwd_index = np.full(idx.size, -1, dtype=np.int64)
        fwd_index[fwd_inputs] = np.arange(fwd_inputs.size)
        fwd = ~back[cols] if len(vrs) else np.zeros(0, dtype=bool)
        back_flat = rows[~fwd] * n_x + x_pos[src[cols[~fwd]]]
        links.append(ChainLink(
            name=n, out_rows=plan.src_of[n], vrs=vrs, fwd=fwd,
            fwd_flat=rows[fwd] * fwd_inputs.size + fwd_index[cols[fwd]],
            fwd_src=src[fwd_inputs], back_flat=back_flat,
            back_unique=np.unique(back_flat).size == back_flat.size))
    return links


class Recorder:
    """Observer that keeps every row and the per-step diagnostics for the result."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []
        self.iters: list[int] = []
        self.res: list[float] = []
        self.conv: list[bool] = []

    def __call__(self, t: float, row: np.ndarray, info: StepInfo) -> None:
        self.times.append(t)
        self.rows.append(row)
        if info.n > 0:
            self.iters.append(info.iterations)
            self.res.append(info.residual)
            self.conv.append(info.converged)


class Loop:
    """One run of a :class:`~orchestrator.master.master.Master` with one scheme (the
    :class:`~orchestrator.master.iterations.StepContext` of its iteration method)."""

    def __init__(self, master: Master, spec: SchemeSpec, order: list[str], *, tol: float,
                 max_iter: int, extrapolation: int, on_nonconvergence: str,
                 callback: Observer | None) -> None:
        self.m, self.plan, self.spec, self.order = master, master.plan, spec, order
        self.tol, self.max_iter, self.p = tol, max_iter, extrapolation
        self.on_nc = on_nonconvergence
        self.iteration = spec.iteration()
        self.recorder = Recorder()
        self.observers: list[Observer] = [self.recorder]
        if callback is not None:
            self.observers.append(callback)
        plan = self.plan
        pos = {n: i for i, n in enumerate(order)}
        jacobi = spec.fixed_point == "jacobi"
        # a connection is "backward" (its value must be predicted or iterated) unless its
        # source FMU steps before its destination FMU in a Gauss-Seidel sweep
        self.backward = np.array([jacobi or pos[c.src_fmu] >= pos[c.dst_fmu]
                                  for c in plan.conns], dtype=bool)
        self.it_src = np.unique(plan.conn_src[self.backward])
        self.x_pos = np.full(len(plan.sources), -1, dtype=int)
        self.x_pos[self.it_src] = np.arange(self.it_src.size)
        self.it_names = [plan.sources[i] for i in self.it_src]
        # per FMU with inputs, what a sweep feeds it: the sources of its inputs in y, and
        # which of its inputs take an iterate instead (their positions, the iterates' index)
        self._feeds: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for n in order:
            idx = plan.in_conn[n]
            if idx.size:
                src, back = plan.conn_src[idx], np.flatnonzero(self.backward[idx])
                self._feeds[n] = (src, back, self.x_pos[src[back]])
        self.groups_it = [master.groups[i] for i in self.it_src]
        self._scales: GroupScales | None = None
        self.history: deque[np.ndarray] = deque(maxlen=3)
        self.running_max = np.zeros(len(plan.sources))
        self.slaves: dict[str, Slave] = {}
        self.warnings: list[str] = []
        self.wall = self.init_time = 0.0
        self.jac = (chain_links(plan, self.order,
                                interface_partials(master, self.order, self.it_src),
                                self.backward, self.x_pos)
                    if isinstance(self.iteration, InterfaceJacobianNewton) else None)
        self._t = master.t_start                      # start of the current macro step
        self._states: dict[str, Any] = {}             # FMU states saved at its start

    # -- result ------------------------------------------------------------------------------
    def result(self, status: str, message: str) -> MasterResult:
        r, n_rec = self.recorder, len(self.m.record)
        return MasterResult(
            names=list(self.m.record), times=np.asarray(r.times, dtype=float),
            values=np.asarray(r.rows, dtype=float).reshape(len(r.rows), n_rec),
            iterations=np.asarray(r.iters, dtype=int), residuals=np.asarray(r.res, dtype=float),
            converged=np.asarray(r.conv, dtype=bool), status=status, message=message,
            scheme=str(self.spec), order=list(self.order), H=self.m.H, wall_time=self.wall,
            init_time=self.init_time, warnings=list(self.warnings))

    # -- FMU access ----------------------------------------------------------------------------
    def outputs(self, name: str) -> np.ndarray:
        """Current values of the coupled outputs of FMU ``name``."""
        return self.slaves[name].get_real_vr(self.plan.src_vrs[name])

    def read_all(self) -> np.ndarray:
        y = np.zeros(len(self.plan.sources))
        for n in self.plan.names:
            if self.plan.src_vrs[n]:
                y[self.plan.src_of[n]] = self.outputs(n)
        return y

    def record_row(self, t: float, info: StepInfo) -> None:
        row = np.empty(len(self.m.record))
        for name in self.plan.names:
            if self.plan.rec_vrs[name]:
                row[self.plan.rec_cols[name]] = self.slaves[name].get_real_vr(
                    self.plan.rec_vrs[name])
        self.check(t, row, self.m.record, self.m.rec_bound, allow_inf=True)
        for observe in self.observers:
            observe(t, row, info)

    def check(self, t: float, values: np.ndarray, names: Sequence[str],
              bound: np.ndarray | float = math.inf, allow_inf: bool = False) -> None:
        """Diverged if a value is NaN, infinite (unless ``allow_inf``: a recorded monitor
        may be, e.g. the derailment quotient Q/P of a lifted wheel) or beyond its bound."""
        if allow_inf:
            bad = np.isnan(values) | (np.isfinite(values) & (np.abs(values) > bound))
        else:
            bad = ~np.isfinite(values) | (np.abs(values) > bound)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            b = float(np.broadcast_to(bound, values.shape)[j])
            why = "not finite" if not np.isfinite(values[j]) else f"|value| > bound {b:g}"
            raise Diverged(f"diverged at t = {t:.9g} s: {names[j]} = {values[j]:.6g} "
                           f"({why}; {self.spec}, H = {self.m.H:g} s)")

    # -- initialization ----------------------------------------------------------------------
    def initialize(self) -> None:
        m, plan = self.m, self.plan
        self.slaves = m.load()
        for n in plan.names:
            self.slaves[n].setup(m.t_start, m.parameters.get(n), t_stop=None,
                                 initialize=False)
        prev = None
        for _ in range(len(plan.names) + 1):  # propagate start values along connections
            y = self.read_all()
            self.set_inputs_from(y)
            if prev is not None and np.array_equal(y, prev):
                break
            prev = y
        for n in self.order:
            self.slaves[n].exit_initialization()
        y0 = self.read_all()
        self.check(m.t_start, y0, plan.sources, m.src_bound)
        self.history.appendleft(y0)
        self.running_max = np.abs(y0)
        self.record_row(m.t_start, StepInfo(0, m.t_start, 0, 0.0, True))

    def set_inputs_from(self, y: np.ndarray) -> None:
        for n in self.plan.names:
            idx = self.plan.in_conn[n]
            if idx.size:
                self.slaves[n].set_real_vr(self.plan.in_vrs[n], y[self.plan.conn_src[idx]])

    # -- sweeps (the StepContext of the iteration methods) -----------------------------------
    def _sweep(self, t: float, x: np.ndarray) -> np.ndarray:
        """Step every FMU from t to t + H with the iterated values x; returns y, all coupled
        outputs at t + H (``G(x) = y[it_src]``)."""
        plan, H = self.plan, self.m.H
        y = np.full(len(plan.sources), np.nan)
        for n in self.order:
            feed = self._feeds.get(n)
            if feed is not None:
                src, back, xi = feed
                u = y[src]
                u[back] = x[xi]
                self.slaves[n].set_real_vr(plan.in_vrs[n], u)
            self.slaves[n].do_step(t, H)
            if plan.src_vrs[n]:
                y[plan.src_of[n]] = self.outputs(n)
        return y

    def scales(self, g: np.ndarray) -> np.ndarray:
        if self._scales is None:
            self._scales = GroupScales(self.groups_it, self.m.floors, self.m.default_floor)
        return self._scales(self.running_max[self.it_src], g)

    def sweep(self, x: np.ndarray, *, restore: bool = True, checked: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        if restore:
            for n, st in self._states.items():
                self.slaves[n].set_state(st)
        y = self._sweep(self._t, x)
        g = y[self.it_src]
        if not checked:
            return y, g, np.ones_like(g), math.nan
        self.check(self._t + self.m.H, y, self.plan.sources)
        s = self.scales(g)
        return y, g, s, (float(np.max(np.abs(g - x) / s)) if g.size else 0.0)

    def check_iterate(self, x: np.ndarray) -> None:
        self.check(self._t + self.m.H, x, self.it_names)

    def diverged(self, message: str) -> Exception:
        return Diverged(f"diverged at t = {self._t + self.m.H:.9g} s: {message} "
                        f"({self.spec}, H = {self.m.H:g} s)")

    def interface_jacobian(self) -> np.ndarray:
        """dG/dx of the last sweep from the FMUs' partial-derivative outputs (chain rule
        along the sweep order, :class:`ChainLink`; undeclared partial derivatives are
        zero)."""
        assert self.jac is not None
        n_x = self.it_src.size
        dy = np.zeros((len(self.plan.sources), n_x))
        for link in self.jac:
            if not link.vrs:
                d = np.zeros((link.out_rows.size, n_x))
            else:
                values = self.slaves[link.name].get_real_vr(link.vrs)
                if link.fwd_src.size:
                    P = np.zeros((link.out_rows.size, link.fwd_src.size))
                    P.reshape(-1)[link.fwd_flat] = values[link.fwd]
                    d = P @ dy[link.fwd_src]
                else:
                    d = np.zeros((link.out_rows.size, n_x))
                if link.back_unique:
                    d.reshape(-1)[link.back_flat] += values[~link.fwd]
                else:
                    np.add.at(d.reshape(-1), link.back_flat, values[~link.fwd])
            dy[link.out_rows] = d
        return dy[self.it_src]

    # -- macro steps -------------------------------------------------------------------------
    def step(self, t: float, x: np.ndarray) -> tuple[int, float, bool, np.ndarray]:
        """One macro step from t: (sweeps, residual, converged, outputs of the accepted
        sweep). Explicit schemes: one sweep with the predicted values (the residual is the
        defect of the prediction)."""
        self._t = t
        if self.iteration is None:
            y, _, _, res = self.sweep(x, restore=False)
            return 1, res, True, y
        self._states = {n: s.get_state() for n, s in self.slaves.items()}
        try:
            return self.iteration.solve(self, x)
        finally:
            for n, st in self._states.items():
                self.slaves[n].free_state(st)
            self._states = {}

    def run(self) -> MasterResult:
        m = self.m
        t_init = time.perf_counter()
        status, message = "stable", ""
        try:
            self.initialize()
            self.init_time = time.perf_counter() - t_init
            t_loop = time.perf_counter()
            for n in range(m.n_steps):
                t = m.t_start + n * m.H
                t1 = m.t_start + (n + 1) * m.H
                x = extrapolate(list(self.history), self.p)[self.it_src]
                its, res, ok, y = self.step(t, x)
                if not ok:
                    msg = (f"macro step {n + 1} (t = {t:.9g} → {t1:.9g} s) did not converge: "
                           f"relative residual {res:.3g} > tol {self.tol:g} after {its} "
                           f"iterations ({self.spec})")
                    if self.on_nc == "stop":
                        raise NonConvergenceError(msg, t1, res, its)
                    self.warnings.append(msg)
                    warnings.warn(msg, RuntimeWarning, stacklevel=3)
                self.check(t1, y, m.plan.sources, m.src_bound)
                self.history.appendleft(y)
                np.maximum(self.running_max, np.abs(y), out=self.running_max)
                self.record_row(t1, StepInfo(n + 1, t1, its, res, ok))
                self.wall = time.perf_counter() - t_loop
        except Diverged as exc:
            status, message = "unstable", str(exc)
        except BaseException as exc:
            self.init_time = self.init_time or time.perf_counter() - t_init
            status = ("not-converged" if isinstance(exc, NonConvergenceError) else
                      "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed")
            exc.result = self.result(  # type: ignore[attr-defined]
                status, str(exc) or type(exc).__name__)
            raise
        finally:
            self.free()
        return self.result(status, message)

    def free(self) -> None:
        for s in self.slaves.values():
            try:
                s.terminate()
            except FMIError:
                pass
            finally:
                s.free()
        self.slaves = {}
