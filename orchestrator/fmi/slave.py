"""Loading FMI 2.0 co-simulation FMUs with fmpy: a small, checked, stateful wrapper.

Public API (stable; other modules and tests import it)::

    info = read_model(path)                       # ModelInfo, no binary loaded
    slave = load_slave(path, "vehicle", unzip_dir=None, logging_on=True)
    slave.setup(t0=0.0, parameters={"m": 2.0, "scenario": "..."})   # → initialization mode
    slave.set_real(["F"], [1.0]); slave.exit_initialization()       # → step mode
    slave.do_step(t, H)                           # inputs set before are the values at t + H
    y = slave.get_real(["x", "v"])                # numpy array, values at t + H
    s = slave.get_state(); slave.set_state(s); slave.free_state(s)  # rollback
    b = slave.serialize_state(s); s2 = slave.deserialize_state(b)
    slave.terminate(); slave.free()               # or ``with load_slave(...) as slave:``

``Slave`` attributes: ``path``, ``instance_name``, ``info`` (:class:`ModelInfo`),
``variables`` (name → :class:`Variable`), ``default_step`` (DefaultExperiment stepSize in s, or
``None``), ``log`` (the FMU's collected :class:`LogMessage` list, newest last, bounded), ``time``
(s, the communication point the FMU has reached). Methods: ``vr(name)``, ``variable(name)``,
``names(causality=None)``, ``set_real/get_real``, ``set_integer/get_integer``,
``set_boolean/get_boolean``, ``set_string/get_string``, ``set_values(mapping)`` (any type, by
the model description), ``setup``, ``exit_initialization``, ``do_step``, ``get_state``,
``set_state``, ``free_state``, ``serialize_state``, ``deserialize_state``, ``terminate``,
``free``. The ``*_vr`` variants (``set_real_vr``, ``get_real_vr``) take value references
already resolved with ``vr`` (for inner loops).

Call order (FMI 2.0 §4.2.4): ``load_slave`` (instantiated) → ``setup`` (setupExperiment,
start values and parameters, enterInitializationMode; with ``initialize=True``, the default,
also exitInitializationMode) → ``exit_initialization`` when ``initialize=False`` → any number
of ``do_step`` with set/get and state calls → ``terminate`` → ``free``.

Errors: every failing FMI call raises :class:`FMIError` whose message names the instance, the
FMI function, the status and the reason (the first error the FMU logged during the call, else
the last one it logged before: a parameter refused when set fails a later call), followed by
the messages the FMU logged during that call (for pythonfmu FMUs, the Python exception raised
inside the slave). Unknown variable names, wrong causalities, missing files, FMUs of another
FMI version and archives that :func:`~orchestrator.fmi.archive.safe_extract` refuses (entries
outside the folder, links, size and entry limits; the partial folder is removed) raise
:class:`FMIError` too, before any FMI call.

Exit safety: every library loaded is registered with :mod:`orchestrator.fmu_runtime.exit_safety`,
which at exit frees the instances still alive and then finalizes each pythonfmu library once.
"""

from __future__ import annotations

import ctypes
import functools
import itertools
import shutil
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..fmu_runtime import exit_safety
from .archive import extract_to_temp, safe_extract
from .model import FMIError, Variable, did_you_mean, read_model

_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
#: what FMI 2.0 allows in the error state (§2.1.3, the state machine): inspect, restore a
#: saved state, free
_AFTER_ERROR = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString",
                "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
                "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2Reset",
                "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetBooleanStatus"}
_SETTABLE_CAUSALITIES = ("parameter", "input")


@dataclass(frozen=True)
class LogMessage:
    """One message an FMU sent through the fmi2CallbackLogger.

    ``status`` is the FMI status label ("OK", "WARNING", ...), ``category`` the log category.
    """

    instance: str
    status: str
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.status}] {self.instance}: {self.message}"


# --- logger callback and exit safety (module-level registries) ---------------------------

_LIVE: dict[int, weakref.ref[Slave]] = {}
_IDS = itertools.count(1)


def _logger(env: int | None, instance: bytes | None, status: int, category: bytes | None,
            message: bytes | None) -> None:
    """fmi2CallbackLogger: route a message to the Slave registered under ``env``."""
    ref = _LIVE.get(int(env or 0))
    slave = ref() if ref is not None else None
    label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
    msg = LogMessage(instance=(instance or b"").decode("utf-8", "replace"), status=label,
                     category=(category or b"").decode("utf-8", "replace"),
                     message=(message or b"").decode("utf-8", "replace"))
    if slave is not None:
        slave._record(msg)


def _callbacks(env: int) -> Any:
    """A fmi2CallbackFunctions struct whose logger collects into the Slave with id ``env``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(_logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb.componentEnvironment = env
    try:  # native proxy that formats printf-style messages before calling our logger
        from fmpy.logging import addLoggerProxy
    except ImportError:  # pragma: no cover - the proxy ships with fmpy on all platforms
        return cb
    addLoggerProxy(ctypes.byref(cb))
    return cb


def _values(names: str | Sequence[str], values: Any) -> list[Any]:
    """The values of a set call: ``[values]`` for one name, else ``list(values)``."""
    return [values] if isinstance(names, str) else list(values)


_INT32 = (-(2**31), 2**31 - 1)


def _convert(kind: str, x: Any) -> Any:
    """One value as FMI type ``kind`` ("Real", "Integer", "Boolean", "String"); ValueError or
    TypeError saying why it is not one."""
    if kind == "Real":
        if isinstance(x, (str, bytes)):
            raise TypeError("not a number")
        return float(x)
    if kind == "Integer":
        if isinstance(x, (bool, np.bool_)) or isinstance(x, (str, bytes)):
            raise TypeError("not an integer")
        if isinstance(x, (float, np.floating)):
            if not float(x).is_integer():
                raise ValueError("not a whole number")
        i = int(x)
        if not _INT32[0] <= i <= _INT32[1]:
            raise ValueError(f"outside the 32-bit range {_INT32[0]} … {_INT32[1]}")
        return i
    if kind == "Boolean":
        if isinstance(x, (bool, np.bool_)) or (isinstance(x, (int, np.integer)) and x in (0, 1)):
            return bool(x)
        raise TypeError("not true or false")
    if not isinstance(x, str):
        raise TypeError("not a string")
    if "\x00" in x:
        raise ValueError("a NUL character would end the C string there")
    x.encode("utf-8")                        # UnicodeEncodeError (a ValueError) if not text
    return x


@functools.lru_cache(maxsize=64)
def _double_array(n: int) -> Any:
    return ctypes.c_double * n


def _doubles(a: np.ndarray) -> Any:
    """A ctypes view (no copy) of the contiguous, writable float64 array ``a``, for an
    ``fmi2Real*`` argument: 1 µs instead of the 4–5 µs of ``a.ctypes.data_as``."""
    return _double_array(a.size).from_buffer(a)


def _free_live() -> None:
    """At exit, before the pythonfmu libraries are finalized: free the instances still
    alive."""
    for ref in list(_LIVE.values()):
        slave = ref()
        if slave is not None:
            try:
                slave.free()
            except Exception:  # noqa: BLE001 - exiting: nothing sensible left to report to
                pass


# --- the slave --------------------------------------------------------------------------


class Slave:
    """One instance of an FMI 2.0 co-simulation FMU (see the module docstring for the API).

    Not thread-safe. ``time`` is the communication point reached (s): ``t0`` after ``setup``,
    ``t + H`` after ``do_step(t, H)``, restored by ``set_state`` to the time the state was
    taken at.
    """

    def __init__(self, path: str | Path, instance_name: str, *, unzip_dir: str | Path | None = None,
                 logging_on: bool = True, log_limit: int = 1000) -> None:
        from fmpy import platform, sharedLibraryExtension
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.instance_name = instance_name
        self.info = read_model(self.path)
        self.variables = self.info.variables
        self.default_step = self.info.default_step
        self.log: deque[LogMessage] = deque(maxlen=log_limit)
        self.time = float("nan")
        self._mark = 0  # number of messages recorded so far (not bounded by log_limit)
        self._blocks: dict[tuple[int, ...], Any] = {}
        self._by_id: dict[int, tuple[tuple[int, ...], Any]] = {}
        self._state_times: dict[int, float] = {}
        self._fmu: Any = None
        self._own_dir: str | None = None
        self._phase = "loaded"
        self._before_error = "step"
        if self.path.is_dir():
            unzip = str(self.path)
        elif unzip_dir is not None:
            unzip = str(safe_extract(self.path, unzip_dir))
        else:
            unzip = self._own_dir = extract_to_temp(self.path)
        lib = Path(unzip, "binaries", platform,
                   self.info.model_identifier + sharedLibraryExtension)
        if not lib.is_file():
            self._cleanup_dir()
            raise FMIError(f"{self.path} has no binary for this platform ({platform}): "
                           f"missing {lib.relative_to(unzip)}", instance=instance_name)
        self._id = next(_IDS)
        _LIVE[self._id] = weakref.ref(self)
        self._callbacks = _callbacks(self._id)
        try:
            exit_safety.before_finalize(_free_live)
            exit_safety.register_library(lib)
            self._fmu = FMU2Slave(guid=self.info.guid, unzipDirectory=unzip,
                                  modelIdentifier=self.info.model_identifier,
                                  instanceName=instance_name)
        except Exception as exc:
            self._cleanup_dir()
            raise FMIError(f"{instance_name}: cannot load the FMU library of {self.path}: "
                           f"{exc}", instance=instance_name) from exc
        try:
            self._call("fmi2Instantiate", self._fmu.instantiate, callbacks=self._callbacks,
                       loggingOn=logging_on)
        except FMIError:
            _LIVE.pop(self._id, None)
            self._cleanup_dir()
            raise
        self._phase = "instantiated"
        if logging_on:  # no categories = all categories (FMI 2.0 §2.1.5)
            self._call("fmi2SetDebugLogging", self._fmu.setDebugLogging, True, [])

    # -- log -------------------------------------------------------------------------------

    def _record(self, msg: LogMessage) -> None:
        self.log.append(msg)
        self._mark += 1

    def _since(self, mark: int) -> list[LogMessage]:
        n = min(self._mark - mark, len(self.log))
        return list(self.log)[len(self.log) - n:] if n > 0 else []

    def _call(self, function: str, f: Any, *args: Any, **kwargs: Any) -> Any:
        """Call an fmpy method; turn a failure into FMIError with the FMU's log of the call."""
        if self._phase in ("fatal", "fatal-left", "freed"):
            why = "freed" if self._phase == "freed" else "unusable after a fatal error"
            raise FMIError(f"{self.instance_name}: {function} called on an instance that is "
                           f"{why}", instance=self.instance_name, function=function)
        if self._phase == "error" and function not in _AFTER_ERROR:
            raise FMIError(f"{self.instance_name}: {function} refused: the instance is in the "
                           "error state after an fmi2Error (FMI 2.0 §2.1.3: restore a saved "
                           "state with set_state, or free it)", instance=self.instance_name,
                           function=function)
        mark = self._mark
        try:
            return f(*args, **kwargs)
        except Exception as exc:
            status = getattr(exc, "status", None)
            label = _STATUS[status] if isinstance(status, int) and 0 <= status < 6 else None
            fname = getattr(exc, "function", function)
            what = f"status {label}" if label else str(exc)
            if label in ("ERROR", "FATAL"):  # FMI 2.0 §2.1.3: only free (error) or nothing
                if self._phase != "error":
                    self._before_error = self._phase
                self._phase = label.lower()
                if label == "FATAL":
                    _LIVE.pop(self._id, None)
            log = self._since(mark)
            raise FMIError(f"{self.instance_name}: {fname} failed ({what}) at t = "
                           f"{self.time:.9g} s{self._cause(log)}", instance=self.instance_name,
                           function=fname, status=label, log=log) from exc

    def _cause(self, log: Sequence[LogMessage]) -> str:
        """``": <reason>"``: the first error the FMU logged during the failing call, else the
        last one it logged before (a parameter refused when it was set is reported by a
        later call), else ""."""
        bad = ("ERROR", "FATAL")
        for m in log:
            if m.status in bad:
                return f": {m.message}"
        earlier = [m for m in list(self.log)[:len(self.log) - len(log)] if m.status in bad]
        return f": {earlier[-1].message} (logged earlier)" if earlier else ""

    # -- variables -------------------------------------------------------------------------

    def variable(self, name: str) -> Variable:
        """The :class:`Variable` called ``name``; FMIError naming close matches if unknown."""
        try:
            return self.variables[name]
        except KeyError as exc:
            raise FMIError(f"{self.instance_name} ({self.path.name}) has no variable "
                           f"'{name}'{did_you_mean(name, list(self.variables))}",
                           instance=self.instance_name) from exc

    def vr(self, name: str) -> int:
        """Value reference of variable ``name``."""
        return self.variable(name).vr

    def names(self, causality: str | None = None) -> list[str]:
        """Variable names in model-description order, optionally of one causality."""
        return self.info.names(causality)

    def _vrs(self, names: str | Iterable[str], type_: str) -> list[int]:
        out = []
        for n in [names] if isinstance(names, str) else names:
            v = self.variable(n)
            if v.type != type_ and not (type_ == "Integer" and v.type == "Enumeration"):
                raise FMIError(f"{self.instance_name}: variable '{n}' is {v.type}, not "
                               f"{type_}", instance=self.instance_name)
            out.append(v.vr)
        return out

    def set_real_vr(self, vrs: Sequence[int], values: Iterable[float]) -> None:
        """fmi2SetReal by value references."""
        if len(vrs) > 32:   # a block (coupled inputs): reuse its reference array
            refs = self._refs(vrs)
            vals = np.ascontiguousarray(values, dtype=float)
            if not vals.flags.writeable:         # (ctypes views writable buffers only)
                vals = vals.copy()
            self._call("fmi2SetReal", self._fmu.fmi2SetReal, self._fmu.component, refs,
                       len(vrs), _doubles(vals))
            return
        self._call("fmi2SetReal", self._fmu.setReal, list(vrs), [float(x) for x in values])

    def _refs(self, vrs: Sequence[int]) -> Any:
        """A cached ctypes array of value references: found by the identity of ``vrs`` when
        the caller passes the same (unchanged) sequence again, as the master does for its
        blocks, else by its values."""
        hit = self._by_id.get(id(vrs))
        if hit is not None and hit[0] is vrs:
            return hit[1]
        key = tuple(vrs)
        refs = self._blocks.get(key)
        if refs is None:
            if len(self._blocks) >= 32:
                self._blocks.clear()
                self._by_id.clear()
            refs = self._blocks[key] = (ctypes.c_uint * len(key))(*key)
        if isinstance(vrs, tuple):              # immutable: safe to find by identity
            if len(self._by_id) >= 64:           # callers that make a new tuple each time
                self._by_id.clear()
            self._by_id[id(vrs)] = (vrs, refs)
        return refs

    def get_real_vr(self, vrs: Sequence[int]) -> np.ndarray:
        """fmi2GetReal by value references, as a float array of shape (len(vrs),)."""
        if len(vrs) > 32:   # a block (coupled outputs, partials): reuse its reference array
            refs = self._refs(vrs)
            out = np.empty(len(vrs))
            self._call("fmi2GetReal", self._fmu.fmi2GetReal, self._fmu.component, refs,
                       len(vrs), _doubles(out))
            return out
        return np.array(self._call("fmi2GetReal", self._fmu.getReal, list(vrs)), dtype=float)

    def _converted(self, names: str | Sequence[str], values: Any, kind: str) -> list[Any]:
        """``values`` as the FMI type ``kind`` takes them; FMIError naming the variable, the
        value and what is allowed for anything that would be converted silently or wrongly
        (a float for an Integer, a number out of fmi2Integer's 32 bits — ctypes would wrap
        it —, "false" for a Boolean, a NUL character that would cut a String)."""
        vals = _values(names, values)
        keys = [names] * len(vals) if isinstance(names, str) else list(names)
        if len(keys) != len(vals):
            raise FMIError(f"{self.instance_name}: {len(keys)} names but {len(vals)} values",
                           instance=self.instance_name)
        out = []
        for name, x in zip(keys, vals):
            try:
                out.append(_convert(kind, x))
            except (TypeError, ValueError, OverflowError) as exc:
                raise FMIError(f"{self.instance_name}: '{name}' is {kind}; cannot set it to "
                               f"{x!r} ({exc})", instance=self.instance_name) from None
        return out

    def set_real(self, names: str | Sequence[str], values: Iterable[float] | float) -> None:
        """Set Real variables by name (one name and a scalar, or sequences of equal length)."""
        self.set_real_vr(self._vrs(names, "Real"), self._converted(names, values, "Real"))

    def get_real(self, names: str | Sequence[str]) -> np.ndarray:
        """Real values by name, shape (n,) (n = 1 for a single name)."""
        return self.get_real_vr(self._vrs(names, "Real"))

    def set_integer(self, names: str | Sequence[str], values: Iterable[int] | int) -> None:
        self._call("fmi2SetInteger", self._fmu.setInteger, self._vrs(names, "Integer"),
                   self._converted(names, values, "Integer"))

    def get_integer(self, names: str | Sequence[str]) -> list[int]:
        return self._call("fmi2GetInteger", self._fmu.getInteger, self._vrs(names, "Integer"))

    def set_boolean(self, names: str | Sequence[str], values: Iterable[bool] | bool) -> None:
        self._call("fmi2SetBoolean", self._fmu.setBoolean, self._vrs(names, "Boolean"),
                   self._converted(names, values, "Boolean"))

    def get_boolean(self, names: str | Sequence[str]) -> list[bool]:
        vals = self._call("fmi2GetBoolean", self._fmu.getBoolean, self._vrs(names, "Boolean"))
        return [bool(x) for x in vals]

    def set_string(self, names: str | Sequence[str], values: Iterable[str] | str) -> None:
        self._call("fmi2SetString", self._fmu.setString, self._vrs(names, "String"),
                   self._converted(names, values, "String"))

    def get_string(self, names: str | Sequence[str]) -> list[str]:
        vals = self._call("fmi2GetString", self._fmu.getString, self._vrs(names, "String"))
        return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in vals]

    def set_values(self, values: Mapping[str, Any], *, check_settable: bool = True) -> None:
        """Set variables of any type by name, converting each value to the declared type.

        With ``check_settable`` only parameters, inputs and variables with ``initial`` exact
        or approx (and not constant) are accepted; others raise FMIError.
        """
        setters: dict[str, Callable[[str, Any], None]] = {
            "Real": self.set_real, "Integer": self.set_integer, "Enumeration": self.set_integer,
            "Boolean": self.set_boolean, "String": self.set_string}
        for name, value in values.items():
            v = self.variable(name)
            if check_settable and not (
                    v.causality in _SETTABLE_CAUSALITIES
                    or (v.initial in ("exact", "approx") and v.variability != "constant")):
                raise FMIError(f"{self.instance_name}: '{name}' cannot be set (causality "
                               f"{v.causality}, variability {v.variability})",
                               instance=self.instance_name)
            setters[v.type](name, value)

    # -- life cycle ------------------------------------------------------------------------

    def setup(self, t0: float = 0.0, parameters: Mapping[str, Any] | None = None, *,
              t_stop: float | None = None, tolerance: float | None = None,
              initialize: bool = True) -> None:
        """setupExperiment(t0, t_stop), set ``parameters``, enterInitializationMode.

        With ``initialize=True`` also exitInitializationMode (step mode). With ``False`` the
        caller can set inputs consistent with the other FMUs, then ``exit_initialization()``.
        """
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, tolerance=tolerance,
                   startTime=float(t0), stopTime=t_stop)
        self.time = float(t0)
        if parameters:
            self.set_values(parameters)
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        self._phase = "initialization"
        if initialize:
            self.exit_initialization()

    def exit_initialization(self) -> None:
        """fmi2ExitInitializationMode: leave initialization mode, ready for do_step."""
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)
        self._phase = "step"

    def do_step(self, t: float, H: float) -> None:
        """fmi2DoStep(t, H): advance from t to t + H (s). Inputs set before are at t + H.

        Raises FMIError (with the FMU's logged reason) on status discard, error or fatal.
        """
        from fmpy.fmi2 import fmi2False

        self._call("fmi2DoStep", self._fmu.fmi2DoStep, self._fmu.component, float(t),
                   float(H), fmi2False)
        self.time = float(t) + float(H)

    def _need(self, flag: bool, what: str) -> None:
        if not flag:
            raise FMIError(f"{self.instance_name} ({self.path.name}) cannot {what} "
                           f"(capability flag false in modelDescription.xml)",
                           instance=self.instance_name)

    def get_state(self) -> Any:
        """fmi2GetFMUstate: an opaque handle to a copy of the current state."""
        self._need(self.info.can_get_set_state, "get/set its FMU state")
        state = self._call("fmi2GetFMUstate", self._fmu.getFMUstate)
        self._state_times[int(state.value or 0)] = self.time
        return state

    def set_state(self, state: Any) -> None:
        """fmi2SetFMUstate: restore a state taken with ``get_state`` (or deserialized)."""
        self._need(self.info.can_get_set_state, "get/set its FMU state")
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, state)
        self.time = self._state_times.get(int(state.value or 0), self.time)
        if self._phase == "error":       # FMI 2.0 §2.1.3: a saved state continues the run
            self._phase = self._before_error

    def free_state(self, state: Any) -> None:
        """fmi2FreeFMUstate."""
        self._state_times.pop(int(state.value or 0), None)
        self._call("fmi2FreeFMUstate", self._fmu.freeFMUstate, state)

    def serialize_state(self, state: Any = None) -> bytes:
        """fmi2SerializeFMUstate of ``state`` (default: the current state) as bytes."""
        self._need(self.info.can_serialize_state, "serialize its FMU state")
        if state is not None:
            return self._call("fmi2SerializeFMUstate", self._fmu.serializeFMUstate, state)
        tmp = self.get_state()
        try:
            return self._call("fmi2SerializeFMUstate", self._fmu.serializeFMUstate, tmp)
        finally:
            self.free_state(tmp)

    def deserialize_state(self, data: bytes, time: float | None = None) -> Any:
        """fmi2DeSerializeFMUstate: a new state handle (pass it to ``set_state``).

        ``time`` (s) is the communication point the state belongs to; ``set_state`` of the
        handle then sets ``self.time`` to it (bytes carry no time; without it ``time`` is
        left as is).
        """
        self._need(self.info.can_serialize_state, "serialize its FMU state")
        state = self._call("fmi2DeSerializeFMUstate", self._fmu.deSerializeFMUstate, data)
        if time is not None:
            self._state_times[int(state.value or 0)] = float(time)
        return state

    def terminate(self) -> None:
        """fmi2Terminate (once; a no-op after an error or fatal status, or when not set up)."""
        if self._phase in ("initialization", "step"):
            self._phase = "terminated"
            self._call("fmi2Terminate", self._fmu.terminate)

    def free(self) -> None:
        """fmi2FreeInstance and remove the extracted files (idempotent).

        After a fatal status FMI 2.0 allows no further call, so the instance is then left
        allocated (pythonfmu would release its Python object a second time).
        """
        if self._fmu is not None and self._phase not in ("freed", "fatal-left"):
            fatal = self._phase == "fatal"
            self._phase = "fatal-left" if fatal else "freed"
            try:
                if not fatal:
                    self._fmu.freeInstance()
            finally:
                _LIVE.pop(self._id, None)
                self._cleanup_dir()

    def _cleanup_dir(self) -> None:
        if self._own_dir is not None:
            shutil.rmtree(self._own_dir, ignore_errors=True)
            self._own_dir = None

    def __enter__(self) -> Slave:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.terminate()
        finally:
            self.free()

    def __repr__(self) -> str:
        return f"Slave({self.instance_name!r}, {str(self.path)!r}, t={self.time:g})"


def load_slave(path: str | Path, instance_name: str | None = None, *,
               unzip_dir: str | Path | None = None, logging_on: bool = True,
               log_limit: int = 1000) -> Slave:
    """Extract, load and instantiate an FMI 2.0 co-simulation FMU.

    ``instance_name`` defaults to the model identifier. ``unzip_dir`` (default: a private
    temporary folder removed by ``free``) is where the archive is extracted; a folder path is
    used as an already extracted FMU. Raises :class:`FMIError` with a clear message for a
    missing file, a wrong FMI version or kind, a missing platform binary or a failing
    fmi2Instantiate.
    """
    if instance_name is None:
        instance_name = read_model(path).model_identifier
    return Slave(path, instance_name, unzip_dir=unzip_dir, logging_on=logging_on,
                 log_limit=log_limit)
