"""Declarations of an FMU's variables and the fast paths from value references to arrays.

A slave declares its interface as :class:`Port` objects (one FMI variable per wheelset and
side, held as an array of shape (n_wheelsets, 2) or (n_wheelsets,)) and its parameters as
:class:`Param` objects. :class:`FastAccess` maps the value references of port inputs,
port outputs, monitors and partial derivatives to positions in flat value arrays and caches,
per list of value references a master passes, the plan that turns one fmi2GetReal /
fmi2SetReal of a block into one numpy gather or scatter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SIDES = ("left", "right")

#: value sources of fast reads: port outputs, monitors, partial derivatives
PORTS, MONITORS, PARTIALS = 0, 1, 2


#: a read or write plan: segments (source or port, where in the list, positions)
Plan = list[tuple[int, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Port:
    """An interface quantity: one FMI variable per wheelset and side (``per_side``) or per
    wheelset, held as an array of shape (n_wheelsets, 2) or (n_wheelsets,) under ``key``."""

    key: str
    suffix: str
    unit: str
    description: str
    per_side: bool = True

    def names(self, n_wheelsets: int) -> list[tuple[str, tuple[int, ...]]]:
        """(FMI name, array index) of every variable of the port, front wheelset first."""
        out: list[tuple[str, tuple[int, ...]]] = []
        for i in range(n_wheelsets):
            if self.per_side:
                for s, side in enumerate(SIDES):
                    out.append((f"wheelset[{i + 1}].{side}.{self.suffix}", (i, s)))
            else:
                out.append((f"wheelset[{i + 1}].{self.suffix}", (i,)))
        return out

    def shape(self, n_wheelsets: int) -> tuple[int, ...]:
        return (n_wheelsets, 2) if self.per_side else (n_wheelsets,)


@dataclass(frozen=True)
class Block:
    """A flat array of individually named variables (the affine coupling interface), held
    under ``key``: ``entries`` of (FMI name, FMI unit or None, SI exponents of the unit or
    None, description)."""

    key: str
    entries: tuple[tuple[str, str | None, dict[str, str] | None, str], ...]
    unit: str = ""
    description: str = ""

    def names(self, n_wheelsets: int) -> list[tuple[str, tuple[int, ...]]]:
        return [(e[0], (i,)) for i, e in enumerate(self.entries)]

    def shape(self, n_wheelsets: int) -> tuple[int, ...]:
        return (len(self.entries),)


def entry_unit(port: Port | Block, idx: tuple[int, ...]) -> tuple[str | None,
                                                                  dict[str, str] | None]:
    """(unit, SI exponents or None) of one variable of a port or block."""
    if isinstance(port, Block):
        e = port.entries[idx[0]]
        return e[1], e[2]
    return port.unit, None


def entry_description(port: Port | Block, idx: tuple[int, ...]) -> str:
    return port.entries[idx[0]][3] if isinstance(port, Block) else port.description


@dataclass(frozen=True)
class Param:
    """A parameter: ``kind`` ∈ Real, Integer, Boolean, String, overriding scenario key
    ``section.key`` when set (``section=None``: the ``scenario`` text itself)."""

    name: str
    kind: str
    section: str | None
    key: str | None
    unit: str = ""
    description: str = ""
    #: start value of a parameter of the FMU itself (``section = "fmu"``: no scenario key)
    default: str | float | int | bool | None = None

    @property
    def where(self) -> str:
        return f"{self.section}.{self.key}"

    @property
    def fmu_only(self) -> bool:
        """A setting of the FMU, not a scenario key (the model does not depend on it)."""
        return self.section == "fmu"


SCENARIO = Param("scenario", "String", None, None, "",
                 "the whole scenario as TOML text (default: the scenario the FMU was built for)")
SPEED = Param("speed", "Real", "simulation", "speed", "m/s", "train speed (simulation.speed)")
N_CARS = Param("n_cars", "Integer", "train", "n_cars", "",
               "number of cars (train.n_cars); must equal the number the FMU was built for")
COUPLING = Param("coupling", "String", "fmu", "coupling", "",
                 "coupling interface: 'affine' (the track's affine model for the coming step: "
                 "exact at H = dt without iteration, any master) or 'rail' (end-of-step rail "
                 "state: for masters that iterate each step)", default="affine")
DT = Param("dt", "Real", "simulation", "dt", "s",
           "internal time step (simulation.dt); communication steps must be multiples of it")


@dataclass
class FastAccess:
    """Value reference → array position of the interface variables, and cached block plans.

    ``inputs[vr] = (port index, flat index)`` into the arrays of the slave's INPUTS;
    ``outputs[vr] = (source, position)`` with source :data:`PORTS` (position in the flat
    concatenation of the OUTPUTS arrays), :data:`MONITORS` (monitor index) or
    :data:`PARTIALS` (index into the flat partial-derivative values).
    """

    inputs: dict[int, tuple[int, int]] = field(default_factory=dict)
    outputs: dict[int, tuple[int, int]] = field(default_factory=dict)
    _reads: dict[tuple[int, ...] | bytes, Plan | None] = field(default_factory=dict)
    _writes: dict[tuple[int, ...] | bytes, Plan | None] = field(default_factory=dict)

    def read_plan(self, vrs: list[int]) -> Plan | None:
        """Segments ``(source, where, positions)`` of a list of output references that all
        have a fast path (value k of the list is ``values(source)[positions[j]]`` for
        ``where[j] = k``), else None; cached per list (at most 64 lists)."""
        key = tuple(vrs)
        if key in self._reads:
            return self._reads[key]
        plan = None
        if all(vr in self.outputs for vr in key):
            hits = [self.outputs[vr] for vr in key]
            src = np.array([h[0] for h in hits], dtype=np.int64)
            pos = np.array([h[1] for h in hits], dtype=np.int64)
            plan = [(int(kind), np.flatnonzero(src == kind), pos[src == kind])
                    for kind in np.unique(src)]
        if len(self._reads) >= 64:
            self._reads.clear()
        self._reads[key] = plan
        return plan

    def read_plan_raw(self, raw: bytes) -> Plan | None:
        """:meth:`read_plan` of the value references in ``raw`` (uint32, native order, as
        the loader's buffer path passes them), cached under those bytes."""
        if raw not in self._reads:
            plan = self.read_plan(np.frombuffer(raw, dtype=np.uint32).tolist())
            self._reads[raw] = plan
        return self._reads[raw]

    def write_plan_raw(self, raw: bytes) -> Plan | None:
        """:meth:`write_plan` of the value references in ``raw`` (see read_plan_raw)."""
        if raw not in self._writes:
            plan = self.write_plan(np.frombuffer(raw, dtype=np.uint32).tolist())
            self._writes[raw] = plan
        return self._writes[raw]

    def write_plan(self, vrs: list[int]) -> Plan | None:
        """Segments ``(port index, where, flat indices)`` of a list of distinct input
        references (value ``where[j]`` of the list goes to flat index j of the port), else
        None; cached per list (at most 64 lists)."""
        key = tuple(vrs)
        if key not in self._writes:
            ok = key and len(set(key)) == len(key) and all(vr in self.inputs for vr in key)
            plan = None
            if ok:
                a = np.array([self.inputs[vr] for vr in key], dtype=np.int64).reshape(-1, 2)
                plan = [(int(q), np.flatnonzero(a[:, 0] == q), a[a[:, 0] == q, 1])
                        for q in np.unique(a[:, 0])]
            if len(self._writes) >= 64:
                self._writes.clear()
            self._writes[key] = plan
        return self._writes[key]
