"""Set-up of a coupled system: connections by name, the checks made before any FMU is
instantiated, and the index arrays (:class:`Plan`) the time loop works with."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from ..errors import InputError, RunError
from ..fmi import ModelInfo, did_you_mean


class MasterError(InputError):
    """A co-simulation set-up that cannot run (caught before any FMU is instantiated)."""


class NonConvergenceError(RunError):
    """A macro step of the iterative scheme did not converge (``on_nonconvergence="stop"``).

    ``t`` (s, end of the step), ``residual`` (relative), ``iterations``, ``result`` (partial).
    """

    def __init__(self, message: str, t: float, residual: float, iterations: int) -> None:
        super().__init__(message)
        self.t, self.residual, self.iterations = t, residual, iterations
        self.result: Any = None     # the partial MasterResult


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


def check_parameter(info: ModelInfo, fmu: str, name: str, value: Any) -> None:
    """MasterError unless ``value`` can be set to variable ``name`` of FMU ``fmu``."""
    if name not in info.variables:
        raise MasterError(f"parameter '{fmu}.{name}': FMU '{fmu}' ({info.path.name}) has no "
                          f"such variable{did_you_mean(name, list(info.variables))}")
    v = info.variables[name]
    if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
        raise MasterError(f"parameter '{fmu}.{name}' cannot be set (causality {v.causality})")
    convert = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool, "String": str}
    try:
        if v.type in ("Real", "Integer", "Enumeration") and isinstance(value, str):
            raise ValueError
        convert[v.type](value)
    except (TypeError, ValueError, KeyError) as exc:
        raise MasterError(f"parameter '{fmu}.{name}' is {v.type}; cannot set it to "
                          f"{value!r}") from exc


@dataclass
class Plan:
    """Index arrays of one coupled system (built once per Master)."""

    names: list[str]                    # FMU names
    conns: list[Connection]
    sources: list[str]                  # unique source names fmu.var
    conn_src: np.ndarray                # (m,) source index of each connection
    src_of: dict[str, np.ndarray]       # fmu → source indices it produces
    # value references as tuples: immutable, so the FMU wrapper finds its ctypes array of a
    # block by the tuple's identity (orchestrator.fmi.slave.Slave._refs)
    src_vrs: dict[str, tuple[int, ...]]  # fmu → their value references
    in_conn: dict[str, np.ndarray]      # fmu → connection indices it consumes
    in_vrs: dict[str, tuple[int, ...]]   # fmu → their value references
    rec_vrs: dict[str, tuple[int, ...]]  # fmu → value references of recorded variables
    rec_cols: dict[str, np.ndarray]     # fmu → their columns in the recorded row


def make_plan(infos: Mapping[str, ModelInfo], conns: Sequence[Connection],
          record: Sequence[str]) -> Plan:
    def var(name: str, role: str, want: tuple[str, ...]) -> int:
        fmu, v = split_name(name)
        if fmu not in infos:
            raise MasterError(f"{role} '{name}': no FMU called '{fmu}' (FMUs: "
                              f"{', '.join(infos)})")
        info = infos[fmu]
        if v not in info.variables:
            raise MasterError(f"{role} '{name}': FMU '{fmu}' ({info.path.name}) has no "
                              f"variable '{v}'{did_you_mean(v, list(info.variables))}")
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
    return Plan(names=names, conns=list(conns), sources=sources,
                 conn_src=np.asarray(conn_src, dtype=int), src_of=as_arr,
                 src_vrs={k: tuple(v) for k, v in src_vrs.items()},
                 in_conn={k: np.asarray(v, dtype=int) for k, v in in_conn.items()},
                 in_vrs={k: tuple(v) for k, v in in_vrs.items()},
                 rec_vrs={k: tuple(v) for k, v in rec_vrs.items()},
                 rec_cols={k: np.asarray(v, dtype=int) for k, v in rec_cols.items()})
