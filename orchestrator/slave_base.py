"""FMI machinery shared by the FMU slaves (fmu_vehicle/slave.py, fmu_track_bridge/slave.py).

This module runs **inside the FMUs**. :mod:`orchestrator.fmus` bundles it, together with the
scenario validator (``scenario.py``, ``keys_*.py``, ``trains.py``) and a ``build.json`` that
records what the FMU was built for, as the subpackage ``_fmu`` of the FMU's own copy of its
model package (see :mod:`orchestrator.fmus` for the layout and the package names). The host
never imports the slaves; it may import this module for :func:`encode_state` /
:func:`decode_state`.

What a slave gets from :class:`CoSimSlave` (the slave file itself only says which model
methods to call):

* **Variables.** Interface ports per wheelset ``i`` (1-based, front first) and side
  ``s`` ∈ {left, right}: ``wheelset[i].<s>.<suffix>`` (or ``wheelset[i].<suffix>`` for
  per-wheelset ports), monitor outputs (model channel names mapped by :func:`fmi_name`),
  parameters (``scenario`` String plus scalars mapped to scenario keys). Units are written to
  ``UnitDefinitions``; outputs are ``initial="calculated"`` and listed in
  ``ModelStructure/InitialUnknowns`` (they depend on the inputs during initialization).
* **Partial derivatives.** A slave may declare the partial derivatives of its interface
  outputs with respect to its interface inputs as outputs ``'d(<output>)/d(<input>)'``
  (``PARTIALS``; convention in :mod:`orchestrator.partials`), for the master's
  ``iterative:jacobian`` scheme: the values of the last doStep, computed when first read
  (one flat array; a getReal of a block of them costs one numpy gather), NaN before the
  first step and after fmi2SetFMUstate. For H = k·dt with k > 1 they are those of the last
  internal step with respect to its (end-of-step) inputs, an approximation of the macro
  step's Jacobian that a Newton iteration tolerates (it converges to the same answer).
* **Parameters.** ``scenario`` is the whole TOML scenario (default: the one the FMU was built
  for). A scalar parameter overrides its scenario key **only when it has been set** through
  FMI to a value other than its start value (the value of the built scenario): tools that
  write every start value (SSP parameter sets, GUIs) thus do not pin the keys of a changed
  ``scenario``. Reading a parameter returns the value in effect. Parameters can be set until
  ``exitInitializationMode``; the model is (re)built lazily from them. A scenario whose train
  has a different number of wheelsets, or whose model has other monitor channels, than the
  FMU was built for is refused (FMI 2.0 variables are fixed at build).
* **Initialization.** In Instantiated and Initialization Mode every output getter first
  recomputes, if an input or parameter changed, the static state under the current inputs
  (``static`` of the slave), so a master can iterate the two FMUs to the coupled static
  equilibrium. ``exitInitializationMode`` does the same once more and keeps that state as
  the state at t = 0.
* **Time.** Time runs on the grid ``t_n = n·dt`` from 0 (``startTime`` must be 0: the train's
  position at t = 0 is set by the scenario). The inputs set before ``doStep(t, H)`` are the
  values at ``t + H`` (DESIGN.md §3). ``H`` must be ``k·dt`` (relative tolerance 1e-6); for
  k > 1 the inputs are interpolated linearly in time between the values of the previous
  communication point and the new ones, ``u_j = (1 − j/k)·u(t) + (j/k)·u(t+H)``, so the last
  substep uses exactly the new values. ``t`` must be the FMU's current time.
* **Errors.** pythonfmu 0.7.0 turns every Python exception into ``fmi2Fatal`` *and* drops a
  reference to the slave object, so the next call into that instance crashes the importing
  process (measured: segmentation fault). No exception therefore leaves this class. The
  FMI 2.0 status a pythonfmu slave can return besides OK is ``fmi2Discard`` (``do_step``
  returning False); there is no way to return ``fmi2Error`` from Python. So: a refused or
  failed ``doStep`` (bad step size, wrong time, non-finite input, Newton failure,
  divergence, bad parameters) returns **fmi2Discard** with the reason logged with status
  ``fmi2Error`` (category ``logStatusError``; pythonfmu forwards log messages only when the
  importer enabled debug logging — ``loggingOn`` of fmi2Instantiate or fmi2SetDebugLogging —
  so every error is also printed to stderr unless ``TTBI_FMU_STDERR=0``); the FMU stays at
  its last communication point with its state unchanged and can go on (new inputs,
  ``fmi2SetFMUstate``, other parameters before initialization). Parameter and scenario
  errors are logged when they are found (by an output getter in Initialization Mode, at the
  latest at ``exitInitializationMode``);
  when ``exitInitializationMode`` cannot build the model every later ``doStep`` refuses
  with that reason and the outputs are NaN (instantiate again with other parameters).
  fmpy's ``simulate_fmu`` then stops at t = 0 without raising (after fmi2Discard it asks
  fmi2GetBooleanStatus(fmi2Terminated), which pythonfmu does not implement): read the log.
* **Exit safety.** In a Python host each FMU library's ``finalizePythonInterpreter`` is
  called from an atexit hook (:func:`register_exit_safety`, DESIGN.md §5), so fmpy,
  libcosimpy and ecospy processes exit cleanly without any help from the importer.
* **State** (``canGetAndSetFMUstate``, ``canSerializeFMUstate``): a dict with the model's
  complete ``get_state()`` (numpy arrays copied), the inputs at the last communication point
  and the current ones, the outputs and monitors, the step count, the parameters in effect
  and the build key. ``fmi2SetFMUstate`` restores it bit for bit; an instance whose
  parameters differ rebuilds its model from the state's parameters first. Serialized form:
  :func:`encode_state` (JSON tree plus the raw array buffers with their dtypes; exact, no
  pickle). A state of another build (other sources or scenario) is refused.
"""

from __future__ import annotations

import atexit
import ctypes
import json
import math
import os
import re
import struct
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from . import scenario as scn
from .partials import partial_name
from .trains import axle_arrays

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The validator names its key modules absolutely ("orchestrator.keys_core"); inside an FMU
# they live next to this module, in the FMU's private package.
scn.KEY_MODULES = tuple(f"{__package__}.{m.rsplit('.', 1)[1]}" for m in scn.KEY_MODULES)

SIDES = ("left", "right")
#: relative tolerance on a communication step being a multiple of dt, and on doStep's time
STEP_TOLERANCE = 1.0e-6
BUILD_INFO = "build.json"

# ---------------------------------------------------------------------------- units / names
#: FMI unit name → SI base-unit exponents (UnitDefinitions/Unit/BaseUnit)
BASE_UNITS: dict[str, dict[str, str]] = {
    "m": {"m": "1"},
    "m/s": {"m": "1", "s": "-1"},
    "m/s2": {"m": "1", "s": "-2"},
    "s": {"s": "1"},
    "rad": {"rad": "1"},
    "rad/s": {"rad": "1", "s": "-1"},
    "rad/s2": {"rad": "1", "s": "-2"},
    "N": {"kg": "1", "m": "1", "s": "-2"},
    "N/m": {"kg": "1", "s": "-2"},
    "Pa": {"kg": "1", "m": "-1", "s": "-2"},
}


def fmi_unit(unit: str | None) -> str | None:
    """FMI unit name for a model unit string (``m/s^2`` → ``m/s2``); None when
    dimensionless (``-``, ``1``, empty)."""
    if unit is None:
        return None
    u = unit.strip().replace("^", "").replace("²", "2").replace("·", ".")
    return None if u in ("", "-", "1") else u


_NUMBERED = re.compile(r"([A-Za-z_][A-Za-z_]*?)(\d+)")
_IDENT = re.compile(r"[A-Za-z_]\w*")
_XNUM = re.compile(r"[A-Za-z_]\w*=[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def fmi_name(channel: str) -> str:
    """Structured FMI name of a model channel name.

    ``wheelset3.left.Fz`` → ``wheelset[3].left.Fz``, ``car1.bogie2.az`` →
    ``car[1].bogie[2].az``, ``rail.left.x=150.0.uz`` → ``rail.left.'x=150.0'.uz`` (a quoted
    name component, legal in the structured convention of FMI 2.0 §2.2.9).
    """
    parts: list[str] = []
    rest = channel
    while rest:
        m = _XNUM.match(rest)
        if m and (m.end() == len(rest) or rest[m.end()] == "."):
            tok = m.group(0)
        else:
            tok = rest.split(".", 1)[0]
        rest = rest[len(tok) + 1:] if len(tok) < len(rest) else ""
        n = _NUMBERED.fullmatch(tok)
        if n:
            parts.append(f"{n.group(1)}[{int(n.group(2))}]")
        elif _IDENT.fullmatch(tok):
            parts.append(tok)
        else:
            parts.append("'" + tok.replace("\\", "\\\\").replace("'", "\\'") + "'")
    return ".".join(parts)


# ---------------------------------------------------------------------------- state codec
_MAGIC = b"TTBI-FMU-STATE-1\n"


def encode_state(tree: Any) -> bytes:
    """Serialize a state tree exactly: dicts, lists, tuples, None, bool, int, float, str,
    numpy scalars and numeric/bool numpy arrays.

    Layout: magic, u64 length of a JSON header, the header (the tree with arrays replaced by
    ``{"__array__": k}``, tuples by ``{"__tuple__": [...]}``, dicts with non-string keys by
    ``{"__items__": [[k, v], ...]}``, plus dtype and shape of each array), then the raw
    C-order bytes of each array. Floats go through ``repr`` (round-trips exactly, NaN and
    infinities included).
    """
    arrays: list[np.ndarray] = []

    def enc(o: Any) -> Any:
        if o is None or isinstance(o, (bool, str)):
            return o
        if isinstance(o, (int, float)):
            return o
        if isinstance(o, np.generic):
            return enc(o.item())
        if isinstance(o, np.ndarray):
            if o.dtype.hasobject or o.dtype.kind not in "biufc":
                raise TypeError(f"cannot serialize an array of dtype {o.dtype}")
            arrays.append(np.ascontiguousarray(o))
            return {"__array__": len(arrays) - 1}
        if isinstance(o, tuple):
            return {"__tuple__": [enc(x) for x in o]}
        if isinstance(o, list):
            return [enc(x) for x in o]
        if isinstance(o, Mapping):
            if all(isinstance(k, str) and not k.startswith("__") for k in o):
                return {k: enc(v) for k, v in o.items()}
            return {"__items__": [[enc(k), enc(v)] for k, v in o.items()]}
        raise TypeError(f"cannot serialize a {type(o).__name__} in an FMU state")

    body = enc(tree)
    head = json.dumps({"body": body, "arrays": [[a.dtype.str, list(a.shape)] for a in arrays]},
                      separators=(",", ":")).encode()
    return b"".join([_MAGIC, struct.pack("<Q", len(head)), head]
                    + [a.tobytes() for a in arrays])


def decode_state(data: bytes) -> Any:
    """Inverse of :func:`encode_state` (arrays come back writable, same dtype and shape)."""
    data = bytes(data)
    if not data.startswith(_MAGIC):
        raise ValueError("not a serialized ttbi-cosim FMU state")
    p = len(_MAGIC)
    (n,) = struct.unpack_from("<Q", data, p)
    p += 8
    meta = json.loads(data[p:p + n].decode())
    p += n
    arrays = []
    for dtype, shape in meta["arrays"]:
        dt = np.dtype(dtype)
        count = int(np.prod(shape, dtype=np.int64))
        arrays.append(np.frombuffer(data, dt, count, p).reshape(shape).copy())
        p += count * dt.itemsize
    if p != len(data):
        raise ValueError("serialized FMU state has a wrong length")

    def dec(o: Any) -> Any:
        if isinstance(o, list):
            return [dec(x) for x in o]
        if isinstance(o, dict):
            if "__array__" in o:
                return arrays[o["__array__"]]
            if "__tuple__" in o:
                return tuple(dec(x) for x in o["__tuple__"])
            if "__items__" in o:
                return {dec(k): dec(v) for k, v in o["__items__"]}
            return {k: dec(v) for k, v in o.items()}
        return o

    return dec(meta["body"])


def copy_tree(o: Any) -> Any:
    """Deep copy of a state tree (arrays copied, immutable leaves shared). Read-only arrays
    are immutable leaves too: a model marks the arrays of its state read-only when it never
    modifies them in place (the track–bridge stepper's DOF vectors), so a state costs no
    copy of them and a restored state is the same objects (its caches stay valid)."""
    if isinstance(o, np.ndarray):
        return o if not o.flags.writeable else o.copy()
    if isinstance(o, dict):
        return {k: copy_tree(v) for k, v in o.items()}
    if isinstance(o, list):
        return [copy_tree(x) for x in o]
    if isinstance(o, tuple):
        return tuple(copy_tree(x) for x in o)
    return o


# ---------------------------------------------------------------------------- declarations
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
        out = []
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
class Param:
    """A parameter: ``kind`` ∈ Real, Integer, Boolean, String, overriding scenario key
    ``section.key`` when set (``section=None``: the ``scenario`` text itself)."""

    name: str
    kind: str
    section: str | None
    key: str | None
    unit: str = ""
    description: str = ""

    @property
    def where(self) -> str:
        return f"{self.section}.{self.key}"


SCENARIO = Param("scenario", "String", None, None, "",
                 "the whole scenario as TOML text (default: the scenario the FMU was built for)")
SPEED = Param("speed", "Real", "simulation", "speed", "m/s", "train speed (simulation.speed)")
N_CARS = Param("n_cars", "Integer", "train", "n_cars", "",
               "number of cars (train.n_cars); must equal the number the FMU was built for")
DT = Param("dt", "Real", "simulation", "dt", "s",
           "internal time step (simulation.dt); communication steps must be multiples of it")


class FmuError(Exception):
    """A problem reported through the FMI logger (message shown as it is)."""


def contact_count(sections: Mapping[str, Mapping[str, Any]]) -> int:
    """Number of wheelsets (contact pairs) of a validated scenario's train: 4 per car for
    ``multibody``, 1 for ``sprung_mass``/``moving_mass``, one per axle for ``moving_force``."""
    tr = sections["train"]
    if tr["model"] == "multibody":
        return 4 * int(tr["n_cars"])
    if tr["model"] in ("sprung_mass", "moving_mass"):
        return 1
    return int(axle_arrays(tr)[0].size)


def read_build_info(folder: str | Path | None = None) -> dict[str, Any]:
    """The ``build.json`` written by :mod:`orchestrator.fmus` next to this module."""
    path = Path(folder or Path(__file__).parent) / BUILD_INFO
    return json.loads(path.read_text(encoding="utf-8"))


_FINALIZERS: dict[str, ctypes.CDLL] = {}


def _python_host() -> bool:
    """Whether this process is a Python interpreter (fmpy, libcosimpy, ecospy, ...) rather
    than a C host in which pythonfmu created the interpreter itself (Linux: /proc/self/exe)."""
    try:
        return os.path.basename(os.readlink("/proc/self/exe")).startswith("python")
    except OSError:
        return False


def register_exit_safety(resources: str | None, model_identifier: str) -> None:
    """In a Python host, call this FMU library's ``finalizePythonInterpreter`` from an
    :mod:`atexit` hook (once per loaded library).

    pythonfmu 0.7.0 otherwise tears its interpreter state down from the library destructor
    after Python has finalized, which corrupts the heap now and then (DESIGN.md §5; measured
    with ecospy: "corrupted double-linked list", rc -6, in 7 of 48 exits under load, 0 of 48
    with this hook). The extra ``dlopen`` handle also keeps the library mapped until then.
    In a C host the interpreter belongs to pythonfmu and this does nothing.
    """
    if not resources or not _python_host():
        return
    lib = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    key = str(lib)
    if key in _FINALIZERS or not lib.is_file():
        return
    try:
        handle = ctypes.CDLL(key)
        fin = handle.finalizePythonInterpreter
    except (OSError, AttributeError):
        return
    fin.restype = None
    fin.argtypes = []
    if not _FINALIZERS:
        atexit.register(_finalize_libraries)
    _FINALIZERS[key] = handle


def _finalize_libraries() -> None:
    for handle in _FINALIZERS.values():
        handle.finalizePythonInterpreter()
    _FINALIZERS.clear()


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else repr(v)


# ---------------------------------------------------------------------------- the slave
class CoSimSlave(Fmi2Slave):
    """Base of the project's FMU slaves (see the module docstring for the FMI behaviour).

    A subclass declares ``INPUTS``, ``OUTPUTS`` (tuples of :class:`Port`) and ``PARAMETERS``
    (tuple of :class:`Param`, ``SCENARIO`` first) and implements the model calls:

    * ``make_model(sections)`` → the model for validated scenario sections;
    * ``static(inputs)`` → outputs ``{port key: array}`` of the static state under the
      inputs ``{port key: array}`` (time 0);
    * ``step(dt, inputs)`` → outputs after one committed model step of ``dt`` with the
      end-of-step inputs;
    * ``model_monitors()`` → ``{channel: value}`` at the committed state;
    * ``model_state()`` / ``set_model_state(s)`` → the model's complete state;
    * ``channel_info(name)`` → (unit, description) of a monitor channel.
    """

    INPUTS: tuple[Port, ...] = ()
    OUTPUTS: tuple[Port, ...] = ()
    PARAMETERS: tuple[Param, ...] = (SCENARIO,)
    KIND = ""
    #: partial derivatives declared as outputs (:mod:`orchestrator.partials`): keys of
    #: per-side OUTPUTS × keys of per-side INPUTS, for the wheelset pairs of
    #: :meth:`partial_pairs`; their values come from :meth:`model_partials`
    PARTIALS: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())

    # -- construction ------------------------------------------------------------------
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        register_exit_safety(self.resources, type(self).__name__)
        self.info = read_build_info(self._support_folder())
        self.n_wheelsets = int(self.info["n_wheelsets"])
        self.author = "ttbi-cosim"
        self.license = "MIT"
        self.version = str(self.info.get("version", ""))
        self.description = self.info.get("description")
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=float(self.info["stop_time"]),
            step_size=float(self.info["dt"]))
        self._units: dict[str, str | None] = {}
        self._built_text: str = self.info["scenario"]
        self._built_sections = scn.loads(self._built_text)
        self._scenario_text = self._built_text
        self._overrides: dict[str, Any] = {}
        self._sections_cache: tuple[tuple, dict] | None = None
        nw = self.n_wheelsets
        start = self.info.get("input_start", {})
        self._inputs = {p.key: np.array(start.get(p.key, 0.0), float) * np.ones(p.shape(nw))
                        for p in self.INPUTS}
        self._prev = {k: v.copy() for k, v in self._inputs.items()}
        self._outputs = {p.key: np.full(p.shape(nw), np.nan) for p in self.OUTPUTS}
        self._monitor_names = [m if isinstance(m, str) else m[0] for m in self.info["monitors"]]
        self._monitors: dict[str, float] | None = {}    # None: not computed since doStep
        self.model: Any = None
        self._model_params: tuple | None = None
        self._mode = "instantiated"
        self._dirty = True
        self._restored = False
        self._error: str | None = None      # persistent: doStep refuses while set
        self._last_report: str | None = None
        self._n = 0
        self._dt = float(self.info["dt"])
        self._register()

    def _support_folder(self) -> Path | None:
        """This instance's copy of the ``_fmu`` folder, under its own resources folder: the
        module may have been imported from another extraction of the FMU, since removed."""
        if self.resources and __package__:
            folder = Path(self.resources).joinpath(*__package__.split("."))
            if (folder / BUILD_INFO).is_file():
                return folder
        return None

    def _add(self, var: Any, unit: str | None = None) -> None:
        self.register_variable(var, nested=False)
        self._units[var.name] = fmi_unit(unit)

    def _register(self) -> None:
        kinds = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
        for p in self.PARAMETERS:
            self._add(kinds[p.kind](p.name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description=p.description,
                                    getter=self._param_getter(p), setter=self._param_setter(p)),
                      p.unit if p.kind == "Real" else None)
        nw = self.n_wheelsets
        self._fast_in: dict[int, tuple[int, int]] = {}   # vr → (INPUTS index, flat index)
        self._write_plans: dict[tuple[int, ...], np.ndarray | None] = {}  # (n, 2) per list
        for q, port in enumerate(self.INPUTS):
            arr = self._inputs[port.key]
            for name, idx in port.names(nw):
                self._fast_in[len(self.vars)] = (q, int(np.ravel_multi_index(idx, arr.shape)))
                self._add(Real(name, causality=Fmi2Causality.input,
                               variability=Fmi2Variability.continuous,
                               description=port.description,
                               getter=(lambda a=arr, j=idx: a[j]),
                               setter=self._input_setter(port.key, idx)), port.unit)
        # fast reads (get_real): vr → (source, position) for port outputs (source 0, in
        # the flat concatenation of the OUTPUTS arrays) and monitors (source 1)
        self._fast: dict[int, tuple[int, int]] = {}
        self._plans: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray] | None] = {}
        offset = 0
        for port in self.OUTPUTS:
            shape = port.shape(nw)
            for name, idx in port.names(nw):
                self._fast[len(self.vars)] = (0, offset + int(np.ravel_multi_index(idx, shape)))
                self._add(Real(name, causality=Fmi2Causality.output,
                               variability=Fmi2Variability.continuous,
                               initial=Fmi2Initial.calculated, description=port.description,
                               getter=(lambda k=port.key, j=idx: self._outputs[k][j])),
                          port.unit)
            offset += int(np.prod(shape))
        taken = set(self.vars_by_name())
        self._monitor_channels: list[str] = []
        for ch in self.info["monitors"]:
            channel, unit, desc = (ch, *self.channel_info(ch)) if isinstance(ch, str) else ch
            name = fmi_name(channel)
            if name in taken:       # e.g. wheel forces: the interface output is the monitor
                continue
            taken.add(name)
            self._fast[len(self.vars)] = (1, len(self._monitor_channels))
            self._monitor_channels.append(channel)
            self._add(Real(name, causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous,
                           initial=Fmi2Initial.calculated, description=desc,
                           getter=(lambda c=channel: self._monitor_dict().get(c, math.nan))), unit)
        self._register_partials()
        self._output_vrs = frozenset(vr for vr, v in self.vars.items()
                                     if v.causality == Fmi2Causality.output)

    def _register_partials(self) -> None:
        """The outputs ``'d(out)/d(in)'`` of PARTIALS, read through one flat value array."""
        outs, ins = self.partial_keys()
        self._partial_step = False        # a doStep made, and no state set since
        self._partial_fresh = False       # _partial_vals holds that step's values
        self._vr_partial = np.full(0, -1, dtype=np.int64)
        if not (outs and ins):
            self._partial_vals = np.zeros(0)
            return
        nw = self.n_wheelsets
        port_out = {p.key: p for p in self.OUTPUTS}
        port_in = {p.key: p for p in self.INPUTS}
        pairs = self.partial_pairs()
        index = []
        for a, ko in enumerate(outs):
            for name_o, (i, s) in port_out[ko].names(nw):
                for b, ki in enumerate(ins):
                    for name_i, (j, s2) in port_in[ki].names(nw):
                        if not pairs[i, j]:
                            continue
                        k = len(index)
                        index.append((i, s, a, j, s2, b))
                        self._add(Real(partial_name(name_o, name_i),
                                       causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.continuous,
                                       initial=Fmi2Initial.calculated,
                                       description="partial derivative, last doStep",
                                       getter=(lambda k=k: self._partial_values()[k])))
        first = len(self.vars) - len(index)
        shape = (nw, 2, len(outs), nw, 2, len(ins))
        self._partial_shape = shape
        self._partial_index = np.ravel_multi_index(
            tuple(np.array(c, dtype=np.int64) for c in zip(*index)), shape)
        self._partial_vals = np.full(len(index), math.nan)
        self._vr_partial = np.full(len(self.vars), -1, dtype=np.int64)
        self._vr_partial[first:] = np.arange(len(index))

    def partial_keys(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(output port keys, input port keys) of the declared partials (default PARTIALS;
        a slave may narrow them to what its built model depends on)."""
        return self.PARTIALS

    def partial_pairs(self) -> np.ndarray:
        """(n_wheelsets, n_wheelsets) bool: the (output, input) wheelset pairs whose partial
        derivatives are declared (default all)."""
        return np.ones((self.n_wheelsets, self.n_wheelsets), dtype=bool)

    def model_partials(self) -> np.ndarray:
        """Partial derivatives of the last doStep, (nw, 2, n_out, nw, 2, n_in) in the order
        of :meth:`partial_keys`."""
        raise NotImplementedError

    def _partial_values(self) -> np.ndarray:
        """The PARTIALS values of the last doStep (NaN before any step, after a state was
        set, or if the model cannot give them: the reason is logged)."""
        if not self._partial_fresh:
            self._partial_vals.fill(math.nan)
            if self._partial_step:
                try:
                    J = np.asarray(self.model_partials(), dtype=float)
                    if J.shape != self._partial_shape:
                        raise FmuError(f"the model gives partial derivatives of shape "
                                       f"{J.shape}, not {self._partial_shape}")
                    self._partial_vals[:] = J.reshape(-1)[self._partial_index] \
                        if J.flags.c_contiguous else J.ravel()[self._partial_index]
                except Exception as exc:  # noqa: BLE001
                    self._report(self._message("partial derivatives", exc), once=True)
            self._partial_fresh = True
        return self._partial_vals

    def vars_by_name(self) -> dict[str, Any]:
        """Registered variables by FMI name."""
        return {v.name: v for v in self.vars.values()}

    # -- closures ------------------------------------------------------------------------
    def _input_setter(self, key: str, idx: tuple[int, ...]) -> Callable[[float], None]:
        arr = self._inputs[key]

        def setter(value: float) -> None:
            arr[idx] = value
            self._dirty = True
        return setter

    @staticmethod
    def _value_in(sections: Mapping[str, Mapping[str, Any]], p: Param) -> Any:
        """A scalar parameter's value in validated sections: its key, 1 for ``n_cars`` of a
        train without cars, the key's declared default where the key does not apply (e.g.
        slab keys without a slab track), or a neutral value."""
        value = sections.get(p.section, {}).get(p.key)
        if value is None and p is N_CARS:
            return 1
        if value is None:
            k = scn.registry().key(p.section, p.key)
            value = None if k is None else k.default
        if value is None:
            return {"Real": math.nan, "Integer": 0, "Boolean": False, "String": ""}[p.kind]
        return value

    def _param_getter(self, p: Param) -> Callable[[], Any]:
        def getter() -> Any:
            if p.name in self._overrides:
                return self._overrides[p.name]
            if p is SCENARIO or p.section is None:
                return self._scenario_text
            return self._value_in(self._sections_or_built(), p)
        return getter

    def _built_value(self, p: Param) -> Any:
        """The value of a scalar parameter in the scenario the FMU was built for (its start
        value in modelDescription.xml)."""
        return self._value_in(self._built_sections, p)

    def _is_default(self, p: Param, value: Any) -> bool:
        """Whether ``value`` is the start value (within the 16 digits it is written with)."""
        built = self._built_value(p)
        if p.kind == "Real" and isinstance(built, (int, float)):
            return math.isclose(float(value), float(built), rel_tol=1e-14, abs_tol=0.0)
        return value == built

    def _param_setter(self, p: Param) -> Callable[[Any], None]:
        def setter(value: Any) -> None:
            if self._mode == "step":
                self._report(f"parameter {p.name} is fixed: it can only be set before "
                             "exitInitializationMode; the new value is ignored")
                return
            if p.name == "scenario":
                self._scenario_text = str(value)
            elif self._is_default(p, value):
                self._overrides.pop(p.name, None)
            else:
                self._overrides[p.name] = value
            self._sections_cache = None
            self._dirty = True
            self._restored = False
        return setter

    # -- logging ---------------------------------------------------------------------------
    def _report(self, message: str, once: bool = False) -> None:
        """Log a problem with status fmi2Error (category logStatusError); with ``once`` not
        when it repeats the last message (lazy initialization retries on every get)."""
        if once and message == self._last_report:
            return
        self._last_report = message
        self.log(message, Fmi2Status.error)
        if os.environ.get("TTBI_FMU_STDERR", "1") != "0":
            print(f"[{self.KIND} FMU {self.instance_name}] error: {message}", file=sys.stderr)

    def _fail(self, message: str) -> None:
        """Enter the error state (every doStep refuses with this message) and log it."""
        self._report(message, once=True)
        self._error = message

    # -- scenario and model ----------------------------------------------------------------
    def _sections(self) -> dict[str, dict[str, Any]]:
        """Validated sections from the current scenario text and the parameters set."""
        key = (self._scenario_text, tuple(sorted(self._overrides.items())))
        if self._sections_cache is not None and self._sections_cache[0] == key:
            return self._sections_cache[1]
        try:
            raw = tomllib.loads(self._scenario_text)
        except tomllib.TOMLDecodeError as exc:
            raise FmuError(f"parameter scenario is not valid TOML: {exc}") from None
        by_where = {}
        for p in self.PARAMETERS:
            if p.section is None or p.name not in self._overrides:
                continue
            value = self._overrides[p.name]
            if p is N_CARS and raw.get("train", {}).get("model", "moving_force") != "multibody":
                if value != 1:
                    raise FmuError(f"parameter n_cars = {value}: the scenario's train is not "
                                   "a multibody train (it has no cars to count)")
                continue
            if p.kind == "Real":
                value = float(value)
            raw.setdefault(p.section, {})
            if not isinstance(raw[p.section], dict):
                raise FmuError(f"parameter scenario: [{p.section}] is not a table")
            raw[p.section][p.key] = value
            by_where[p.where] = p
        try:
            sections = scn.validate(raw)
        except scn.ScenarioError as exc:
            p = by_where.get(exc.key or "")
            if p is not None:
                raise FmuError(f"parameter {p.name} = {_fmt(self._overrides[p.name])}: "
                               f"{exc}") from None
            raise FmuError(f"parameter scenario: {exc}") from None
        self._check_size(sections)
        self._sections_cache = (key, sections)
        return sections

    def _sections_or_built(self) -> dict[str, dict[str, Any]]:
        try:
            return self._sections()
        except Exception:
            return self._built_sections

    def _check_size(self, sections: Mapping[str, Any]) -> None:
        n = contact_count(sections)
        if n != self.n_wheelsets:
            built = self.info.get("train", f"{self.n_wheelsets} wheelsets")
            raise FmuError(
                f"the scenario's train has {n} wheelsets but this FMU was built for {built} "
                f"({self.n_wheelsets} wheelsets; FMI 2.0 variables are fixed when an FMU is "
                "built): rebuild the FMUs for this scenario (python build_fmus.py --scenario "
                "FILE, or ttbi build-fmus FILE)")

    def _params_key(self) -> tuple:
        return (self._scenario_text, tuple(sorted(self._overrides.items())))

    def _ensure_model(self) -> None:
        """Build the model from the current parameters unless it is up to date."""
        key = self._params_key()
        if self.model is not None and self._model_params == key:
            return
        self.model = None
        self._model_params = None
        sections = self._sections()
        try:
            model = self.make_model(sections)
        except (ValueError, KeyError, RuntimeError) as exc:
            raise FmuError(f"the model cannot be built from the scenario: {exc}") from None
        names = list(self.monitor_names(model))
        if names != self._monitor_names:
            extra = sorted(set(names) - set(self._monitor_names))[:5]
            missing = sorted(set(self._monitor_names) - set(names))[:5]
            raise FmuError(
                "the scenario gives the model other monitor channels than the FMU was built "
                f"with (new: {extra}, missing: {missing}): rebuild the FMUs for this scenario")
        self.model = model
        self._model_params = key
        self._dt = float(sections["simulation"]["dt"])

    def monitor_names(self, model: Any) -> list[str]:
        """Monitor channel names of a model, in the order of ``build.json``."""
        return list(self.model_monitors_of(model))

    def _refresh(self) -> None:
        """Before the first doStep: static state under the current inputs, if stale."""
        if self._mode == "step" or self._restored:
            return
        if not self._dirty and self.model is not None and \
                self._model_params == self._params_key():
            return
        self._ensure_model()
        self._check_inputs("initialization")
        out = self.static({k: v.copy() for k, v in self._inputs.items()})
        self._outputs = {k: np.array(v, float).reshape(self._outputs[k].shape)
                         for k, v in out.items()}
        self._monitors = dict(self.model_monitors())
        self._dirty = False

    def _check_inputs(self, where: str) -> None:
        for port in self.INPUTS:
            a = self._inputs[port.key]
            if not np.isfinite(a).all():
                idx = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
                name = next(n for n, j in port.names(self.n_wheelsets) if j == idx)
                raise FmuError(f"{where}: input {name} = {a[idx]} is not finite")

    # -- FMI entry points (never raise) ----------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        if start_time != 0.0:
            self._fail(f"startTime = {start_time:g} s: this FMU starts at t = 0 (the train's "
                       "position at t = 0 is train.start_position); use startTime = 0")

    def enter_initialization_mode(self) -> None:
        self._mode = "init"

    def exit_initialization_mode(self) -> None:
        try:
            if self._error is None:
                self._refresh()
                if self.model is None:
                    raise FmuError("no model")
            if not self._restored:          # a state set in initialization mode is kept
                self._prev = {k: v.copy() for k, v in self._inputs.items()}
        except Exception as exc:      # noqa: BLE001 - reported through FMI, never raised
            self._fail(self._message("exitInitializationMode", exc)
                       + " (the FMU cannot step; fix the parameters or inputs and "
                       "instantiate again)")
        self._mode = "step"
        self._restored = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._do_step(current_time, step_size)
        except Exception as exc:      # noqa: BLE001
            self._report(self._message(f"doStep(t = {current_time:.9g} s)", exc))
            return False

    def _do_step(self, t: float, h: float) -> bool:
        if self._error is not None:
            self._report(f"doStep refused: {self._error}")
            return False
        if self._mode != "step":
            self._report("doStep before exitInitializationMode")
            return False
        dt = self._dt
        k = int(round(h / dt))
        if k < 1 or abs(k * dt - h) > STEP_TOLERANCE * dt:
            self._report(f"doStep: communication step size {h:.12g} s is not a positive "
                         f"multiple of the internal time step dt = {dt:.12g} s (parameter dt)")
            return False
        now = self._n * dt
        if abs(t - now) > STEP_TOLERANCE * dt:
            self._report(f"doStep: currentCommunicationPoint = {t:.12g} s but the FMU is at "
                         f"t = {now:.12g} s (restore a state with fmi2SetFMUstate to go back)")
            return False
        try:
            self._check_inputs(f"doStep(t = {t:.9g} s)")
        except FmuError as exc:
            self._report(str(exc))
            return False
        self._partial_step, self._partial_fresh = False, False
        snapshot = self.model_state() if k > 1 else None
        new = self._inputs
        try:
            for j in range(1, k + 1):
                if k == 1:
                    u = {key: a.copy() for key, a in new.items()}
                else:
                    w = j / k
                    u = {key: self._prev[key] * (1.0 - w) + a * w for key, a in new.items()}
                out = self.step(dt, u)
                for key, a in out.items():
                    if not np.isfinite(a).all():
                        raise FmuError(f"output {key} is not finite at t = "
                                       f"{(self._n + j) * dt:.9g} s (diverged)")
        except Exception as exc:      # noqa: BLE001
            if snapshot is not None:
                self.set_model_state(snapshot)
            self._report(self._message(f"doStep(t = {t:.9g} s, H = {h:.9g} s)", exc)
                         + "; the FMU stays at t = " + f"{now:.9g} s")
            return False
        self._outputs = {key: np.array(a, float).reshape(self._outputs[key].shape)
                         for key, a in out.items()}
        self._monitors = None       # computed when read: the sweeps of an iteration need none
        self._prev = {key: a.copy() for key, a in new.items()}
        self._n += k
        self._partial_step, self._partial_fresh = True, False
        return True

    @staticmethod
    def _message(where: str, exc: BaseException) -> str:
        if isinstance(exc, (FmuError, scn.ScenarioError)):
            return f"{where}: {exc}"
        return f"{where}: {type(exc).__name__}: {exc}"

    def get_real(self, vrs: list[int]) -> list[float]:
        if self._mode != "step" and not self._output_vrs.isdisjoint(vrs):
            try:
                self._refresh()
            except Exception as exc:      # noqa: BLE001
                self._outputs = {k: np.full_like(v, np.nan) for k, v in self._outputs.items()}
                self._monitors = {}
                self._report(self._message("initialization", exc), once=True)
        plan = self._read_plan(vrs)
        if plan is not None:
            return self._read_fast(*plan)
        out = []
        for vr in vrs:
            try:
                var = self.vars[vr]
                out.append(float(var.getter()) if isinstance(var, Real) else math.nan)
            except Exception:         # noqa: BLE001 - unknown reference or no value yet
                out.append(math.nan)
        return out

    def _read_plan(self, vrs: list[int]) -> tuple[np.ndarray, np.ndarray] | None:
        """(sources, positions) of a list of output references that all have a fast path
        (port outputs, monitors, partial derivatives), else None; cached per list."""
        key = tuple(vrs)
        if key in self._plans:
            return self._plans[key]
        src, pos = [], []
        for vr in key:
            if vr in self._fast:
                a, b = self._fast[vr]
            elif 0 <= vr < self._vr_partial.size and self._vr_partial[vr] >= 0:
                a, b = 2, int(self._vr_partial[vr])
            else:
                src = None
                break
            src.append(a)
            pos.append(b)
        plan = None if src is None else (np.array(src, dtype=np.int64),
                                         np.array(pos, dtype=np.int64))
        if len(self._plans) >= 64:
            self._plans.clear()
        self._plans[key] = plan
        return plan

    def _read_fast(self, src: np.ndarray, pos: np.ndarray) -> list[float]:
        if src[0] == 2 and src[-1] == 2 and (src == 2).all():     # a block of partials
            return self._partial_values()[pos].tolist()
        out = np.empty(src.size)
        for kind in np.unique(src):
            m = src == kind
            if kind == 0:
                values = np.concatenate([self._outputs[p.key].ravel() for p in self.OUTPUTS])
            elif kind == 1:
                mon = self._monitor_dict()
                values = np.array([mon.get(c, math.nan) for c in self._monitor_channels])
            else:
                values = self._partial_values()
            out[m] = values[pos[m]]
        return out.tolist()

    def _monitor_dict(self) -> dict[str, float]:
        """The monitors at the current state (computed on first read after a doStep)."""
        if self._monitors is None:
            try:
                self._monitors = dict(self.model_monitors())
            except Exception as exc:  # noqa: BLE001
                self._report(self._message("monitors", exc), once=True)
                self._monitors = {}
        return self._monitors

    def _get_other(self, vrs: list[int], cls: type, cast: Callable, bad: Any) -> list[Any]:
        out = []
        for vr in vrs:
            try:
                var = self.vars[vr]
                out.append(cast(var.getter()) if isinstance(var, cls) else bad)
            except Exception:         # noqa: BLE001
                out.append(bad)
        return out

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get_other(vrs, Integer, int, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get_other(vrs, Boolean, bool, False)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get_other(vrs, String, str, "")

    def _set(self, vrs: list[int], values: list[Any], cls: type, cast: Callable) -> None:
        for vr, value in zip(vrs, values):
            try:
                var = self.vars[vr]
                if not isinstance(var, cls) or var.setter is None:
                    self._report(f"set: variable reference {vr} is not a settable "
                                 f"{cls.__name__} variable; ignored")
                    continue
                var.setter(cast(value))
            except Exception as exc:  # noqa: BLE001
                self._report(self._message(f"set {self.vars.get(vr, vr)}", exc))

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        key = tuple(vrs)
        if key not in self._write_plans:
            ok = all(vr in self._fast_in for vr in key) and len(set(key)) == len(key)
            plan = (np.array([self._fast_in[vr] for vr in key], dtype=np.int64).reshape(-1, 2)
                    if ok and key else None)
            if len(self._write_plans) >= 64:
                self._write_plans.clear()
            self._write_plans[key] = plan
        plan = self._write_plans[key]
        if plan is None:
            self._set(vrs, values, Real, float)
            return
        vals = np.asarray(values, dtype=float)        # all coupled inputs: one array write
        for q in np.unique(plan[:, 0]):
            m = plan[:, 0] == q
            self._inputs[self.INPUTS[q].key].reshape(-1)[plan[m, 1]] = vals[m]
        self._dirty = True

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set(vrs, values, Integer, int)

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set(vrs, values, Boolean, bool)

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set(vrs, values, String, str)

    # -- FMU state ---------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        try:
            if self.model is None:
                raise FmuError("no model yet (call after initialization)")
            return {
                "format": 1, "kind": self.KIND, "build": self.info["key"],
                "scenario": self._scenario_text, "overrides": dict(self._overrides),
                "n": self._n, "dt": self._dt, "mode": self._mode,
                "inputs": copy_tree(self._inputs), "prev": copy_tree(self._prev),
                "outputs": copy_tree(self._outputs),
                "monitors": None if self._monitors is None else dict(self._monitors),
                "model": copy_tree(self.model_state()),
            }
        except Exception as exc:      # noqa: BLE001
            self._report(self._message("fmi2GetFMUstate", exc))
            return {"format": 1, "invalid": str(exc)}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            if not isinstance(state, dict) or "invalid" in state or "model" not in state:
                reason = state.get("invalid") if isinstance(state, dict) else None
                raise FmuError("not a valid state of this FMU"
                               + (f" ({reason})" if reason else ""))
            if state.get("kind") != self.KIND or state.get("build") != self.info["key"]:
                raise FmuError(f"the state is from another FMU build ({state.get('kind')}, "
                               f"build {str(state.get('build'))[:12]}); this is {self.KIND}, "
                               f"build {self.info['key'][:12]}")
            self._scenario_text = state["scenario"]
            self._overrides = dict(state["overrides"])
            self._sections_cache = None
            self._ensure_model()
            self._partial_step, self._partial_fresh = False, False
            self.set_model_state(copy_tree(state["model"]))
            for name in ("inputs", "prev", "outputs"):
                target = getattr(self, f"_{name}")
                for k, v in state[name].items():
                    target[k][...] = v      # in place: input setters hold these arrays
            mon = state["monitors"]
            self._monitors = None if mon is None else dict(mon)
            self._n = int(state["n"])
            self._dt = float(state["dt"])
            self._dirty = False
            self._error = None
            if self._mode != "step":
                self._restored = True
        except Exception as exc:      # noqa: BLE001
            self._fail(self._message("fmi2SetFMUstate", exc))

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        try:
            return encode_state(state)
        except Exception as exc:      # noqa: BLE001 - a class method: no logger here
            return encode_state({"format": 1, "invalid": f"serialization failed: {exc}"})

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        try:
            return decode_state(state)
        except Exception as exc:      # noqa: BLE001
            return {"format": 1, "invalid": f"deserialization failed: {exc}"}

    # -- model description ---------------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's model description plus units and ``InitialUnknowns``."""
        root = super().to_xml(model_options or {})
        units = sorted({u for u in self._units.values() if u})
        if units:
            ud = Element("UnitDefinitions")
            for u in units:
                el = SubElement(ud, "Unit", name=u)
                if u in BASE_UNITS:
                    SubElement(el, "BaseUnit", BASE_UNITS[u])
            kids = list(root)
            root.insert(kids.index(root.find("CoSimulation")) + 1, ud)
        for sv in root.find("ModelVariables"):
            u = self._units.get(sv.get("name"))
            real = sv.find("Real")
            if u and real is not None:
                real.set("unit", u)
        structure = root.find("ModelStructure")
        outputs = [i + 1 for i, v in enumerate(self.vars.values())
                   if v.causality == Fmi2Causality.output]
        if outputs:
            init = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(init, "Unknown", index=str(i))
        return root

    # -- the model calls a subclass implements --------------------------------------------------
    def make_model(self, sections: dict[str, dict[str, Any]]) -> Any:
        raise NotImplementedError

    def static(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def model_monitors(self) -> dict[str, float]:
        return self.model_monitors_of(self.model)

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        raise NotImplementedError

    def channel_info(self, name: str) -> tuple[str, str]:
        """(unit, description) of a monitor listed by name only in build.json."""
        return "", name

    def model_state(self) -> Any:
        return self.model.get_state()

    def set_model_state(self, state: Any) -> None:
        self.model.set_state(state)
