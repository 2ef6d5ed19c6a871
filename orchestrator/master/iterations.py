"""Iteration methods of the iterative coupling: what happens between the sweeps of one macro
step until the interface residual is below the tolerance.

An :class:`Iteration` gets a :class:`StepContext` (the time loop, :mod:`loop`) that sweeps
the FMUs from the saved states of the macro step, and the predicted iterate ``x``; it returns
``(sweeps, residual, converged, outputs of the accepted = last sweep)``. Two families:

* :class:`Accelerator` — fixed-point relaxation ``x ← update(x, G(x))`` (constant, Aitken,
  interface quasi-Newton; :mod:`accelerators`);
* Newton strategies on ``r(x) = G(x) − x`` — with a finite-difference interface Jacobian
  (:class:`FiniteDifferenceNewton`) or with the Jacobian the FMUs output as partial
  derivatives (:class:`InterfaceJacobianNewton`).

The registry of names is :data:`orchestrator.master.schemes.ITERATIONS`.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Protocol

import numpy as np
from scipy.linalg import lapack

from .options import Option

#: (sweeps, relative residual, converged, coupled outputs of the accepted sweep)
Outcome = tuple[int, float, bool, np.ndarray]


class StepContext(Protocol):
    """What the time loop offers an iteration during one macro step."""

    tol: float
    max_iter: int

    def sweep(self, x: np.ndarray, *, restore: bool = True, checked: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Sweep the FMUs over the step with iterate x (after restoring the step's saved
        states unless ``restore`` is False): (outputs y, G(x), scales s, relative
        residual); with ``checked`` a NaN/inf output stops the run as diverged."""
        ...

    def check_iterate(self, x: np.ndarray) -> None:
        """Stop the run as diverged if an iterate is not finite."""
        ...

    def interface_jacobian(self) -> np.ndarray:
        """dG/dx of the last sweep from the FMUs' partial-derivative outputs."""
        ...

    def diverged(self, message: str) -> Exception:
        """The exception that stops the run as diverged (status "unstable")."""
        ...


class Iteration:
    """Base of the iteration methods. ``name`` is the scheme token, ``summary`` one line of
    help, ``OPTIONS`` the options a scheme string may give (``name=value``)."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    OPTIONS: ClassVar[tuple[Option, ...]] = ()

    def __init__(self, **options: Any) -> None:
        known = {o.name: o for o in self.OPTIONS}
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise TypeError(f"{type(self).__name__}: unknown option(s) {', '.join(unknown)}")
        for o in self.OPTIONS:
            setattr(self, o.name, o.kind(options.get(o.name, o.default)))

    def solve(self, ctx: StepContext, x: np.ndarray) -> Outcome:
        raise NotImplementedError


class Accelerator(Iteration):
    """Fixed-point relaxation. Call order per macro step::

        start_step()
        x1 = update(x0, g0, s)   # g = G(x) after each sweep
        x2 = update(x1, g1, s) ...
        observe(xk, gk, s)       # the accepted sweep (not followed by an update)
        end_step()

    Stored history stays in physical units: a scale that changes from one macro step to the
    next does not spoil reused information.
    """

    def solve(self, ctx: StepContext, x: np.ndarray) -> Outcome:
        self.start_step()
        s_step = None
        k, res, y = 0, math.inf, np.zeros(0)
        for k in range(1, ctx.max_iter + 1):
            y, g, s, res = ctx.sweep(x, restore=k > 1)
            s_step = s if s_step is None else s_step  # one weighting per macro step
            if res <= ctx.tol or k == ctx.max_iter:
                self.observe(x, g, s_step)
                break
            x = self.update(x, g, s_step)
            ctx.check_iterate(x)
        self.end_step()
        return k, res, res <= ctx.tol, y

    def start_step(self) -> None:
        """Called before the first sweep of a macro step."""

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The next iterate from the current one ``x`` and its sweep result ``g = G(x)``."""
        raise NotImplementedError

    def observe(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> None:
        """Take note of the accepted sweep's (x, G(x)) without computing a new iterate."""

    def end_step(self) -> None:
        """Called once the macro step is accepted."""


class FiniteDifferenceNewton(Iteration):
    """Newton on r(x) = G(x) − x with a forward-difference Jacobian of G.

    Sweeps: 1 at the prediction, n for the Jacobian (step ``h`` × scale per component),
    then Newton updates with that Jacobian (at least one, even past ``max_iter``, so that
    the accepted sweep is the last one) until converged or ``max_iter`` sweeps.
    """

    name = "newton"
    summary = "Newton with a finite-difference interface Jacobian (n + 1 sweeps to build it)"
    OPTIONS = (Option("h", float, 1e-7, "finite-difference step relative to the scale"),)
    h: float

    def solve(self, ctx: StepContext, x: np.ndarray) -> Outcome:
        y, g, s, res = ctx.sweep(x, restore=False)
        k = 1
        if res <= ctx.tol or k >= ctx.max_iter:
            return k, res, res <= ctx.tol, y
        n = x.size
        J = np.empty((n, n))
        for j in range(n):
            h = self.h * s[j]
            xp = x.copy()
            xp[j] += h
            _, gp, _, _ = ctx.sweep(xp, checked=False)
            J[:, j] = (gp - g) / h
            k += 1
        A = J - np.eye(n)
        while True:
            dx, *_ = np.linalg.lstsq(A, -(g - x), rcond=None)
            x = x + dx
            ctx.check_iterate(x)
            y, g, _, res = ctx.sweep(x)
            k += 1
            if res <= ctx.tol or k >= ctx.max_iter:
                return k, res, res <= ctx.tol, y


class InterfaceJacobianNewton(Iteration):
    """Newton on r(x) = G(x) − x with dG/dx from the FMUs' partial-derivative outputs (the
    interface-Jacobian idea of Sicklinger et al. 2014, IJNME 98:418), read after the first
    sweep of the step and again after any sweep that reduced the residual by less than
    1/``refresh`` (the Jacobian of an FMU is that of its last doStep)."""

    name = "jacobian"
    summary = ("Newton with the interface Jacobian chained from the FMUs' partial-derivative "
               "outputs 'd(out)/d(in)'")
    OPTIONS = (Option("refresh", float, 0.05, "re-read the partial derivatives after a sweep "
                      "that reduced the residual by less than this factor", hi=1.0),)
    refresh: float

    def solve(self, ctx: StepContext, x: np.ndarray) -> Outcome:
        y, g, s, res = ctx.sweep(x, restore=False)
        k, A, res_prev = 1, None, math.inf
        fixed = np.zeros(x.size, dtype=bool)
        lu = piv = None
        while res > ctx.tol and k < ctx.max_iter:
            if A is None or res > self.refresh * res_prev:
                JG = ctx.interface_jacobian()
                if not np.isfinite(JG).all():
                    raise ctx.diverged("an FMU's partial-derivative outputs are not finite")
                A = np.eye(x.size) - JG
                fixed = np.logical_not(JG.any(axis=1))  # G_i independent of x: x_i = G_i
                # LU once per Jacobian: the sweeps that keep it reuse the factors
                lu, piv, info = lapack.dgetrf(A)
                if info != 0:                    # exactly singular: least squares instead
                    lu = piv = None
            res_prev = res
            if lu is not None:
                dx = lapack.dgetrs(lu, piv, g - x)[0]
            else:
                dx = np.linalg.lstsq(A, g - x, rcond=None)[0]
            # exactly, not x_i + (G_i − x_i) rounded: an FMU that caches work by its inputs
            # (the track's prediction at the contact positions) then sees the same value
            x = np.where(fixed, g, x + dx)
            ctx.check_iterate(x)
            y, g, _, res = ctx.sweep(x)
            k += 1
        return k, res, res <= ctx.tol, y
