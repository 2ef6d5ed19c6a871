"""The FMI 2.0 co-simulation slave base of the project's FMUs (pythonfmu).

:class:`CoSimSlave` is the lifecycle: variables and parameters registered from the slave's
declarations, lazy model (re)build, initialization with the static state under the current
inputs, ``doStep`` with substeps, block get/set, FMU state. The behaviour it gives every FMU
(parameters, initialization, timing, substeps, errors, state) is described in
docs/architecture.md ("The FMU contract"); the slave files of the model packages only say
which model methods to call.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import warnings
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import Element

import numpy as np
from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

from ..errors import FmuError, ScenarioError
from . import BUILD_INFO, LOADER_INI, exit_safety
from .affine import AffineLayout
from .description import add_dependencies, add_initial_unknowns, add_units
from .naming import fmi_name, fmi_unit
from .parameters import Parameters
from .partials import PartialOutputs
from .state import decode_state, encode_state
from .variables import (
    COUPLING,
    MONITORS,
    PARTIALS,
    PORTS,
    SCENARIO,
    Block,
    FastAccess,
    Param,
    Port,
    entry_description,
    entry_unit,
)

#: relative tolerance on a communication step being a multiple of dt, and on doStep's time
STEP_TOLERANCE = 1.0e-6


def _port_size(ports: tuple[Port | Block, ...], nw: int) -> int:
    return sum(math.prod(p.shape(nw)) for p in ports)


def _port_views(ports: tuple[Port | Block, ...], nw: int
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One float array for the values of ``ports`` (in their order) and each port's view
    of it, shaped as the port (``nw`` wheelsets)."""
    buf = np.zeros(_port_size(ports, nw))
    views, start = {}, 0
    for p in ports:
        shape = p.shape(nw)
        size = math.prod(shape)
        views[p.key] = buf[start:start + size].reshape(shape)
        start += size
    return buf, views


def read_build_info(resources: str | os.PathLike) -> dict[str, Any]:
    """The ``build.json`` of an FMU's resources folder."""
    return json.loads((Path(resources) / BUILD_INFO).read_text(encoding="utf-8"))


def _message(where: str, exc: BaseException) -> str:
    if isinstance(exc, (FmuError, ScenarioError)):
        return f"{where}: {exc}"
    return f"{where}: {type(exc).__name__}: {exc}"


class CoSimSlave(Fmi2Slave):
    """Base of the project's FMU slaves.

    A subclass declares ``INPUTS``, ``OUTPUTS`` (tuples of :class:`Port`), ``PARAMETERS``
    (tuple of :class:`Param`, ``SCENARIO`` first), ``KIND`` and optionally ``PARTIALS``
    (keys of per-side OUTPUTS × keys of per-side INPUTS, for the wheelset pairs of
    :meth:`partial_pairs`; values from :meth:`model_partials`), and implements the model
    calls:

    * ``make_model(sections)`` → the model for validated scenario sections;
    * ``static(inputs)`` → outputs ``{port key: array}`` of the static state under the
      inputs ``{port key: array}`` (time 0);
    * ``step(dt, inputs)`` → outputs after one committed model step of ``dt`` with the
      end-of-step inputs;
    * ``model_monitors_of(model)`` → ``{channel: value}`` at the committed state (a slave
      whose model gives the values as one array overrides :meth:`model_monitor_vector`);
    * ``model_state()`` / ``set_model_state(s)`` → the model's complete state.
    """

    INPUTS: tuple[Port, ...] = ()
    OUTPUTS: tuple[Port, ...] = ()
    PARAMETERS: tuple[Param, ...] = (SCENARIO,)
    KIND = ""
    PARTIALS: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())

    # -- construction ------------------------------------------------------------------
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # the loader's buffer path of fmi2GetReal/fmi2SetReal (loader.c, fast_claim) takes
        # this instance from here right after pythonfmu has made it, on the same thread
        sys.__dict__.setdefault("_ttbi_new_slaves", {})[threading.get_ident()] = \
            weakref.ref(self)
        if not self.resources:
            raise FmuError("no resources folder: the FMU was not extracted completely")
        lib = Path(self.resources).parent / "binaries" / "linux64" / f"{type(self).__name__}.so"
        exit_safety.register_library(lib)
        self.info = read_build_info(self.resources)
        self.n_wheelsets = int(self.info["n_wheelsets"])
        self.author = "ttbi-cosim"
        self.license = "MIT"
        self.version = str(self.info.get("version", ""))
        self.description = self.info.get("description")
        self.default_experiment = DefaultExperiment(
            start_time=0.0, stop_time=float(self.info["stop_time"]),
            step_size=float(self.info["dt"]))
        self.parameters_: tuple[Param, ...] = (*self.PARAMETERS, *self.extra_parameters())
        self.in_ports: tuple[Port | Block, ...] = (*self.INPUTS, *self.extra_inputs())
        self.out_ports: tuple[Port | Block, ...] = (*self.OUTPUTS, *self.extra_outputs())
        self.params = Parameters(self.parameters_, self.info["scenario"], self.n_wheelsets,
                                 self.info.get("train", f"{self.n_wheelsets} wheelsets"))
        self._units: dict[str, str | None] = {}
        self._unit_bases: dict[str, dict[str, str]] = {}
        # with the loader (resources/ttbi_fmu_python.ini) every error and warning reaches the
        # host's logger; without it pythonfmu forwards nothing unless debug logging is on
        # messages on stderr too: TTBI_FMU_STDERR=1/0, by default only without the loader
        # (which hands every message to the host's logger even with logging off)
        flag = os.environ.get("TTBI_FMU_STDERR", "")
        self._stderr = flag == "1" or (flag != "0" and
                                       not (Path(self.resources) / LOADER_INI).is_file())
        nw = self.n_wheelsets
        start = self.info.get("input_start", {})
        # inputs and outputs are views of one array each, in port order (the model's ports
        # first): one finiteness test covers them, a block read is a slice. Their arrays are
        # never replaced, only written (the input setters hold them)
        self._in_buf, self._inputs = _port_views(self.in_ports, nw)
        for port in self.in_ports:
            self._inputs[port.key][...] = np.array(start.get(port.key, 0.0), float)
        self._in_checked = self._in_buf[:_port_size(self.INPUTS, nw)]
        self._prev_buf, self._prev = _port_views(self.in_ports, nw)   # inputs at the step's start
        self._prev_buf[:] = self._in_buf
        self._out_buf, self._outputs = _port_views(self.out_ports, nw)
        self._out_buf[:] = np.nan
        self._out_new, self._outputs_new = _port_views(self.out_ports, nw)   # a step's, checked
        self._out_checked = self._out_new[:_port_size(self.OUTPUTS, nw)]     # before kept
        self._monitor_names = [m[0] for m in self.info["monitors"]]
        # the monitors in _monitor_names order; None: not computed since the last doStep
        self._monitors: np.ndarray | None = self._no_monitors()
        self.model: Any = None
        self._model_params: tuple | None = None
        self._mode = "instantiated"
        self._dirty = True
        self._restored = False
        self._error: str | None = None      # persistent: doStep refuses while set
        self._last_report: str | None = None
        self._n = 0
        self._dt = float(self.info["dt"])
        self.fast = FastAccess()
        self._register()

    def _add(self, var: Any, unit: str | None = None,
             base: dict[str, str] | None = None) -> int:
        """Register a variable (``unit`` a model unit string, or an FMI unit name with its SI
        exponents ``base``); returns its value reference."""
        vr = len(self.vars)
        self.register_variable(var, nested=False)
        self._units[var.name] = fmi_unit(unit)
        if base is not None and unit:
            self._unit_bases[unit] = base
        return vr

    def _register(self) -> None:
        kinds = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
        for p in self.parameters_:
            self._add(kinds[p.kind](p.name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description=p.description,
                                    getter=(lambda p=p: self.params.get(p)),
                                    setter=self._param_setter(p)),
                      p.unit if p.kind == "Real" else None)
        nw = self.n_wheelsets
        for q, port in enumerate(self.in_ports):
            arr = self._inputs[port.key]
            for name, idx in port.names(nw):
                vr = self._add(Real(name, causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous,
                                    description=entry_description(port, idx),
                                    getter=(lambda a=arr, j=idx: a[j]),
                                    setter=self._input_setter(port.key, idx)),
                               *entry_unit(port, idx))
                self.fast.inputs[vr] = (q, int(np.ravel_multi_index(idx, arr.shape)))
        offset = 0
        for port in self.out_ports:
            shape = port.shape(nw)
            for name, idx in port.names(nw):
                vr = self._add(self._output(name, entry_description(port, idx),
                                            self._port_getter(port.key, idx)),
                               *entry_unit(port, idx))
                self.fast.outputs[vr] = (PORTS, offset + int(np.ravel_multi_index(idx, shape)))
            offset += int(np.prod(shape))
        taken = set(self.vars_by_name())
        self._monitor_channels: list[str] = []
        self._monitor_array: tuple[Any, np.ndarray] = (None, np.zeros(0))
        take = []                   # their positions among all monitors
        for i, (channel, unit, desc) in enumerate(self.info["monitors"]):
            name = fmi_name(channel)
            if name in taken:       # e.g. wheel forces: the interface output is the monitor
                continue
            taken.add(name)
            vr = self._add(self._output(name, desc, self._monitor_getter(i)), unit)
            self.fast.outputs[vr] = (MONITORS, len(self._monitor_channels))
            self._monitor_channels.append(channel)
            take.append(i)
        self._monitor_take = np.array(take, dtype=np.int64)
        outs, ins = self.partial_keys() if self.info.get("partials", False) else ((), ())
        self.partials = PartialOutputs(outs, ins, self.OUTPUTS, self.INPUTS,
                                       self.partial_pairs(), nw)
        for k, (name, (unit, base)) in enumerate(zip(self.partials.names,
                                                     self.partials.units)):
            vr = self._add(self._output(name, "partial derivative, last doStep",
                                        self._partial_getter(k)), unit, base)
            self.fast.outputs[vr] = (PARTIALS, k)
        self._output_vrs = frozenset(vr for vr, v in self.vars.items()
                                     if v.causality == Fmi2Causality.output)

    @staticmethod
    def _output(name: str, description: str, getter: Callable[[], float]) -> Real:
        return Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                    initial=Fmi2Initial.calculated, description=description, getter=getter)

    def _layout(self) -> AffineLayout | None:
        """The affine interface's layout of this build (None: built without it)."""
        if not self.info.get("affine"):
            return None
        if getattr(self, "_affine_layout", None) is None:
            self._affine_layout = AffineLayout.from_info(self.info)
        return self._affine_layout

    def extra_parameters(self) -> tuple[Param, ...]:
        """Parameters of this build beside PARAMETERS: ``coupling`` when it has the affine
        interface."""
        return (COUPLING,) if self._layout() else ()

    def extra_inputs(self) -> tuple[Port | Block, ...]:
        """Inputs of this build beside INPUTS (default none)."""
        return ()

    def extra_outputs(self) -> tuple[Port | Block, ...]:
        """Outputs of this build beside OUTPUTS (default none)."""
        return ()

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
        return self.partials.current(self.model_partials,
                                     lambda where, exc: self._report(_message(where, exc),
                                                                     once=True))

    def vars_by_name(self) -> dict[str, Any]:
        """Registered variables by FMI name."""
        return {v.name: v for v in self.vars.values()}

    # -- closures ------------------------------------------------------------------------
    def _port_getter(self, key: str, idx: tuple[int, ...]) -> Callable[[], float]:
        return lambda: float(self._outputs[key][idx])

    def _monitor_getter(self, i: int) -> Callable[[], float]:
        return lambda: float(self._monitor_values()[i])

    def _partial_getter(self, k: int) -> Callable[[], float]:
        return lambda: float(self._partial_values()[k])

    def _input_setter(self, key: str, idx: tuple[int, ...]) -> Callable[[float], None]:
        arr = self._inputs[key]

        def setter(value: float) -> None:
            arr[idx] = value
            self._dirty = True
        return setter

    def _param_setter(self, p: Param) -> Callable[[Any], None]:
        def setter(value: Any) -> None:
            if self._mode == "step":
                self._report(f"parameter {p.name} is fixed: it can only be set before "
                             "exitInitializationMode; the new value is ignored")
                return
            self.params.set(p, value)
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
        if self._stderr:
            print(f"[{self.KIND} FMU {self.instance_name}] error: {message}", file=sys.stderr)

    def _warn(self, message: str) -> None:
        """Log a warning (category logStatusWarning)."""
        self.log(message, Fmi2Status.warning)
        if self._stderr:
            print(f"[{self.KIND} FMU {self.instance_name}] warning: {message}", file=sys.stderr)

    def _fail(self, message: str) -> None:
        """Enter the error state (every doStep refuses with this message) and log it."""
        self._report(message, once=True)
        self._error = message

    # -- model -----------------------------------------------------------------------------
    def _ensure_model(self) -> None:
        """Build the model from the current parameters unless it is up to date."""
        key = self.params.key()
        if self.model is not None and self._model_params == key:
            return
        self.model = None
        self._model_params = None
        sections = self.params.sections()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                model = self.make_model(sections)
            except (ValueError, KeyError, RuntimeError) as exc:
                raise FmuError(f"the model cannot be built from the scenario: {exc}") from exc
        for w in caught:            # e.g. no cholespy, a conditionally stable Newmark pair
            self._warn(str(w.message))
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
                self._model_params == self.params.key():
            return
        self._ensure_model()
        self._check_inputs("initialization")
        out = self.static({k: v.copy() for k, v in self._inputs.items()})
        self._set_outputs(out)
        self._monitors = self._monitor_vector_now()
        self._dirty = False

    def _set_outputs(self, out: dict[str, np.ndarray],
                     views: dict[str, np.ndarray] | None = None) -> None:
        """Write ``out`` (port key → array of the port's size) into the port views
        ``views`` (default: the current outputs)."""
        views = self._outputs if views is None else views
        for key, a in out.items():
            view = views[key]
            if getattr(a, "shape", None) == view.shape:
                view[...] = a                       # (the usual case: no reshape needed)
            else:
                view[...] = np.reshape(np.asarray(a, float), view.shape)

    def _check_inputs(self, where: str) -> None:
        if np.isfinite(self._in_checked).all():
            return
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
                if not self._restored:
                    self.after_initialization()
            if not self._restored:          # a state set in initialization mode is kept
                self._prev_buf[:] = self._in_buf
        except Exception as exc:      # noqa: BLE001 - reported through FMI, never raised
            self._fail(_message("exitInitializationMode", exc)
                       + " (the FMU cannot step; fix the parameters or inputs and "
                       "instantiate again)")
        self._mode = "step"
        self._restored = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._do_step(current_time, step_size)
        except Exception as exc:      # noqa: BLE001
            self._report(_message(f"doStep(t = {current_time:.9g} s)", exc))
            return False

    def _do_step(self, t: float, h: float) -> bool:
        if not (math.isfinite(t) and math.isfinite(h)):
            self._report(f"doStep(t = {t}, H = {h}): the time and the step size must be "
                         "finite numbers")
            return False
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
        if not np.isfinite(self._in_checked).all():      # (the message only when needed)
            try:
                self._check_inputs(f"doStep(t = {t:.9g} s)")
            except FmuError as exc:
                self._report(str(exc))
                return False
        self.partials.invalidate(stepped=False)
        snapshot = self.model_state() if k > 1 else None
        new = self._inputs
        stepped = False
        try:
            out = self.macro_step(k, dt, new, self._prev)
            stepped = True
            self._out_new[:] = self._out_buf          # (a slave may return only some ports)
            self._set_outputs(out, self._outputs_new)
            if not np.isfinite(self._out_checked).all():
                bad = next(p.key for p in self.OUTPUTS
                           if not np.isfinite(self._outputs_new[p.key]).all())
                raise FmuError(f"output {bad} is not finite at t = "
                               f"{(self._n + k) * dt:.9g} s (diverged)")
        except Exception as exc:      # noqa: BLE001
            where = _message(f"doStep(t = {t:.9g} s, H = {h:.9g} s)", exc)
            if snapshot is not None:
                self.set_model_state(snapshot)
            elif stepped:
                # the model made its one step (its outputs were refused): without a snapshot
                # it is past t, so no further step may start from it (FMI 2.0 §2.1.3)
                self._fail(f"{where}; the model has made the step, so this FMU refuses "
                           f"further steps until a state saved at or before t = {now:.9g} s "
                           "is restored (fmi2SetFMUstate) or it is reset (fmi2Reset)")
                return False
            self._report(where + "; the FMU stays at t = " + f"{now:.9g} s")
            return False
        self._out_buf[:] = self._out_new
        self._monitors = None       # computed when read: the sweeps of an iteration need none
        self._prev_buf[:] = self._in_buf
        self._n += k
        self.partials.invalidate(stepped=True)
        return True

    def get_real(self, vrs: list[int]) -> list[float]:
        if self._mode != "step" and not self._output_vrs.isdisjoint(vrs):
            try:
                self._refresh()
            except Exception as exc:      # noqa: BLE001
                self._out_buf[:] = np.nan
                self._monitors = self._no_monitors()
                self._report(_message("initialization", exc), once=True)
        plan = self.fast.read_plan(vrs)
        if plan is not None:
            return self._read_fast(plan, len(vrs))
        out = []
        for vr in vrs:
            try:
                var = self.vars[vr]
                out.append(float(var.getter()) if isinstance(var, Real) else math.nan)
            except Exception:         # noqa: BLE001 - unknown reference or no value yet
                out.append(math.nan)
        return out

    def get_real_into(self, vr: memoryview, out: memoryview) -> bool:
        """fmi2GetReal through the loader's buffer path (loader.c): the value references
        (uint32) and the values (float64) as buffers of the host's arrays, valid during the
        call only, so no Python object is made per value. Only a block of interface
        variables in step mode is served here; False sends the call through pythonfmu's
        :meth:`get_real` instead (same values)."""
        if self._mode != "step":
            return False
        plan = self.fast.read_plan_raw(vr.tobytes())
        if plan is None:
            return False
        values = np.frombuffer(out, dtype=np.float64)
        values[:] = self._read_array(plan, values.size)
        return True

    def set_real_from(self, vr: memoryview, values: memoryview) -> bool:
        """fmi2SetReal through the loader's buffer path (see :meth:`get_real_into`): a block
        of coupled inputs; False sends the call through pythonfmu's :meth:`set_real`."""
        plan = self.fast.write_plan_raw(vr.tobytes())
        if plan is None:
            return False
        self._write(plan, np.frombuffer(values, dtype=np.float64))
        return True

    def _read_fast(self, plan: list[tuple[int, np.ndarray, np.ndarray]], n: int
                   ) -> list[float]:
        return self._read_array(plan, n).tolist()

    def _read_array(self, plan: list[tuple[int, np.ndarray, np.ndarray]], n: int
                    ) -> np.ndarray:
        if len(plan) == 1 and plan[0][0] == PARTIALS:
            return self._partial_values()[plan[0][2]]           # a block of partials
        out = np.empty(n)
        for kind, where, pos in plan:
            if kind == PORTS:
                values = self._out_buf
            elif kind == MONITORS:
                mon = self._monitor_values()
                if self._monitor_array[0] is not mon:   # once per state, not per read
                    self._monitor_array = (mon, mon[self._monitor_take])
                values = self._monitor_array[1]
            else:
                values = self._partial_values()
            out[where] = values[pos]
        return out

    def _no_monitors(self) -> np.ndarray:
        """The monitors when the model gives none (no model yet, or it failed): NaN."""
        return np.full(len(self._monitor_names), math.nan)

    def _monitor_vector_now(self) -> np.ndarray:
        """The model's monitors now, checked: one float per channel of ``build.json``."""
        values = np.array(self.model_monitor_vector(), dtype=float)
        if values.shape != (len(self._monitor_names),):
            raise FmuError(f"the model gives {values.size} monitor values, the FMU has "
                           f"{len(self._monitor_names)} monitor channels")
        return values

    def _monitor_values(self) -> np.ndarray:
        """The monitors at the current state, in ``build.json`` order (computed on first
        read after a doStep)."""
        if self._monitors is None:
            try:
                self._monitors = self._monitor_vector_now()
            except Exception as exc:  # noqa: BLE001
                self._report(_message("monitors", exc), once=True)
                self._monitors = self._no_monitors()
        return self._monitors

    def _get_other(self, vrs: list[int], cls: type[ScalarVariable], cast: Callable,
                   bad: Any) -> list[Any]:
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

    def _set(self, vrs: list[int], values: list[Any], cls: type[ScalarVariable],
             cast: Callable) -> None:
        for vr, value in zip(vrs, values):
            try:
                var = self.vars[vr]
                if not isinstance(var, cls) or var.setter is None:
                    self._report(f"set: variable reference {vr} is not a settable "
                                 f"{cls.__name__} variable; ignored")
                    continue
                var.setter(cast(value))
            except Exception as exc:  # noqa: BLE001
                self._report(_message(f"set {self.vars.get(vr, vr)}", exc))

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        plan = self.fast.write_plan(vrs)
        if plan is None:
            self._set(vrs, values, Real, float)
            return
        self._write(plan, np.asarray(values, dtype=float))   # coupled inputs: array writes

    def _write(self, plan: list[tuple[int, np.ndarray, np.ndarray]], vals: np.ndarray
               ) -> None:
        for q, where, flat in plan:
            self._inputs[self.in_ports[q].key].reshape(-1)[flat] = vals[where]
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
                "scenario": self.params.text, "overrides": dict(self.params.overrides),
                "n": self._n, "dt": self._dt, "mode": self._mode,
                "inputs": self._in_buf.copy(), "prev": self._prev_buf.copy(),
                "outputs": self._out_buf.copy(),
                "monitors": None if self._monitors is None else self._monitors.copy(),
                "model": self.model_state(),
            }
        except Exception as exc:      # noqa: BLE001
            self._report(_message("fmi2GetFMUstate", exc))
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
            self.params.restore(state["scenario"], state["overrides"])
            self._ensure_model()
            self.partials.invalidate(stepped=False)
            self.set_model_state(state["model"])
            for name, buf in (("inputs", self._in_buf), ("prev", self._prev_buf),
                              ("outputs", self._out_buf)):
                values = np.asarray(state[name], dtype=float)
                if values.shape != buf.shape:
                    raise FmuError(f"the state has {values.size} {name} values, this FMU "
                                   f"{buf.size}")
                buf[:] = values             # in place: input setters hold views of it
            mon = state["monitors"]
            if mon is not None:
                mon = np.array(mon, dtype=float)
                if mon.shape != (len(self._monitor_names),):
                    raise FmuError(f"the state has {mon.size} monitor values, this FMU "
                                   f"{len(self._monitor_names)}")
            self._monitors = mon
            self._n = int(state["n"])
            self._dt = float(state["dt"])
            self._dirty = False
            self._error = None
            if self._mode != "step":
                self._restored = True
        except Exception as exc:      # noqa: BLE001
            self._fail(_message("fmi2SetFMUstate", exc))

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
        add_units(root, self._units, self._unit_bases)
        add_initial_unknowns(root, [i + 1 for i, v in enumerate(self.vars.values())
                                    if v.causality == Fmi2Causality.output])
        add_dependencies(root, {vr + 1: [d + 1 for d in deps]
                                for vr, deps in self.dependencies().items()})
        return root

    def dependencies(self) -> dict[int, list[int]]:
        """Output value reference → the input value references it depends on (the
        ``ModelStructure/Outputs`` dependencies). Default: every output on every input;
        a slave narrows it with :meth:`output_inputs`."""
        inputs = {name: vr for vr, name in ((vr, v.name) for vr, v in self.vars.items())
                  if self.vars[vr].causality == Fmi2Causality.input}
        out = {}
        for vr, v in self.vars.items():
            if v.causality == Fmi2Causality.output:
                names = self.output_inputs(v.name)
                out[vr] = sorted(inputs.values()) if names is None else \
                    sorted(inputs[n] for n in names)
        return out

    def output_inputs(self, output: str) -> list[str] | None:
        """Names of the inputs output ``output`` depends on (None: all)."""
        return None

    def macro_step(self, k: int, dt: float, new: dict[str, np.ndarray],
                   prev: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One communication step of k internal steps: the inputs ``new`` (end of the step)
        interpolated linearly from ``prev`` (its start) over the substeps; returns the
        outputs. A slave overrides it for another coupling. It raises before it changes the
        model's committed state: for k = 1 (no snapshot) the FMU then stays at t; outputs
        refused after it returned leave the model past t, and the FMU refuses to step until
        a state is restored."""
        out: dict[str, np.ndarray] = {}
        for j in range(1, k + 1):
            if k == 1:
                u = {key: a.copy() for key, a in new.items()}
            else:
                w = j / k
                u = {key: prev[key] * (1.0 - w) + a * w for key, a in new.items()}
            out = self.step(dt, u)
        return out

    def after_initialization(self) -> None:
        """Called at exitInitializationMode after the static state (default nothing)."""

    # -- the model calls a subclass implements --------------------------------------------------
    def make_model(self, sections: dict[str, dict[str, Any]]) -> Any:
        raise NotImplementedError

    def static(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def model_monitors(self) -> dict[str, float]:
        return self.model_monitors_of(self.model)

    def model_monitor_vector(self) -> np.ndarray:
        """The monitors at the committed state in ``build.json``'s channel order (default:
        from :meth:`model_monitors`; NaN for a channel it lacks)."""
        d = self.model_monitors()
        return np.array([d.get(c, math.nan) for c in self._monitor_names], dtype=float)

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        raise NotImplementedError

    def model_state(self) -> Any:
        """The model's complete state as a tree (:mod:`.state`) that the model never modifies
        afterwards: copies, or arrays it never writes in place (marked read-only). The FMU
        state holds it as it is, without another copy."""
        return self.model.get_state()

    def set_model_state(self, state: Any) -> None:
        """Restore :meth:`model_state`. The tree stays in the saved FMU state and may be
        restored again (every sweep of an iteration), so the model keeps no writeable array
        of it: it copies what it will modify."""
        self.model.set_state(state)
