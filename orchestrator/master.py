"""A fixed-step co-simulation master over any FMI 2.0 co-simulation FMUs (fmpy).

Usage::

    m = Master({"a": "MassA.fmu", "b": "MassB.fmu"},
               [("a.x1", "b.x1"), ("a.v1", "b.v1"), ("b.Fc", "a.F")],
               parameters={"a": {"x0": 0.01}}, H=1e-3, t_stop=1.0, record=["a.x1", "b.x2"])
    res = m.run("iterative:iqn-ils", tol=1e-10, max_iter=30, extrapolation=1,
                on_nonconvergence="stop", callback=lambda t, row, info: ...)
    res.times, res["a.x1"], res.iterations, res.residuals, res.status

    m = Master.from_ssd("SystemStructure.ssd", H=1e-3)   # components, connections, parameters

Names: ``"<fmu>.<variable>"`` with the FMU name of the ``fmus`` mapping (or the SSD component
name) before the first dot. Connections go from an output (Real) to an input (Real); each input
has at most one source; unconnected inputs keep their start values (or values given as
parameters).

Time grid (DESIGN.md §3 and STYLE.md): macro step ``n`` runs from ``t_n = t_start + n·H`` to
``t_{n+1}``; ``H`` must be an integer multiple of every FMU's DefaultExperiment stepSize. The
inputs set before ``doStep(t_n, H)`` are the values at ``t_{n+1}``; outputs read after it are at
``t_{n+1}``. Hence Jacobi extrapolates every input from the values at ``t_n, t_{n−1}, ...``;
Gauss–Seidel extrapolates the inputs coming from FMUs later in the order and passes the fresh
outputs at ``t_{n+1}`` forward; the iterative scheme solves the fixed point ``x = G(x)`` on the
interface values at ``t_{n+1}`` (see :mod:`orchestrator.coupling` for which values are
iterated), rolling the FMUs back with fmi2GetFMUstate/fmi2SetFMUstate between sweeps. At
H = dt a converged iterative run therefore reproduces the monolithic time integration of the
FMUs' internal schemes (measured: 1e-13 relative on the test FMUs); at H = k·dt it differs by
how each FMU treats its inputs inside the macro step (e.g. linear interpolation).

Interface Jacobians (scheme ``iterative:jacobian``): FMI 2.0 co-simulation has no standard
way to hand out the partial derivatives of outputs with respect to inputs (directional
derivatives are optional, and pythonfmu does not implement them), so an FMU may declare them as
outputs named ``'d(<output>)/d(<input>)'`` (:mod:`orchestrator.partials`): the
derivative of ``<output>`` after the last doStep with respect to ``<input>`` of that step.
Undeclared pairs count as zero. The master chains them along the sweep order into dG/dx and
runs Newton on the interface (the idea of Sicklinger et al. 2014, "Interface Jacobian-based
co-simulation", IJNME 98:418); with exact partial derivatives it converges quadratically, as
a monolithic Newton does.

Convergence test: the relative residual of a sweep is ``max_i |G_i(x) − x_i| / s_i`` with one
scale per connection group (:func:`orchestrator.coupling.group_of`, e.g. all ``Fz`` of the
vehicle): the largest |value| of the group seen so far in the run or in this sweep, but at
least the group's ``floors`` entry (absolute, in the group's units; default
``default_floor``). Give floors for groups that start at zero (forces of a system at rest),
or roundoff can keep the relative residual above a tight ``tol``.

Initialization: all FMUs are set up (parameters, enterInitializationMode); the outputs are
propagated along the connections until nothing changes (at most N + 1 sweeps); then every FMU
leaves initialization mode and the outputs at ``t_start`` are the first history point and the
first recorded row.

Outcomes of :meth:`Master.run`: a :class:`MasterResult` with ``status`` "stable" (finished),
"unstable" (a coupled or recorded value became NaN/inf or exceeded ``bound``: stopped, rows so
far kept) or, with ``on_nonconvergence="warn"``, "stable" with warnings. Exceptions
(:class:`NonConvergenceError` with ``on_nonconvergence="stop"``, :class:`orchestrator.fmi.FMIError`
from an FMU, KeyboardInterrupt) carry the partial result as ``exc.result``; rows already passed
to ``callback`` stay wherever the caller wrote them. Setup mistakes (unknown FMU or variable,
wrong causality, H not a multiple, unknown scheme) raise :class:`MasterError` before any
FMU is instantiated.
"""

from __future__ import annotations

import atexit
import math
import shutil
import tempfile
import time as _time
import warnings
import xml.etree.ElementTree as ET
import zipfile
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator import coupling as cp
from orchestrator.fmi import FMIError, ModelInfo, Slave, load_slave, read_model


class MasterError(ValueError):
    """A co-simulation set-up that cannot run (caught before any FMU is instantiated)."""


class NonConvergenceError(RuntimeError):
    """A macro step of the iterative scheme did not converge (``on_nonconvergence="stop"``).

    ``t`` (s, end of the step), ``residual`` (relative), ``iterations``, ``result`` (partial).
    """

    def __init__(self, message: str, t: float, residual: float, iterations: int) -> None:
        super().__init__(message)
        self.t, self.residual, self.iterations = t, residual, iterations
        self.result: MasterResult | None = None


@dataclass(frozen=True)
class Connection:
    """``src`` (an output, ``fmu.var``) feeds ``dst`` (an input, ``fmu.var``)."""

    src: str
    dst: str

    @property
    def src_fmu(self) -> str:
        return split_name(self.src)[0]

    @property
    def dst_fmu(self) -> str:
        return split_name(self.dst)[0]


def split_name(name: str) -> tuple[str, str]:
    """``"vehicle.wheelset[1].left.Fz"`` → ``("vehicle", "wheelset[1].left.Fz")``."""
    fmu, dot, var = str(name).partition(".")
    if not dot or not fmu or not var:
        raise MasterError(f"'{name}' is not of the form <fmu>.<variable>")
    return fmu, var


@dataclass
class StepInfo:
    """What the master reports per macro step (passed to the callback with each row).

    ``n`` macro-step index (0 for the initial row), ``t`` (s) time of the row, ``iterations``
    (sweeps of the FMUs for this step, including finite-difference sweeps of Newton; 1 for
    explicit schemes, 0 for the initial row), ``residual`` (relative interface residual of the
    accepted sweep; for explicit schemes the defect between the extrapolated and the computed
    values), ``converged``.
    """

    n: int
    t: float
    iterations: int
    residual: float
    converged: bool


@dataclass
class MasterResult:
    """Recorded rows and per-step diagnostics of one run.

    ``names`` recorded variables (``fmu.var``); ``times`` (n_rows,) s; ``values``
    (n_rows, n_names); ``iterations``, ``residuals``, ``converged`` (n_rows − 1,) per macro step;
    ``status`` "stable" (finished), "unstable" (diverged, stopped), or on the partial result
    attached to an exception "not-converged", "failed" (FMU error) or "interrupted";
    ``message`` why a run stopped early; ``scheme`` and ``order`` (FMU order of the sweeps)
    as run; ``wall_time`` (s, the stepping loop), ``init_time`` (s, loading and
    initialization).
    """

    names: list[str]
    times: np.ndarray
    values: np.ndarray
    iterations: np.ndarray
    residuals: np.ndarray
    converged: np.ndarray
    status: str
    message: str
    scheme: str
    order: list[str]
    H: float
    wall_time: float
    init_time: float
    warnings: list[str] = field(default_factory=list)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"'{name}' was not recorded; recorded: {', '.join(self.names)}") \
                from None

    @property
    def ok(self) -> bool:
        return self.status == "stable"

    @property
    def mean_iterations(self) -> float:
        return float(self.iterations.mean()) if self.iterations.size else 0.0

    @property
    def max_iterations(self) -> int:
        return int(self.iterations.max()) if self.iterations.size else 0

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {"scheme": self.scheme, "order": list(self.order), "H": self.H,
                "status": self.status,
                "message": self.message, "steps": int(self.iterations.size),
                "t_end": float(self.times[-1]) if self.times.size else None,
                "mean_iterations": self.mean_iterations,
                "max_iterations": self.max_iterations,
                "max_residual": float(self.residuals.max()) if self.residuals.size else 0.0,
                "not_converged_steps": int((~self.converged).sum()),
                "wall_time": self.wall_time, "init_time": self.init_time,
                "warnings": list(self.warnings)}


# --- SSP system structure ----------------------------------------------------------------

@dataclass
class SystemSpec:
    """Components (name → FMU path), connections, parameters and times read from an SSD."""

    fmus: dict[str, Path]
    connections: list[Connection]
    parameters: dict[str, dict[str, Any]]
    t_start: float | None = None
    t_stop: float | None = None


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _local(c.tag) == name]


def _parameter_values(binding: ET.Element, base: Path) -> dict[str, Any]:
    """Parameters of one ssd:ParameterBinding (inline ssv:ParameterSet or ``source`` file)."""
    src = binding.get("source")
    if src:
        path = base / src
        if not path.is_file():
            raise MasterError(f"parameter file {path} (ParameterBinding source) not found")
        root = ET.parse(path).getroot()
    else:
        vals = _children(binding, "ParameterValues")
        if not vals:
            return {}
        sets = [c for c in vals[0] if _local(c.tag) == "ParameterSet"]
        if not sets:
            return {}
        root = sets[0]
    prefix = binding.get("prefix", "")
    out: dict[str, Any] = {}
    for p in root.iter():
        if _local(p.tag) != "Parameter":
            continue
        for v in p:
            kind, value = _local(v.tag), v.get("value")
            if value is None:
                continue
            if kind == "Real":
                out[prefix + p.get("name", "")] = float(value)
            elif kind in ("Integer", "Enumeration"):
                out[prefix + p.get("name", "")] = int(value)
            elif kind == "Boolean":
                out[prefix + p.get("name", "")] = value.strip().lower() in ("true", "1")
            elif kind == "String":
                out[prefix + p.get("name", "")] = value
    return out


def read_ssd(path: str | Path) -> SystemSpec:
    """Read an SSP 1.0 SystemStructure.ssd (or an .ssp archive holding one).

    Uses ``ssd:Component/@name,@source`` (relative to the SSD's folder), ``ssd:Connection``
    (``startElement.startConnector`` → ``endElement.endConnector``), ParameterBindings
    (inline ssv:ParameterSet or external .ssv; on a component: names relative to it; on the
    system: ``component.variable``) and ``ssd:DefaultExperiment`` start/stop times.
    """
    p = Path(path)
    if not p.is_file():
        raise MasterError(f"system structure file not found: {p}")
    if p.suffix.lower() == ".ssp":
        try:
            p = Path(extracted(p)) / "SystemStructure.ssd"
        except zipfile.BadZipFile:
            raise MasterError(f"{path} is not an SSP (zip) archive") from None
        if not p.is_file():
            raise MasterError(f"{path} holds no SystemStructure.ssd")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise MasterError(f"cannot parse {p}: {exc}") from None
    base = p.parent
    systems = [e for e in root.iter() if _local(e.tag) == "System"]
    if not systems:
        raise MasterError(f"{p} has no ssd:System")
    system = systems[0]
    fmus: dict[str, Path] = {}
    params: dict[str, dict[str, Any]] = {}
    for elements in _children(system, "Elements"):
        for comp in elements:
            if _local(comp.tag) != "Component":
                raise MasterError(f"{p}: nested element <{_local(comp.tag)}> not supported")
            name, source = comp.get("name"), comp.get("source")
            if not name or not source:
                raise MasterError(f"{p}: a Component needs name and source attributes")
            fmus[name] = (base / source.removeprefix("file:")).resolve()
            for bindings in _children(comp, "ParameterBindings"):
                for b in _children(bindings, "ParameterBinding"):
                    params.setdefault(name, {}).update(_parameter_values(b, base))
    for bindings in _children(system, "ParameterBindings"):
        for b in _children(bindings, "ParameterBinding"):
            for full, value in _parameter_values(b, base).items():
                comp, var = split_name(full)
                params.setdefault(comp, {})[var] = value
    conns = []
    for cons in _children(system, "Connections"):
        for c in _children(cons, "Connection"):
            se, sc = c.get("startElement"), c.get("startConnector")
            ee, ec = c.get("endElement"), c.get("endConnector")
            if not (se and ee and sc and ec):
                raise MasterError(f"{p}: connection {sc} → {ec}: connections to the system "
                                  "boundary are not supported (give startElement and endElement)")
            conns.append(Connection(f"{se}.{sc}", f"{ee}.{ec}"))
    t0 = t1 = None
    for de in root.iter():
        if _local(de.tag) == "DefaultExperiment":
            t0 = float(de.get("startTime")) if de.get("startTime") else None
            t1 = float(de.get("stopTime")) if de.get("stopTime") else None
    return SystemSpec(fmus=fmus, connections=conns, parameters=params, t_start=t0, t_stop=t1)


_EXTRACTED: dict[tuple[str, int, int], str] = {}
_EXTRACT_ROOT: list[str] = []


def extracted(path: str | Path) -> str:
    """Folder holding the unzipped archive ``path`` (FMU or SSP), extracted once per process.

    Keyed by resolved path, modification time and size, so a rebuilt file is extracted
    again. All folders live in one temporary root removed at interpreter exit; the FMUs of
    all Masters of a process share them (and thereby one loaded copy of each library).
    """
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    if key not in _EXTRACTED:
        if not _EXTRACT_ROOT:
            root = tempfile.mkdtemp(prefix="ttbi-master-")
            atexit.register(shutil.rmtree, root, True)
            _EXTRACT_ROOT.append(root)
        out = Path(_EXTRACT_ROOT[0], f"{len(_EXTRACTED)}-{p.stem}")
        with zipfile.ZipFile(p) as z:
            z.extractall(out)
        _EXTRACTED[key] = str(out)
    return _EXTRACTED[key]


# --- set-up checks -----------------------------------------------------------------------

def allowed_step(step_sizes: Mapping[str, float | None]) -> Fraction | None:
    """Least common multiple of the FMUs' step sizes (s), as a Fraction; None if none given."""
    lcm: Fraction | None = None
    for dt in step_sizes.values():
        if dt is None:
            continue
        f = Fraction(dt).limit_denominator(10**12)
        if lcm is None:
            lcm = f
        else:
            num = math.lcm(lcm.numerator * f.denominator, f.numerator * lcm.denominator)
            lcm = Fraction(num, lcm.denominator * f.denominator)
    return lcm


def check_macro_step(H: float, step_sizes: Mapping[str, float | None]) -> None:
    """MasterError unless H is a positive integer multiple of every FMU step size."""
    if not (H > 0 and math.isfinite(H)):
        raise MasterError(f"macro step H = {H} s must be positive")
    bad = []
    for name, dt in step_sizes.items():
        if dt is None:
            continue
        k = H / dt
        if round(k) < 1 or abs(k - round(k)) > 1e-9 * max(1.0, k):
            bad.append(f"{name}: dt = {dt:g} s")
    if bad:
        lcm = float(allowed_step(step_sizes) or 0.0)
        raise MasterError(
            f"macro step H = {H:g} s is not an integer multiple of the FMU step size "
            f"({'; '.join(bad)}); allowed: H = k × {lcm:g} s, e.g. "
            f"{', '.join(f'{k * lcm:g}' for k in (1, 2, 3, 4, 5))} s")


def _did_you_mean(name: str, info: ModelInfo) -> str:
    """"; did you mean a, b?" with the FMU's variable names closest to ``name`` (or "")."""
    import difflib

    close = difflib.get_close_matches(name, list(info.variables), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(close)}?" if close else ""


def _check_parameter(info: ModelInfo, fmu: str, name: str, value: Any) -> None:
    """MasterError unless ``value`` can be set to variable ``name`` of FMU ``fmu``."""
    if name not in info.variables:
        raise MasterError(f"parameter '{fmu}.{name}': FMU '{fmu}' ({info.path.name}) has no "
                          f"such variable{_did_you_mean(name, info)}")
    v = info.variables[name]
    if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
        raise MasterError(f"parameter '{fmu}.{name}' cannot be set (causality {v.causality})")
    convert = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool, "String": str}
    try:
        if v.type in ("Real", "Integer", "Enumeration") and isinstance(value, str):
            raise ValueError
        convert[v.type](value)
    except (TypeError, ValueError, KeyError):
        raise MasterError(f"parameter '{fmu}.{name}' is {v.type}; cannot set it to "
                          f"{value!r}") from None


@dataclass
class _Plan:
    """Index arrays of one coupled system (built once per Master)."""

    names: list[str]                    # FMU names
    conns: list[Connection]
    sources: list[str]                  # unique source names fmu.var
    conn_src: np.ndarray                # (m,) source index of each connection
    src_of: dict[str, np.ndarray]       # fmu → source indices it produces
    src_vrs: dict[str, list[int]]       # fmu → their value references
    in_conn: dict[str, np.ndarray]      # fmu → connection indices it consumes
    in_vrs: dict[str, list[int]]        # fmu → their value references
    rec_vrs: dict[str, list[int]]       # fmu → value references of recorded variables
    rec_cols: dict[str, np.ndarray]     # fmu → their columns in the recorded row


def _plan(infos: Mapping[str, ModelInfo], conns: Sequence[Connection],
          record: Sequence[str]) -> _Plan:
    def var(name: str, role: str, want: tuple[str, ...]) -> int:
        fmu, v = split_name(name)
        if fmu not in infos:
            raise MasterError(f"{role} '{name}': no FMU called '{fmu}' (FMUs: "
                              f"{', '.join(infos)})")
        info = infos[fmu]
        if v not in info.variables:
            raise MasterError(f"{role} '{name}': FMU '{fmu}' ({info.path.name}) has no "
                              f"variable '{v}'{_did_you_mean(v, info)}")
        sv = info.variables[v]
        if sv.type != "Real":
            raise MasterError(f"{role} '{name}' is {sv.type}; only Real values can be "
                              "coupled or recorded")
        if want and sv.causality not in want:
            raise MasterError(f"{role} '{name}' has causality '{sv.causality}', expected "
                              f"{' or '.join(want)}")
        return sv.vr

    names = list(infos)
    sources: list[str] = []
    conn_src = []
    seen_dst: dict[str, str] = {}
    in_conn: dict[str, list[int]] = {n: [] for n in names}
    in_vrs: dict[str, list[int]] = {n: [] for n in names}
    src_of: dict[str, list[int]] = {n: [] for n in names}
    src_vrs: dict[str, list[int]] = {n: [] for n in names}
    for c_i, c in enumerate(conns):
        svr = var(c.src, f"connection {c.src} → {c.dst}: source", ("output",))
        dvr = var(c.dst, f"connection {c.src} → {c.dst}: destination", ("input",))
        if c.src_fmu == c.dst_fmu:
            raise MasterError(f"connection {c.src} → {c.dst} joins an FMU to itself")
        if c.dst in seen_dst:
            raise MasterError(f"input {c.dst} has two sources: {seen_dst[c.dst]} and {c.src}")
        seen_dst[c.dst] = c.src
        if c.src not in sources:
            sources.append(c.src)
            src_of[c.src_fmu].append(len(sources) - 1)
            src_vrs[c.src_fmu].append(svr)
        conn_src.append(sources.index(c.src))
        in_conn[c.dst_fmu].append(c_i)
        in_vrs[c.dst_fmu].append(dvr)
    rec_vrs: dict[str, list[int]] = {n: [] for n in names}
    rec_cols: dict[str, list[int]] = {n: [] for n in names}
    for j, r in enumerate(record):
        rec_vrs[split_name(r)[0]].append(var(r, "recorded variable", ()))
        rec_cols[split_name(r)[0]].append(j)
    as_arr = {k: np.asarray(v, dtype=int) for k, v in src_of.items()}
    return _Plan(names=names, conns=list(conns), sources=sources,
                 conn_src=np.asarray(conn_src, dtype=int), src_of=as_arr, src_vrs=src_vrs,
                 in_conn={k: np.asarray(v, dtype=int) for k, v in in_conn.items()},
                 in_vrs=in_vrs, rec_vrs=rec_vrs,
                 rec_cols={k: np.asarray(v, dtype=int) for k, v in rec_cols.items()})


# --- the master --------------------------------------------------------------------------

Callback = Callable[[float, np.ndarray, StepInfo], None]


class Master:
    """Fixed-step master over N ≥ 2 FMI 2.0 co-simulation FMUs (see the module docstring).

    ``fmus`` name → FMU path (names must not contain dots); ``connections`` pairs
    ``(src, dst)`` or :class:`Connection`; ``parameters`` fmu → {variable: value} set before
    initialization; ``H`` macro step (s; default the smallest allowed); ``t_start``,
    ``t_stop`` (s; the run ends at the first grid point ``t_start + n·H ≥ t_stop``);
    ``record`` variables to record (default: all Real outputs of all FMUs except partial
    derivatives, see below); ``bound`` absolute magnitude above which a coupled or recorded
    value of an accepted step counts as diverged,
    ``bounds`` overrides it per variable (``fmu.var``) or connection group (``fmu:leaf``);
    values inside the iterations of a step are only checked for NaN/inf; ``floors`` per
    connection group (see :func:`orchestrator.coupling.group_of`) and ``default_floor``:
    absolute lower limits of the residual scales, in the units of the group.

    The FMUs are extracted once per process (:func:`extracted`) and instantiated afresh by
    every :meth:`run`.
    """

    def __init__(self, fmus: Mapping[str, str | Path],
                 connections: Iterable[tuple[str, str] | Connection],
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 H: float | None = None, t_start: float = 0.0, t_stop: float | None = None,
                 record: Sequence[str] | None = None, *, bound: float = 1e12,
                 bounds: Mapping[str, float] | None = None,
                 floors: Mapping[str, float] | None = None,
                 default_floor: float = 1e-12) -> None:
        if len(fmus) < 2:
            raise MasterError(f"a co-simulation needs at least two FMUs, got {len(fmus)}")
        for name in fmus:
            if not name or "." in name:
                raise MasterError(f"FMU name '{name}' must be non-empty and without dots")
        self.paths = {n: Path(p) for n, p in fmus.items()}
        infos = {}
        for n, p in self.paths.items():
            try:
                infos[n] = read_model(p)
            except FMIError as exc:
                raise MasterError(f"FMU '{n}': {exc}") from None
        self.infos: dict[str, ModelInfo] = infos
        self.connections = [c if isinstance(c, Connection) else Connection(*c)
                            for c in connections]
        if not self.connections:
            raise MasterError("no connections between the FMUs")
        self.parameters = {n: dict(v) for n, v in (parameters or {}).items()}
        for n, vals in self.parameters.items():
            if n not in infos:
                raise MasterError(f"parameters for unknown FMU '{n}' (FMUs: {', '.join(infos)})")
            for v, value in vals.items():
                _check_parameter(infos[n], n, v, value)
        steps = {n: i.default_step for n, i in infos.items()}
        lcm = allowed_step(steps)
        self.H = float(H) if H is not None else float(lcm) if lcm is not None else None
        if self.H is None:
            raise MasterError("no macro step H given and no FMU declares a stepSize")
        check_macro_step(self.H, steps)
        if t_stop is None:
            stops = [i.default_stop for i in infos.values() if i.default_stop is not None]
            if not stops:
                raise MasterError("no t_stop given and no FMU declares a stopTime")
            t_stop = min(stops)
        if not t_stop > t_start:
            raise MasterError(f"t_stop = {t_stop} s must be after t_start = {t_start} s")
        self.t_start, self.t_stop = float(t_start), float(t_stop)
        self.n_steps = max(1, math.ceil((self.t_stop - self.t_start) / self.H - 1e-9))
        if record is None:
            record = [f"{n}.{v}" for n, i in infos.items() for v in i.names("output")
                      if i.variables[v].type == "Real" and cp.parse_partial(v) is None]
        self.record = list(record)
        self.plan = _plan(infos, self.connections, self.record)
        self.bound = float(bound)
        self.bounds = dict(bounds or {})
        known = set(self.record) | set(self.plan.sources) | set(self.groups_all())
        unknown = sorted(set(self.bounds) - known)
        if unknown:
            raise MasterError(f"bounds for {', '.join(unknown)}: neither a recorded or coupled "
                              "variable nor a connection group")
        self.floors = dict(floors or {})
        self.default_floor = float(default_floor)
        self.groups = [cp.group_of(s) for s in self.plan.sources]
        self.rec_bound = self.bound_vector(self.record)
        self.src_bound = self.bound_vector(self.plan.sources)

    def groups_all(self) -> list[str]:
        """Connection groups of the coupled and recorded variables."""
        return [cp.group_of(n) for n in [*self.plan.sources, *self.record]]

    def bound_vector(self, names: Sequence[str]) -> np.ndarray:
        """Divergence bound per name: by name, else by group, else ``bound``."""
        return np.array([self.bounds.get(n, self.bounds.get(cp.group_of(n), self.bound))
                         for n in names], dtype=float)

    @classmethod
    def from_ssd(cls, path: str | Path, H: float | None = None, *,
                 t_stop: float | None = None,
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 **kwargs: Any) -> Master:
        """A Master from an SSP system structure; ``parameters`` override the SSD's values."""
        spec = read_ssd(path)
        params = {n: dict(v) for n, v in spec.parameters.items()}
        for n, vals in (parameters or {}).items():
            params.setdefault(n, {}).update(vals)
        t0 = kwargs.pop("t_start", spec.t_start if spec.t_start is not None else 0.0)
        return cls(spec.fmus, spec.connections, params, H=H, t_start=t0,
                   t_stop=t_stop if t_stop is not None else spec.t_stop, **kwargs)

    def _load(self) -> dict[str, Slave]:
        slaves: dict[str, Slave] = {}
        try:
            for n in self.plan.names:
                slaves[n] = load_slave(extracted(self.paths[n]), n)
        except BaseException:
            for s in slaves.values():
                s.free()
            raise
        return slaves

    def run(self, scheme: str | cp.SchemeSpec = "jacobi", *, tol: float = 1e-8,
            max_iter: int = 50, extrapolation: int = 0, on_nonconvergence: str = "stop",
            callback: Callback | None = None, order: Sequence[str] | str | None = None,
            reuse: int = 8, filter_eps: float = 1e-6, omega_max: float = 1.0) -> MasterResult:
        """Run the co-simulation from ``t_start`` to ``t_stop`` with one coupling scheme.

        ``scheme`` a scheme string or :class:`SchemeSpec`; ``tol`` relative interface residual
        to reach (iterative); ``max_iter`` sweeps per macro step at most; ``extrapolation``
        order 0/1/2 of the predicted interface values (the values explicit schemes use and
        the first iterate of the iterative scheme); ``on_nonconvergence`` "stop" (raise
        NonConvergenceError) or "warn" (accept the last sweep, warn, go on); ``callback(t, row,
        info)`` for every recorded row; ``order`` overrides the scheme's FMU order; ``reuse``
        macro steps whose IQN-ILS columns are kept; ``filter_eps`` IQN-ILS QR-filter
        threshold; ``omega_max`` limit of Aitken's first factor per step.
        """
        spec = scheme if isinstance(scheme, cp.SchemeSpec) else _parse(scheme)
        if on_nonconvergence not in ("stop", "warn"):
            raise MasterError(f"on_nonconvergence must be 'stop' or 'warn', not "
                              f"'{on_nonconvergence}'")
        if extrapolation not in (0, 1, 2):
            raise MasterError(f"extrapolation order must be 0, 1 or 2, not {extrapolation}")
        if spec.iterative:
            if not tol > 0 or max_iter < 1:
                raise MasterError(f"need tol > 0 and max_iter ≥ 1 (got {tol}, {max_iter})")
            no_state = [n for n, i in self.infos.items() if not i.can_get_set_state]
            if no_state:
                raise MasterError(f"iterative coupling rolls back with fmi2GetFMUstate/"
                                  f"fmi2SetFMUstate, which {', '.join(no_state)} cannot do "
                                  "(canGetAndSetFMUstate=false)")
        try:
            seq = cp.resolve_order(order if order is not None else spec.order, self.plan.names)
        except cp.SchemeError as exc:
            raise MasterError(str(exc)) from None
        loop = _Loop(self, spec, seq, tol=tol, max_iter=max_iter, extrapolation=extrapolation,
                    on_nonconvergence=on_nonconvergence, callback=callback,
                    relax=cp.make_relaxation(spec, reuse=reuse, filter_eps=filter_eps,
                                             omega_max=omega_max))
        return loop.run()


def _parse(text: str) -> cp.SchemeSpec:
    try:
        return cp.SchemeSpec.parse(text)
    except cp.SchemeError as exc:
        raise MasterError(str(exc)) from None


# --- the stepping loop -------------------------------------------------------------------


def _partials(master: Master, order: Sequence[str], iterated: np.ndarray) -> dict[
        str, tuple[np.ndarray, np.ndarray, list[int]]]:
    """Per FMU the partial-derivative outputs ``'d(out)/d(in)'`` (:func:`cp.parse_partial`)
    between its coupled outputs and its coupled inputs that the chain rule needs: (rows into
    its coupled outputs, columns into its coupled inputs, value references). An output's row
    is needed when the output is iterated or feeds an input that has partial derivatives of
    its own. MasterError if no FMU has any."""
    plan = master.plan
    found: dict[str, list[tuple[int, int, int]]] = {}
    differentiable: set[int] = set()          # connections into inputs with partials
    for n in order:
        info = master.infos[n]
        src_pos = {split_name(plan.sources[j])[1]: r for r, j in enumerate(plan.src_of[n])}
        in_pos = {split_name(plan.conns[c].dst)[1]: q for q, c in enumerate(plan.in_conn[n])}
        entries = []
        for name in info.names("output"):
            pair = cp.parse_partial(name)
            if pair and pair[0] in src_pos and pair[1] in in_pos:
                entries.append((src_pos[pair[0]], in_pos[pair[1]], info.variables[name].vr))
                differentiable.add(int(plan.in_conn[n][in_pos[pair[1]]]))
        found[n] = entries
    if not any(found.values()):
        raise MasterError("scheme iterative:jacobian needs FMUs with partial-derivative "
                          "outputs named " + cp.partial_name("<output>", "<input>") +
                          " for their coupled variables; none of "
                          f"{', '.join(order)} has one (use iterative:newton for a "
                          "finite-difference Jacobian)")
    needed = set(int(i) for i in iterated) | {int(plan.conn_src[c]) for c in differentiable}
    out = {}
    for n in order:
        keep = [e for e in found[n] if int(plan.src_of[n][e[0]]) in needed]
        out[n] = (np.array([e[0] for e in keep], dtype=int),
                  np.array([e[1] for e in keep], dtype=int), [e[2] for e in keep])
    return out


class _Diverged(Exception):
    """Raised inside the loop when values blow up; becomes status "unstable"."""


class _Loop:
    """One run: the FMU instances, the interface history and the macro-step loop.

    Per macro step (t → t + H): predict the iterated values x by extrapolation → sweep the
    FMUs (set inputs, doStep, get outputs) → for the iterative scheme compare G(x) with x,
    relax and roll back until converged → record the row → pass it to the callback.
    """

    def __init__(self, master: Master, spec: cp.SchemeSpec, order: list[str], *, tol: float,
                 max_iter: int, extrapolation: int, on_nonconvergence: str,
                 callback: Callback | None, relax: cp.Relaxation | None) -> None:
        self.m, self.plan, self.spec, self.order = master, master.plan, spec, order
        self.tol, self.max_iter, self.p = tol, max_iter, extrapolation
        self.on_nc, self.callback, self.relax = on_nonconvergence, callback, relax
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
        self.groups_it = [master.groups[i] for i in self.it_src]
        self.history: deque[np.ndarray] = deque(maxlen=3)
        self.running_max = np.zeros(len(plan.sources))
        self.slaves: dict[str, Slave] = {}
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []
        self.iters: list[int] = []
        self.res: list[float] = []
        self.conv: list[bool] = []
        self.warnings: list[str] = []
        self.wall = self.init_time = 0.0
        self.jac = (_partials(master, self.order, self.it_src) if spec.relax == "jacobian"
                    else None)

    # -- result ------------------------------------------------------------------------------

    def result(self, status: str, message: str) -> MasterResult:
        n_rec = len(self.m.record)
        return MasterResult(
            names=list(self.m.record), times=np.asarray(self.times, dtype=float),
            values=np.asarray(self.rows, dtype=float).reshape(len(self.rows), n_rec),
            iterations=np.asarray(self.iters, dtype=int),
            residuals=np.asarray(self.res, dtype=float),
            converged=np.asarray(self.conv, dtype=bool), status=status, message=message,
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

    def record_row(self, n: int, t: float, info: StepInfo) -> None:
        row = np.empty(len(self.m.record))
        for name in self.plan.names:
            if self.plan.rec_vrs[name]:
                row[self.plan.rec_cols[name]] = self.slaves[name].get_real_vr(
                    self.plan.rec_vrs[name])
        self.check(t, row, self.m.record, self.m.rec_bound)
        self.times.append(t)
        self.rows.append(row)
        if n > 0:
            self.iters.append(info.iterations)
            self.res.append(info.residual)
            self.conv.append(info.converged)
        if self.callback is not None:
            self.callback(t, row, info)

    def check(self, t: float, values: np.ndarray, names: Sequence[str],
              bound: np.ndarray | float = math.inf) -> None:
        """_Diverged if a value is NaN/inf or exceeds its bound."""
        bad = ~np.isfinite(values) | (np.abs(values) > bound)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            b = float(np.broadcast_to(bound, values.shape)[j])
            why = "not finite" if not np.isfinite(values[j]) else f"|value| > bound {b:g}"
            raise _Diverged(f"diverged at t = {t:.9g} s: {names[j]} = {values[j]:.6g} "
                            f"({why}; {self.spec}, H = {self.m.H:g} s)")

    # -- initialization ----------------------------------------------------------------------

    def initialize(self) -> None:
        m, plan = self.m, self.plan
        self.slaves = m._load()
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
        self.record_row(0, m.t_start, StepInfo(0, m.t_start, 0, 0.0, True))

    def set_inputs_from(self, y: np.ndarray) -> None:
        for n in self.plan.names:
            idx = self.plan.in_conn[n]
            if idx.size:
                self.slaves[n].set_real_vr(self.plan.in_vrs[n], y[self.plan.conn_src[idx]])

    # -- one sweep -----------------------------------------------------------------------------

    def sweep(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Step every FMU from t to t + H with the iterated values x; returns (y, G(x)).

        ``y`` (n_sources,) all coupled outputs at t + H, ``G(x) = y[it_src]``.
        """
        plan, H = self.plan, self.m.H
        y = np.full(len(plan.sources), np.nan)
        for n in self.order:
            idx = plan.in_conn[n]
            if idx.size:
                src = plan.conn_src[idx]
                back = self.backward[idx]
                u = y[src]
                u[back] = x[self.x_pos[src[back]]]
                self.slaves[n].set_real_vr(plan.in_vrs[n], u)
            self.slaves[n].do_step(t, H)
            if plan.src_vrs[n]:
                y[plan.src_of[n]] = self.outputs(n)
        return y, y[self.it_src]

    def scales(self, g: np.ndarray) -> np.ndarray:
        return cp.group_scales(self.groups_it, self.running_max[self.it_src], g,
                               self.m.floors, self.m.default_floor)

    # -- macro steps -----------------------------------------------------------------------

    def step_explicit(self, t: float, x: np.ndarray) -> tuple[int, float, bool, np.ndarray]:
        """One sweep with the predicted values: (iterations, defect, True, outputs)."""
        y, g = self.sweep(t, x)
        self.check(t + self.m.H, y, self.plan.sources)
        res = float(np.max(np.abs(g - x) / self.scales(g))) if g.size else 0.0
        return 1, res, True, y

    def step_iterative(self, t: float, x: np.ndarray) -> tuple[int, float, bool, np.ndarray]:
        """Sweeps with rollback until the relative residual ≤ tol or max_iter sweeps.

        Returns (sweeps, residual, converged, outputs of the accepted = last sweep).
        """
        states = {n: s.get_state() for n, s in self.slaves.items()}
        try:
            if self.spec.relax == "newton":
                return self._newton(t, x, states)
            if self.spec.relax == "jacobian":
                return self._jacobian_newton(t, x, states)
            assert self.relax is not None
            self.relax.start_step()
            s_step = None
            for k in range(1, self.max_iter + 1):
                if k > 1:
                    self.restore(states)
                y, g, s, res = self._sweep_checked(t, x)
                s_step = s if s_step is None else s_step  # one weighting per macro step
                if res <= self.tol or k == self.max_iter:
                    self.relax.observe(x, g, s_step)
                    break
                x = self.relax.update(x, g, s_step)
                self.check(t + self.m.H, x, [self.plan.sources[i] for i in self.it_src])
            self.relax.end_step()
            return k, res, res <= self.tol, y
        finally:
            for n, st in states.items():
                self.slaves[n].free_state(st)

    def _sweep_checked(self, t: float, x: np.ndarray) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, float]:
        """sweep + NaN/inf check; returns (y, G(x), scales, relative residual)."""
        y, g = self.sweep(t, x)
        self.check(t + self.m.H, y, self.plan.sources)
        s = self.scales(g)
        return y, g, s, (float(np.max(np.abs(g - x) / s)) if g.size else 0.0)

    def restore(self, states: Mapping[str, Any]) -> None:
        for n, st in states.items():
            self.slaves[n].set_state(st)

    def _newton(self, t: float, x: np.ndarray, states: Mapping[str, Any]) -> tuple[
            int, float, bool, np.ndarray]:
        """Newton on r(x) = G(x) − x with a forward-difference Jacobian of G.

        Sweeps: 1 at the prediction, n for the Jacobian (step 1e-7 × scale per component),
        then Newton updates with that Jacobian (at least one, even past ``max_iter``, so that
        the accepted sweep is the last one) until converged or ``max_iter`` sweeps.
        """
        y, g, s, res = self._sweep_checked(t, x)
        k = 1
        if res <= self.tol or k >= self.max_iter:
            return k, res, res <= self.tol, y
        n = x.size
        J = np.empty((n, n))
        for j in range(n):
            h = 1e-7 * s[j]
            xp = x.copy()
            xp[j] += h
            self.restore(states)
            _, gp = self.sweep(t, xp)
            J[:, j] = (gp - g) / h
            k += 1
        A = J - np.eye(n)
        while True:
            dx, *_ = np.linalg.lstsq(A, -(g - x), rcond=None)
            x = x + dx
            self.check(t + self.m.H, x, [self.plan.sources[i] for i in self.it_src])
            self.restore(states)
            y, g, _, res = self._sweep_checked(t, x)
            k += 1
            if res <= self.tol or k >= self.max_iter:
                return k, res, res <= self.tol, y

    def interface_jacobian(self) -> np.ndarray:
        """dG/dx of the last sweep from the FMUs' partial-derivative outputs (chain rule
        along the sweep order; undeclared partial derivatives are zero)."""
        plan, jp = self.plan, self.jac
        assert jp is not None
        n_x = self.it_src.size
        dy = np.zeros((len(plan.sources), n_x))
        for n in self.order:
            idx = plan.in_conn[n]
            if not idx.size:
                continue
            src = plan.conn_src[idx]
            du = dy[src]                                   # forward inputs: through y
            back = np.flatnonzero(self.backward[idx])
            du[back] = 0.0
            du[back, self.x_pos[src[back]]] = 1.0          # backward inputs: x itself
            rows, cols, vrs = jp[n]
            if vrs:
                J = np.zeros((plan.src_of[n].size, idx.size))
                J[rows, cols] = self.slaves[n].get_real_vr(vrs)
                dy[plan.src_of[n]] = J @ du
            else:
                dy[plan.src_of[n]] = 0.0
        return dy[self.it_src]

    def _jacobian_newton(self, t: float, x: np.ndarray, states: Mapping[str, Any]) -> tuple[
            int, float, bool, np.ndarray]:
        """Newton on r(x) = G(x) − x with dG/dx from the FMUs' partial-derivative outputs,
        read after the first sweep of the step and again after any sweep that reduced the
        residual by less than 20× (the Jacobian of an FMU is that of its last doStep)."""
        y, g, s, res = self._sweep_checked(t, x)
        k, A, res_prev = 1, None, math.inf
        eye = np.eye(x.size)
        while res > self.tol and k < self.max_iter:
            if A is None or res > 0.05 * res_prev:
                JG = self.interface_jacobian()
                if not np.isfinite(JG).all():
                    raise _Diverged(f"diverged at t = {t + self.m.H:.9g} s: an FMU's "
                                    f"partial-derivative outputs are not finite "
                                    f"({self.spec}, H = {self.m.H:g} s)")
                A = eye - JG
                fixed = ~JG.any(axis=1)     # G_i independent of x: Newton gives x_i = G_i
            res_prev = res
            try:
                dx = np.linalg.solve(A, g - x)
            except np.linalg.LinAlgError:
                dx = np.linalg.lstsq(A, g - x, rcond=None)[0]
            # exactly, not x_i + (G_i − x_i) rounded: an FMU that caches work by its inputs
            # (the track's prediction at the contact positions) then sees the same value
            x = np.where(fixed, g, x + dx)
            self.check(t + self.m.H, x, [self.plan.sources[i] for i in self.it_src])
            self.restore(states)
            y, g, _, res = self._sweep_checked(t, x)
            k += 1
        return k, res, res <= self.tol, y

    def run(self) -> MasterResult:
        m = self.m
        t_init = _time.perf_counter()
        status, message, t = "stable", "", m.t_start
        try:
            self.initialize()
            self.init_time = _time.perf_counter() - t_init
            t_loop = _time.perf_counter()
            for n in range(m.n_steps):
                t = m.t_start + n * m.H
                t1 = m.t_start + (n + 1) * m.H
                x = cp.extrapolate(list(self.history), self.p)[self.it_src]
                step = self.step_iterative if self.spec.iterative else self.step_explicit
                its, res, ok, y = step(t, x)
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
                self.record_row(n + 1, t1, StepInfo(n + 1, t1, its, res, ok))
                self.wall = _time.perf_counter() - t_loop
        except _Diverged as exc:
            status, message = "unstable", str(exc)
        except BaseException as exc:
            self.init_time = self.init_time or _time.perf_counter() - t_init
            status = ("not-converged" if isinstance(exc, NonConvergenceError) else
                      "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed")
            partial = self.result(status, str(exc) or type(exc).__name__)
            exc.result = partial  # type: ignore[attr-defined]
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
