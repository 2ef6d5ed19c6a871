"""Coupling schemes of the co-simulation master: names, extrapolation and relaxation.

Nothing here touches an FMU: the master (:mod:`orchestrator.master`) calls these pieces on
numpy vectors of interface values. Conventions:

- The **iterated vector** ``x`` (shape ``(n,)``) holds the interface values at ``t + H`` that
  an FMU needs before the FMU producing them has stepped: in a Gauss–Seidel sweep the outputs
  of FMUs later in the order (or of the FMU itself) that feed earlier FMUs; in a Jacobi sweep
  all coupled outputs. The sweep maps it to ``G(x)``, the same outputs after stepping; the
  residual is ``r = G(x) - x``. Explicit schemes use one sweep with ``x`` extrapolated;
  the iterative scheme solves ``r(x) = 0`` at every macro step, restoring the FMU states
  between sweeps.
- Relaxations weigh components by their scales ``s`` (one per connection group, see
  :func:`group_scales`), so forces in N and displacements in m count alike:
  ``relative residual = max |r_i| / s_i``.

Scheme strings (:meth:`SchemeSpec.parse`)::

    jacobi
    gauss-seidel                 FMUs in the given order
    gauss-seidel:reverse         reversed order
    gauss-seidel:b,a             explicit order by FMU name
    iterative                    = iterative:aitken (Gauss–Seidel fixed point)
    iterative:constant:0.5       constant relaxation ω = 0.5 (default ω = 0.5)
    iterative:aitken             dynamic Aitken Δ² relaxation
    iterative:iqn-ils            interface quasi-Newton, least-squares Jacobian (IQN-ILS)
    iterative:iqn-imvj           interface quasi-Newton, multi-vector Jacobian (IQN-IMVJ)
    iterative:newton             Newton with a finite-difference interface Jacobian
    iterative:jacobian           Newton with the interface Jacobian the FMUs output
                                 (partial-derivative outputs, :mod:`orchestrator.partials`)
    iterative:aitken:reverse     any of the above with an order token (reverse or a,b,...)
    iterative:aitken:jacobi      Jacobi-type fixed point: all coupled values iterated
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .partials import parse_partial, partial_name  # noqa: F401 (re-exported)

KINDS = ("jacobi", "gauss-seidel", "iterative")
RELAXATIONS = ("constant", "aitken", "iqn-ils", "iqn-imvj", "newton", "jacobian")

class SchemeError(ValueError):
    """An unknown or malformed coupling-scheme string."""


@dataclass(frozen=True)
class SchemeSpec:
    """A parsed coupling scheme.

    ``kind`` in :data:`KINDS`; ``order``: ``None`` (FMUs in the given order), ``"reverse"`` or
    a tuple of FMU names; ``relax`` in :data:`RELAXATIONS` (iterative only); ``omega``: the
    constant relaxation factor, or the first factor of Aitken and IQN-ILS; ``fixed_point``:
    ``"gauss-seidel"`` or ``"jacobi"`` (which values the iterative scheme iterates on).
    """

    kind: str
    order: tuple[str, ...] | str | None = None
    relax: str | None = None
    omega: float = 0.5
    fixed_point: str = "gauss-seidel"

    @property
    def iterative(self) -> bool:
        return self.kind == "iterative"

    @classmethod
    def parse(cls, text: str) -> SchemeSpec:
        """Parse a scheme string (see the module docstring); SchemeError if unknown."""
        tokens = [t.strip() for t in str(text).strip().lower().split(":")]
        if not tokens or tokens[0] not in KINDS:
            raise SchemeError(
                f"unknown coupling scheme '{text}'; known: jacobi, gauss-seidel[:reverse|:A,B], "
                "iterative[:constant[:ω]|:aitken|:iqn-ils|:iqn-imvj|:newton|:jacobian]"
                "[:reverse|:A,B][:jacobi]")
        kind, rest = tokens[0], tokens[1:]
        if kind == "jacobi":
            if rest:
                raise SchemeError(f"'{text}': jacobi takes no options")
            return cls(kind="jacobi", fixed_point="jacobi")
        if kind == "gauss-seidel":
            if len(rest) > 1:
                raise SchemeError(f"'{text}': gauss-seidel takes one option (reverse or A,B,...)")
            return cls(kind=kind, order=_order(rest[0], text) if rest else None)
        relax, omega, order, fixed_point = "aitken", 0.5, None, "gauss-seidel"
        i = 0
        while i < len(rest):
            tok = rest[i]
            if tok in RELAXATIONS:
                relax = tok
                if tok == "constant" and i + 1 < len(rest) and _is_number(rest[i + 1]):
                    omega = float(rest[i + 1])
                    i += 1
            elif tok == "jacobi":
                fixed_point = "jacobi"
            elif tok.startswith("omega=") and _is_number(tok[6:]):
                omega = float(tok[6:])
            elif _is_number(tok):
                raise SchemeError(f"'{text}': a number is only allowed after 'constant'")
            else:
                order = _order(tok, text)
            i += 1
        if not 0.0 < omega <= 2.0:
            raise SchemeError(f"'{text}': relaxation factor ω = {omega} outside (0, 2]")
        if fixed_point == "jacobi" and order is not None:
            raise SchemeError(f"'{text}': an order has no meaning for the Jacobi fixed point")
        return cls(kind=kind, order=order, relax=relax, omega=omega, fixed_point=fixed_point)

    def __str__(self) -> str:
        parts = [self.kind]
        if self.kind == "iterative":
            parts.append(self.relax or "aitken")
            if self.relax == "constant":
                parts.append(f"{self.omega:g}")
            if self.fixed_point == "jacobi":
                parts.append("jacobi")
        if self.order == "reverse":
            parts.append("reverse")
        elif self.order:
            parts.append(",".join(self.order))
        return ":".join(parts)


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _order(tok: str, text: str) -> tuple[str, ...] | str:
    if tok == "reverse":
        return "reverse"
    if tok.startswith("order="):
        tok = tok[6:]
    names = tuple(n.strip() for n in tok.split(",") if n.strip())
    if not names or not all(re.fullmatch(r"[a-z_][\w\-]*", n) for n in names):
        raise SchemeError(f"'{text}': cannot read '{tok}' (expected a relaxation "
                          f"{', '.join(RELAXATIONS)}, 'reverse', 'jacobi' or an FMU order A,B)")
    return names


def resolve_order(order: tuple[str, ...] | str | None, names: Sequence[str]) -> list[str]:
    """The FMU order as a list of names: ``None`` → ``names``, "reverse", or a permutation."""
    if order is None:
        return list(names)
    if order == "reverse":
        return list(names)[::-1]
    given = [n.lower() for n in order]
    lower = {n.lower(): n for n in names}
    if sorted(given) != sorted(lower):
        raise SchemeError(f"order {','.join(order)} is not a permutation of the FMUs "
                          f"{', '.join(names)}")
    return [lower[n] for n in given]


# --- extrapolation -----------------------------------------------------------------------

def extrapolate(history: Sequence[np.ndarray], order: int) -> np.ndarray:
    """Polynomial extrapolation to ``t + H`` from values at ``t, t − H, t − 2H`` (newest first).

    ``order`` 0 (hold), 1 (linear: 2y₀ − y₁) or 2 (quadratic: 3y₀ − 3y₁ + y₂); it is lowered
    to ``len(history) − 1`` at the start of a run.
    """
    if order not in (0, 1, 2):
        raise ValueError(f"extrapolation order must be 0, 1 or 2, not {order}")
    p = min(order, len(history) - 1)
    if p == 0:
        return np.array(history[0], dtype=float)
    if p == 1:
        return 2.0 * history[0] - history[1]
    return 3.0 * history[0] - 3.0 * history[1] + history[2]


# --- residual scaling --------------------------------------------------------------------

def group_of(name: str) -> str:
    """Connection group of a source variable ``fmu.path.leaf``: ``fmu:leaf`` without indices.

    ``vehicle.wheelset[3].left.Fz`` → ``vehicle:Fz``; ``track.wheelset[1].rail_z`` →
    ``track:rail_z``. All values of one group share one residual scale.
    """
    fmu, _, var = name.partition(".")
    leaf = re.sub(r"\[[^\]]*\]", "", var.rsplit(".", 1)[-1])
    return f"{fmu}:{leaf}"


def group_scales(groups: Sequence[str], running_max: np.ndarray, current: np.ndarray,
                 floors: dict[str, float], default_floor: float) -> np.ndarray:
    """Scale per component: max(group's running max |value|, group's current max, floor).

    ``groups`` (n,) group names, ``running_max`` (n,) max |value| seen so far per component,
    ``current`` (n,) the current values; ``floors`` per-group absolute floors (units of the
    group), ``default_floor`` for the others. Returns (n,) positive scales.
    """
    g = np.asarray(groups)
    s = np.empty(len(g))
    mag = np.maximum(running_max, np.abs(current))
    for name in set(groups):
        m = g == name
        s[m] = max(float(mag[m].max()), floors.get(name, default_floor))
    return s


# --- relaxation --------------------------------------------------------------------------

class Relaxation:
    """Base of the fixed-point accelerators. Call order per macro step::

        relax.start_step()
        x1 = relax.update(x0, g0, s)   # g = G(x) after each sweep
        x2 = relax.update(x1, g1, s) ...
        relax.observe(xk, gk, s)       # the accepted sweep (not followed by an update)
        relax.end_step()

    Vectors have shape (n,) and physical units; ``s`` (n,) are the residual scales of the
    components, used for every inner product and least-squares fit (so the accelerators see
    ``x / s``). Stored history stays in physical units: a scale that changes from one macro
    step to the next does not spoil reused information.
    """

    def start_step(self) -> None:
        """Called before the first sweep of a macro step."""

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The next iterate from the current one ``x`` and its sweep result ``g = G(x)``."""
        raise NotImplementedError

    def observe(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> None:
        """Take note of the accepted sweep's (x, G(x)) without computing a new iterate."""

    def end_step(self) -> None:
        """Called once the macro step is accepted."""


class ConstantRelaxation(Relaxation):
    """x_{k+1} = x_k + ω r_k with r_k = G(x_k) − x_k."""

    def __init__(self, omega: float) -> None:
        self.omega = float(omega)

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        return x + self.omega * (g - x)


class AitkenRelaxation(Relaxation):
    """Dynamic Aitken Δ² relaxation (Irons & Tuck 1969; Küttler & Wall 2008).

    ω_k = −ω_{k−1} r̂_{k−1}·(r̂_k − r̂_{k−1}) / |r̂_k − r̂_{k−1}|² on scaled residuals
    r̂ = r / s; each macro step starts from the last ω of the previous step, limited to
    |ω| ≤ ``omega_max`` (first step: ``omega0``).
    """

    def __init__(self, omega0: float = 0.5, omega_max: float = 1.0) -> None:
        self.omega0 = float(omega0)
        self.omega_max = float(omega_max)
        self.omega = self.omega0
        self._r_prev: np.ndarray | None = None

    def start_step(self) -> None:
        self.omega = float(np.clip(self.omega, -self.omega_max, self.omega_max)) or self.omega0
        self._r_prev = None

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        r = (g - x) / s
        if self._r_prev is not None:
            d = r - self._r_prev
            dd = float(d @ d)
            if dd > 0.0:
                self.omega = -self.omega * float(self._r_prev @ d) / dd
        self._r_prev = r
        return x + self.omega * (g - x)


class IQNILS(Relaxation):
    """Interface quasi-Newton with an inverse Jacobian from a least-squares model (IQN-ILS).

    Degroote, Bathe & Vierendeels (2009). With V = [Δr] and W = [Δx̃] (differences of the
    residuals r = x̃ − x and of x̃ = G(x) between iterations, newest first, including the
    columns of the last ``reuse`` macro steps), c = argmin |(V c + r_k) / s| and
    x_{k+1} = x̃_k + W c. Nearly dependent columns are dropped by a QR filter (Haelterman
    et al. 2016, "QR2", :func:`qr_filter`) on the scaled V. Without columns (first iteration
    of the run): x_{k+1} = x_k + ω₀ r_k.
    """

    def __init__(self, omega0: float = 0.5, reuse: int = 8, filter_eps: float = 1e-6,
                 max_columns: int = 100) -> None:
        self.omega0 = float(omega0)
        self.reuse = int(reuse)
        self.filter_eps = float(filter_eps)
        self.max_columns = int(max_columns)
        self._old: list[tuple[np.ndarray, np.ndarray]] = []  # (V, W) of earlier steps
        self._V: list[np.ndarray] = []
        self._W: list[np.ndarray] = []
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self.columns_used = 0

    def start_step(self) -> None:
        self._V, self._W, self._prev = [], [], None

    def _matrices(self) -> tuple[np.ndarray, np.ndarray] | None:
        cols_v = list(reversed(self._V))
        cols_w = list(reversed(self._W))
        for V, W in reversed(self._old):
            cols_v += list(V.T)[::-1]
            cols_w += list(W.T)[::-1]
        cols_v, cols_w = cols_v[: self.max_columns], cols_w[: self.max_columns]
        if not cols_v:
            return None
        return np.column_stack(cols_v), np.column_stack(cols_w)

    def observe(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> None:
        r = g - x
        if self._prev is not None:
            r_prev, g_prev = self._prev
            self._V.append(r - r_prev)
            self._W.append(g - g_prev)
        self._prev = (r, g)

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        self.observe(x, g, s)
        r = g - x
        mats = self._matrices()
        if mats is not None:
            V, W = qr_filter(mats[0] / s[:, None], mats[1], self.filter_eps)
            self.columns_used = V.shape[1]
            if V.shape[1] > 0:
                c, *_ = np.linalg.lstsq(V, -r / s, rcond=None)
                return g + W @ c
        self.columns_used = 0
        return x + self.omega0 * r

    def end_step(self) -> None:
        if self._V and self.reuse > 0:
            self._old.append((np.column_stack(self._V), np.column_stack(self._W)))
            self._old = self._old[-self.reuse:]
        self._V, self._W, self._prev = [], [], None


class IQNIMVJ(IQNILS):
    """Interface quasi-Newton with a multi-vector inverse Jacobian (IQN-IMVJ).

    Lindner, Mehl, Scheufele & Uekermann (2015), "A comparison of various quasi-Newton
    schemes for partitioned fluid–structure interaction", Coupled Problems 2015. The inverse
    Jacobian of the residual is kept as an explicit matrix from one macro step to the next:
    in a step with current-step columns V, W (as in IQN-ILS, scaled by s),
    J = J_prev + (W − J_prev V) V⁺ and x_{k+1} = x̃_k − J r_k; at the end of the step
    J_prev ← J. The first iteration of a step is x̃_0 − J_prev r_0, a Newton-like step with
    the previous step's Jacobian; this is what makes it converge in a few iterations when the
    interface Jacobian changes slowly. Before the first columns: x_{k+1} = x_k + ω₀ r_k.
    """

    def __init__(self, omega0: float = 0.5, filter_eps: float = 1e-6) -> None:
        super().__init__(omega0, reuse=0, filter_eps=filter_eps)
        self._J: np.ndarray | None = None       # previous step's inverse Jacobian (scaled)
        self._J_step: np.ndarray | None = None

    def update(self, x: np.ndarray, g: np.ndarray, s: np.ndarray) -> np.ndarray:
        self.observe(x, g, s)
        r = (g - x) / s
        J = self._J
        if self._V:
            V, W = qr_filter(np.column_stack(self._V[::-1]) / s[:, None],
                             np.column_stack(self._W[::-1]) / s[:, None], self.filter_eps)
            self.columns_used = V.shape[1]
            if V.shape[1] > 0:
                base = np.zeros((r.size, r.size)) if J is None else J
                J = base + (W - base @ V) @ np.linalg.pinv(V)
        else:
            self.columns_used = 0
        if J is None:
            return x + self.omega0 * (g - x)
        self._J_step = J
        return g - s * (J @ r)

    def end_step(self) -> None:
        if self._J_step is not None:
            self._J = self._J_step
        self._J_step = None
        self._V, self._W, self._prev = [], [], None


def qr_filter(V: np.ndarray, W: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """QR2 filter of IQN-ILS: keep the columns (newest first) that add a direction.

    ``V``, ``W`` (n, m). Column j is dropped when its part orthogonal to the kept columns
    before it is smaller than ``eps`` times its norm (zero columns are dropped too), and all
    columns after the first n kept ones (n = interface size) are dropped.
    """
    n, m = V.shape
    norms = np.linalg.norm(V, axis=0)
    keep = np.flatnonzero(norms > 0.0)
    while keep.size:
        if keep.size > n:                 # more columns than the interface has directions
            keep = keep[:n]
        R = np.linalg.qr(V[:, keep], mode="r")
        bad = np.flatnonzero(np.abs(np.diag(R)) < eps * norms[keep])
        if not bad.size:
            break
        keep = np.delete(keep, bad[0])    # the newest column that adds no direction
    return V[:, keep], W[:, keep]


def make_relaxation(spec: SchemeSpec, *, reuse: int = 8, filter_eps: float = 1e-6,
                    omega_max: float = 1.0) -> Relaxation | None:
    """The accelerator object for an iterative ``spec`` (``None`` for Newton and explicit)."""
    if spec.relax == "constant":
        return ConstantRelaxation(spec.omega)
    if spec.relax == "aitken":
        return AitkenRelaxation(spec.omega, omega_max=omega_max)
    if spec.relax == "iqn-ils":
        return IQNILS(spec.omega, reuse=reuse, filter_eps=filter_eps)
    if spec.relax == "iqn-imvj":
        return IQNIMVJ(spec.omega, filter_eps=filter_eps)
    return None
