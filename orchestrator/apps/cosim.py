"""``ttbi cosim``: the train–track–bridge system as a co-simulation of Vehicle.fmu and
TrackBridge.fmu (FMI 2.0) with one coupling scheme of the master (:mod:`orchestrator.master`).

    summary = run_cosim("scenarios/quick.toml", ["simulation.duration=0.1"],
                        "iterative:iqn-ils", out_dir="out/cosim")

A run (docs/architecture.md, "The train co-simulation"): the scenario with its ``--set``
overrides becomes the FMUs' scenario text (the FMUs are built or reused from the cache for
it); the two FMUs are connected by name; both start from the coupled static equilibrium
(:func:`coupled_static_inputs`, the initial state of the monolithic solver); the master runs
and every macro step is streamed to ``results.h5`` (and ``results.csv`` with
``output.csv``); ``summary.json`` and the plots of ``ttbi run`` follow. The results have the
channels of ``ttbi run`` with the same names, followed by ``coupling_iterations`` and
``coupling_residual``; rows are at ``t = k·H``.

Errors: bad input raises :class:`CosimError` before any FMU steps; a run that fails keeps
the rows computed so far, writes ``summary.json`` with ``completed = false``, ``status`` and
``error``, and raises :class:`CosimRunError` unless ``check=False``.
"""

from __future__ import annotations

import math
import re
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, RunError, ScenarioError
from ..fmi import FMIError, fmi_name, load_slave, model_unit, read_model
from ..fmi.archive import extracted
from ..fmu_build import connections, ensure_fmus
from ..fmu_build.build import read_fmu_build_info, stop_time
from ..fmu_runtime.affine import MONITOR_TIME
from ..io.results import record_plots
from ..io.toml_writer import dumps_toml
from ..master import (
    Diverged,
    Master,
    MasterError,
    NonConvergenceError,
    SchemeError,
    SchemeSpec,
    group_of,
    resolve_order,
    scheme_grammar,
    split_name,
)
from ..master import check_macro_step as _check_macro_step
from ..scenario import apply_overrides, read_toml, validate
from ..solvers import interrupts
from ..solvers.common import result_writer
from ..solvers.resolution import scenario_warnings

#: component names of the coupled system (as in the SSP file)
VEHICLE, TRACK = "vehicle", "track_bridge"
#: FMU file of each component
FMU_FILES = {VEHICLE: "Vehicle.fmu", TRACK: "TrackBridge.fmu"}
#: columns appended to the monitor channels in the results
EXTRA_CHANNELS = (("coupling_iterations", "-", "FMU sweeps of the macro step"),
                  ("coupling_residual", "-", "relative interface residual of the accepted "
                                                 "sweep"))
DEFAULT_SCHEME = "iterative:jacobian:reverse"
#: the FMUs' coupling interfaces (docs/coupling.md): the affine model of the coming step
#: (exact for any master at H = dt; the explicit schemes' default) or the end-of-step rail
#: state (for iterating masters: the iterative schemes' default)
INTERFACES = ("affine", "rail")


class CosimError(InputError):
    """A co-simulation that cannot start: bad scenario, scheme, macro step or FMU file."""


class ContactLost(Diverged):
    """Every wheel of a car has lost contact (the monolithic solver stops there too): the
    run is "unstable"."""


class CosimRunError(RunError):
    """A co-simulation that started but did not finish as a stable run.

    ``summary`` is what ``summary.json`` holds (``status``: "unstable", "not-converged",
    "failed" or "interrupted"); ``out`` the output folder with the rows computed so far.
    """

    def __init__(self, message: str, summary: dict[str, Any], out: Path) -> None:
        super().__init__(message)
        self.summary, self.out = summary, out


# ---------------------------------------------------------------------------- names
def monitor_channels(fmus: Mapping[str, Path]) -> list[tuple[str, str, str, str]]:
    """(channel, ``fmu.variable``, unit, description) of the monitors, in ``ttbi run`` order:
    track–bridge monitors, then vehicle monitors, from each FMU's ``build.json`` (the
    model's own channel list)."""
    out = []
    for comp in (TRACK, VEHICLE):
        info = read_model(fmus[comp])
        meta = read_fmu_build_info(fmus[comp])
        if meta is None:
            raise CosimError(f"{fmus[comp]} is not an FMU of this project (no build.json in "
                             "its resources): build it with ttbi build-fmus")
        for name, unit, desc in meta["monitors"]:
            var = fmi_name(name)
            if var not in info.variables:
                raise CosimError(f"{fmus[comp]}: monitor {name} has no FMU variable {var}")
            out.append((name, f"{comp}.{var}", unit or model_unit(info.variables[var].unit),
                        desc))
    return out


# ---------------------------------------------------------------------------- scenario
def effective_scenario(scenario_path: str | Path, overrides: Sequence[str] = ()) -> tuple[
        str, dict[str, Any], dict[str, dict[str, Any]]]:
    """(TOML text, raw dict, validated sections) of a scenario file with ``--set`` overrides.

    Without overrides the text is the file's own (so the FMUs are those ``ttbi build-fmus
    --scenario FILE`` builds); with overrides it is the overridden raw scenario written by
    :func:`dumps_toml`. Raises :class:`~orchestrator.errors.ScenarioError`.
    """
    path = Path(scenario_path)
    raw = apply_overrides(read_toml(path), overrides)
    try:
        sections = validate(raw)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}", exc.key) from exc
    if not overrides:
        return path.read_text(encoding="utf-8"), raw, sections
    head = f"{path.name} with " + " ".join(f"--set {o}" for o in overrides)
    return dumps_toml(raw, header=head), raw, sections


def train_stop_time(sections: Mapping[str, Any]) -> float:
    """End time (s) of the run, a multiple of dt: the FMUs' stop time for this train."""
    from fmu_vehicle import make_vehicle

    vehicle = make_vehicle(dict(sections))
    return float(stop_time(dict(sections), np.asarray(vehicle.contact_x(0.0), float)))


def split_interface(scheme: str) -> tuple[str, str | None]:
    """``"jacobi@rail"`` → ("jacobi", "rail"); no ``@``: (scheme, None)."""
    base, sep, interface = str(scheme).partition("@")
    if not sep:
        return base, None
    interface = interface.strip().lower()
    if interface not in INTERFACES:
        raise CosimError(f"'{scheme}': interface '{interface}' unknown; after @ give one of "
                         f"{', '.join(INTERFACES)}")
    return base.strip(), interface


def interface_of(spec: SchemeSpec, interface: str | None, k: int = 1) -> str:
    """The FMU interface a scheme runs on at H = k·dt: the one given, else affine for the
    explicit schemes at H = dt (exact) and rail otherwise (the iterative schemes, and the
    explicit ones at H > dt, where the affine interface is not offered)."""
    return interface or ("affine" if not spec.iterative and k == 1 else "rail")


def check_scheme(scheme: str, components: Sequence[str] = (VEHICLE, TRACK)) -> SchemeSpec:
    """The parsed scheme (a :class:`~orchestrator.master.SchemeError`, i.e. bad input, when
    unknown or when its FMU order is not a permutation of ``components``)."""
    spec = SchemeSpec.parse(scheme)
    try:
        resolve_order(spec.order, list(components))
    except SchemeError as exc:      # a misspelt method reads as an FMU order
        raise SchemeError(f"'{scheme}': {exc} (known: {scheme_grammar()})") from exc
    return spec


def scheme_with_relax(scheme: str, relax: str | None) -> str:
    """``--scheme iterative --relax aitken`` → ``iterative:aitken`` (only with the bare
    iterative scheme)."""
    if not relax:
        return scheme
    if scheme.strip().lower() != "iterative":
        raise CosimError(f"--relax {relax}: give it with --scheme iterative (got --scheme "
                         f"{scheme}; or write the method into the scheme)")
    return f"iterative:{relax}"


def check_macro_step(H: float, dt: float) -> int:
    """Number of internal steps k = H / dt; bad input unless H = k·dt, k ≥ 1."""
    _check_macro_step(float(H), {"the FMUs": float(dt)})
    return int(round(H / dt))


def warm_kernels(paths: Mapping[str, Path], dt: float) -> None:
    """Instantiate each FMU alone and make one step, so that numba compiles the bundle's
    kernels into their stable per-user cache (:mod:`orchestrator.fmu_runtime.compiled`)
    now, once, and not in every co-simulation process that starts next (``ttbi compare
    --jobs`` runs this beside the monolithic reference). Best effort: the runs report any
    problem of an FMU themselves."""
    for name, path in paths.items():
        try:
            slave = load_slave(extracted(path), name)
        except (FMIError, OSError, RuntimeError):
            continue
        try:
            slave.setup(0.0, None, t_stop=None, initialize=False)
            slave.exit_initialization()
            slave.do_step(0.0, dt)
            slave.terminate()
        except (FMIError, OSError, RuntimeError):
            pass
        finally:
            slave.free()


def resolve_fmus(text: str, fmus: str | Path | Mapping[str, str | Path] | None,
                 fmu_cache: str | Path | None, log: Callable[[str], None] | None,
                 interface: str = "rail") -> tuple[dict[str, Path], bool]:
    """Component → FMU path, and whether the FMUs were built for this very scenario text.

    ``fmus`` None: built or reused by :func:`orchestrator.fmu_build.ensure_fmus` (cache
    ``fmu_cache``; for the ``interface`` "affine" with the affine interface, for "rail" with
    the partial derivatives of ``iterative:jacobian``); a folder: its Vehicle.fmu and
    TrackBridge.fmu; a mapping: component or model identifier → path. A missing file is a
    :class:`CosimError`; a failed build raises :class:`orchestrator.fmu_build.FmuBuildError`.
    """
    if fmus is None:
        affine = interface == "affine"
        built = ensure_fmus(text, fmu_cache, partials=not affine, affine=affine,
                            log=log)                                   # or FmuBuildError
        missing = [f for f in ("Vehicle", "TrackBridge") if f not in built]
        if missing:
            raise CosimError("co-simulation needs a vehicle train (train.model = 'multibody', "
                             "'sprung_mass' or 'moving_mass') on a track–bridge; this scenario "
                             f"gives no {' and no '.join(missing)} FMU")
        return {VEHICLE: built["Vehicle"], TRACK: built["TrackBridge"]}, True
    if isinstance(fmus, Mapping):
        alias = {"Vehicle": VEHICLE, "TrackBridge": TRACK}
        paths = {alias.get(k, k): Path(v) for k, v in fmus.items()}
    else:
        paths = {c: Path(fmus) / f for c, f in FMU_FILES.items()}
    for comp in (VEHICLE, TRACK):
        p = paths.get(comp)
        if p is None or not p.is_file():
            raise CosimError(f"FMU file not found: {p if p is not None else FMU_FILES[comp]} "
                             f"({comp}); build the FMUs with `ttbi build-fmus --scenario FILE "
                             "--out DIR`, or leave out --fmus to build them for the scenario")
    return {VEHICLE: paths[VEHICLE], TRACK: paths[TRACK]}, False


# ---------------------------------------------------------------------------- initialization
def coupled_static_inputs(fmus: Mapping[str, Path], conns: Sequence[tuple[str, str]],
                          parameters: Mapping[str, Mapping[str, Any]] | None = None, *,
                          rtol: float = 1e-13, max_sweeps: int = 200) -> tuple[
        dict[str, dict[str, float]], int, float]:
    """Input values of the coupled static equilibrium, found in initialization mode.

    Both FMUs are instantiated and set up (``parameters``) without leaving initialization
    mode; Gauss–Seidel sweeps vehicle → track–bridge → vehicle (set forces and positions,
    get the rail state, set it, get the forces) run until the largest change of a coupled
    value, relative to the largest |value| of its group (:func:`orchestrator.master.group_of`),
    is below ``rtol`` or stops decreasing (roundoff; measured contraction 0.08 per sweep).
    Returns ({component: {input: value}}, sweeps, last relative change); the instances are
    freed.
    """
    slaves = {}
    try:
        for comp in (VEHICLE, TRACK):
            slaves[comp] = load_slave(extracted(fmus[comp]), f"{comp}_static")
            slaves[comp].setup(0.0, (parameters or {}).get(comp), initialize=False)
        links = [(split_name(s), split_name(d)) for s, d in conns
                 if not split_name(s)[1].startswith("affine.")]
        v2t = [(s[1], d[1]) for s, d in links if s[0] == VEHICLE]
        t2v = [(s[1], d[1]) for s, d in links if s[0] == TRACK]
        groups_v = np.array([group_of(f"{VEHICLE}.{s}") for s, _ in v2t])
        groups_t = np.array([group_of(f"{TRACK}.{s}") for s, _ in t2v])
        V, T = slaves[VEHICLE], slaves[TRACK]

        def rel_change(new: np.ndarray, old: np.ndarray, groups: np.ndarray) -> float:
            worst = 0.0
            for g in set(groups.tolist()):
                m = groups == g
                scale = float(np.max(np.abs(new[m])))
                if scale > 0.0:
                    worst = max(worst, float(np.max(np.abs(new[m] - old[m]))) / scale)
            return worst

        F = V.get_real([s for s, _ in v2t])
        r = None
        best, stalled, change, sweeps = math.inf, 0, math.inf, 0
        for _ in range(max_sweeps):
            sweeps += 1
            T.set_real([d for _, d in v2t], F)
            r_new = T.get_real([s for s, _ in t2v])
            V.set_real([d for _, d in t2v], r_new)
            F_new = V.get_real([s for s, _ in v2t])
            change = rel_change(F_new, F, groups_v)
            if r is not None:
                change = max(change, rel_change(r_new, r, groups_t))
            F, r = F_new, r_new
            if not (np.isfinite(F).all() and np.isfinite(r).all()):
                raise CosimError("the static equilibrium of train and track–bridge is not "
                                 "finite (check the scenario)")
            if change <= rtol:
                break
            stalled = stalled + 1 if change >= 0.5 * best else 0
            best = min(best, change)
            if stalled >= 4:
                break
        T.set_real([d for _, d in v2t], F)
        r = T.get_real([s for s, _ in t2v])
        start = {VEHICLE: {d: float(x) for (_, d), x in zip(t2v, r)},
                 TRACK: {d: float(x) for (_, d), x in zip(v2t, F)}}
        if change > 1e-8:
            raise CosimError(f"the coupled static equilibrium did not converge in {sweeps} sweeps "
                             f"(relative change {change:.3g})")
        return start, sweeps, change
    finally:
        for s in slaves.values():
            s.free()


# ---------------------------------------------------------------------------- the run
def default_floors(sections: Mapping[str, Any]) -> dict[str, float]:
    """Absolute floors of the residual scales per connection group (units of the group).

    The master scales each group by its largest |value|; the lateral groups (Fy, rail_y,
    rail_vy, rail_phi) can be tiny or zero on a straight track, where a relative residual
    of roundoff would keep a tight ``tol`` out of reach. Floors: forces 1e-3 of the static
    wheel load (N), rail displacements 1e-9 m, velocities 1e-7 m/s, roll 1e-9 rad.
    """
    from fmu_vehicle import make_vehicle

    P0 = float(make_vehicle(dict(sections)).static_wheel_load)
    return {f"{VEHICLE}:Fz": 1e-3 * P0, f"{VEHICLE}:Fy": 1e-3 * P0,
            f"{TRACK}:rail_z": 1e-9, f"{TRACK}:rail_y": 1e-9,
            f"{TRACK}:rail_vz": 1e-7, f"{TRACK}:rail_vy": 1e-7, f"{TRACK}:rail_phi": 1e-9}


@interrupts.deferring
def run_cosim(scenario_path: str | Path, overrides: Sequence[str] = (),
              scheme: str = "iterative:jacobian:reverse", *, H: float | None = None,
              tol: float = 1e-8, max_iter: int = 50, extrapolation: int = 1,
              on_nonconvergence: str = "stop",
              out_dir: str | Path | None = None, fmus: str | Path | Mapping | None = None,
              fmu_cache: str | Path | None = None, floors: Mapping[str, float] | None = None,
              plots: bool | None = None, check: bool = True,
              log: Callable[[str], None] | None = None,
              step_hook: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Co-simulate a scenario; writes results.h5, channels.json, summary.json and plots.

    ``scenario_path`` TOML file, ``overrides`` ``--set`` strings (``section.key=value``);
    ``scheme`` a coupling scheme string (:class:`orchestrator.master.SchemeSpec`);
    ``H`` macro step (s, default the FMUs' dt; must be k·dt); ``tol`` relative interface
    residual of the iterative schemes; ``max_iter`` sweeps per macro step; ``extrapolation``
    order 0/1/2 of the predicted inputs; ``on_nonconvergence`` "stop" or "warn";
    ``out_dir`` (default ``out/<scenario stem>_cosim``); ``fmus`` prebuilt FMUs (folder or
    mapping; default: built for the scenario); ``fmu_cache`` build cache folder; ``floors``
    residual-scale floors per group (default :func:`default_floors`); ``plots`` (default
    ``output.plots``); ``check`` raise :class:`CosimRunError` when the run is not stable;
    ``step_hook(n)`` is called after macro step n has been recorded (benchmarks time another
    solver in step with the co-simulation).

    Returns the summary dict (also in ``summary.json``): ``method`` "cosim", ``scheme``,
    ``H``, ``dt``, ``tol``, ``status`` ("stable", "unstable", "not-converged", "failed",
    "interrupted"), ``mean_iterations``, ``max_iterations``, ``loop_time_s`` (s, stepping),
    ``init_time_s``, ``static_init_time_s``, ``fmu_time_s`` (build or cache look-up),
    ``time_per_step_s``, ``peaks``… Raises :class:`CosimError` for bad input,
    :class:`~orchestrator.errors.ScenarioError` for a bad scenario,
    :class:`~orchestrator.fmu_build.FmuBuildError` when the FMUs cannot be built.
    """
    t_all = time.perf_counter()
    base_scheme, iface = split_interface(scheme)
    spec = check_scheme(base_scheme)
    if on_nonconvergence not in ("stop", "warn"):
        raise CosimError(f"on_nonconvergence must be 'stop' or 'warn', not "
                         f"'{on_nonconvergence}'")
    if extrapolation not in (0, 1, 2):
        raise CosimError(f"extrapolation order must be 0, 1 or 2, not {extrapolation}")
    if spec.iterative and not (tol > 0 and max_iter >= 1):
        raise CosimError(f"need tol > 0 and max_iter ≥ 1 (got {tol}, {max_iter})")
    text, _raw, sc = effective_scenario(scenario_path, overrides)
    notes = scenario_warnings(sc)            # dt against the frequencies of interest
    dt = float(sc["simulation"]["dt"])
    H = dt if H is None else float(H)
    k_sub = check_macro_step(H, dt)
    interface = interface_of(spec, iface, k_sub)
    if interface == "affine":
        if k_sub != 1:
            raise CosimError(f"the affine interface couples at H = dt = {dt:g} s only (asked "
                             f"H = {k_sub} dt): use an iterative scheme (rail interface) for "
                             "H = k·dt, or '@rail' for the explicit one")
        extrapolation = 0          # the model's inputs are the partner's last outputs
    out = Path(out_dir) if out_dir is not None else \
        Path("out") / f"{Path(scenario_path).stem}_cosim"

    t0 = time.perf_counter()
    paths, own_build = resolve_fmus(text, fmus, fmu_cache, log, interface)
    fmu_time = time.perf_counter() - t0
    try:
        infos = {c: read_model(p) for c, p in paths.items()}
    except FMIError as exc:
        raise CosimError(str(exc)) from exc
    for c, info in infos.items():
        if info.default_step is not None and abs(info.default_step - dt) > 1e-9 * dt:
            raise CosimError(f"{paths[c]} was built for dt = {info.default_step:g} s, the "
                             f"scenario has simulation.dt = {dt:g} s: rebuild the FMUs for "
                             "this scenario (leave out --fmus)")
    conns = [(f"{s}.{v}", f"{d}.{v}") for s, v, d in connections(infos[VEHICLE], infos[TRACK])]
    has_affine = all("coupling" in infos[c].variables for c in (VEHICLE, TRACK))
    if interface == "affine" and not has_affine:
        raise CosimError(f"{paths[VEHICLE]} / {paths[TRACK]} have no affine interface: build "
                         "them with `ttbi build-fmus` (affine by default), or run the scheme "
                         "on the rail interface ('@rail')")
    if not has_affine:
        conns = [c for c in conns if not split_name(c[0])[1].startswith("affine.")]
    parameters: dict[str, dict[str, Any]] = {VEHICLE: {}, TRACK: {}}
    if not own_build:   # prebuilt FMUs: run the effective scenario, not the one they hold
        parameters = {VEHICLE: {"scenario": text}, TRACK: {"scenario": text}}
    if has_affine:
        for c in (VEHICLE, TRACK):
            parameters[c]["coupling"] = interface
    channels = monitor_channels(paths)
    t_stop = train_stop_time(sc)
    floors = dict(default_floors(sc) if floors is None else floors)

    t0 = time.perf_counter()
    try:
        start, static_sweeps, static_change = coupled_static_inputs(paths, conns, parameters)
    except FMIError as exc:
        raise CosimError(f"the FMUs cannot be initialized: {exc}") from exc
    static_time = time.perf_counter() - t0
    interrupts.check()
    params = {c: {**parameters[c], **start[c]} for c in (VEHICLE, TRACK)}
    record = [c[1] for c in channels]
    if interface == "affine":       # the time the track's monitors belong to
        record.append(f"{TRACK}.{MONITOR_TIME}")
    try:
        master = Master({VEHICLE: paths[VEHICLE], TRACK: paths[TRACK]}, conns, params, H=H,
                        t_stop=t_stop, record=record, floors=floors)
    except MasterError as exc:
        raise CosimError(str(exc)) from exc

    names = [c[0] for c in channels] + [e[0] for e in EXTRA_CHANNELS]
    units = [c[2] for c in channels] + [e[1] for e in EXTRA_CHANNELS]
    desc = [c[3] for c in channels] + [e[2] for e in EXTRA_CHANNELS]
    every = int(sc["output"]["every"])
    n_steps = master.n_steps
    facts: dict[str, Any] = {
        "scenario": str(scenario_path), "overrides": list(overrides), "method": "cosim",
        "scheme": str(spec), "H": H, "H_over_dt": k_sub, "dt": dt, "macro_steps": n_steps,
        "steps": n_steps * k_sub, "duration": n_steps * H, "tol": tol, "max_iter": max_iter,
        "extrapolation": extrapolation, "on_nonconvergence": on_nonconvergence,
        "interface": interface,
        "fmus": {c: str(p) for c, p in paths.items()}, "fmu_time_s": fmu_time,
        "static_init_time_s": static_time, "static_sweeps": static_sweeps,
        "static_change": static_change, "floors": floors,
        "truncation": dict(sc["truncation"]),
    }
    fz_cols = [i for i, c in enumerate(channels)
               if re.fullmatch(r"wheelset\d+\.(left|right)\.Fz", c[0])]
    writer = result_writer(sc, out, names, units, desc, method="cosim",
                           scenario_path=str(scenario_path), overrides=list(overrides),
                           scheme=str(spec), H=H, tol=tol, extrapolation=extrapolation)
    n_mon = len(channels)
    track_cols = np.array([c[1].startswith(f"{TRACK}.") for c in channels])
    pending: list[tuple[float, np.ndarray, Any]] = []

    def write(t: float, row: np.ndarray, info: Any) -> None:
        if info.n % every == 0 or info.n == n_steps:
            writer.write(t, np.concatenate([row[:n_mon], [info.iterations, info.residual]]))

    def callback(t: float, row: np.ndarray, info: Any) -> None:
        if len(fz_cols) >= 8:             # as MonolithicSolver._check_contact
            lifted = (row[fz_cols] <= 0.0).reshape(-1, 8).all(axis=1)
            if lifted.any():
                raise ContactLost(f"t = {t:.6g} s: every wheel of car "
                                  f"{int(np.flatnonzero(lifted)[0]) + 1} has lost contact "
                                  "with the rails (derailment or a diverging run)")
        interrupts.check()
        if interface != "affine":
            write(t, row, info)
        elif abs(row[n_mon] - t) <= 1e-6 * dt:    # the track's monitors are of this time
            write(t, row, info)
        else:          # of the previous point (forces arrived late): complete that row
            if pending:
                t0_, row0, info0 = pending.pop()
                row0[:n_mon][track_cols] = row[:n_mon][track_cols]
                write(t0_, row0, info0)
            pending.append((t, row.copy(), info))
        if step_hook is not None and info.n > 0:
            step_hook(info.n)

    def flush() -> None:
        """The last point's track monitors never become exact (the forces of that point
        would arrive with a next step): its row is left out."""
        if pending:
            pending.clear()
            facts["last_point_dropped"] = ("affine interface with late forces: the track's "
                                           "monitors of the last point are not known")

    result = None
    error: BaseException | None = None
    try:
        result = master.run(spec, tol=tol, max_iter=max_iter, extrapolation=extrapolation,
                            on_nonconvergence=on_nonconvergence, callback=callback)
    except MasterError as exc:
        flush()
        writer.close(completed=False, error=str(exc), status="failed", **facts)
        raise CosimError(str(exc)) from exc
    except (NonConvergenceError, FMIError, KeyboardInterrupt) as exc:
        error = exc
        result = getattr(exc, "result", None)
    except Exception as exc:
        flush()
        writer.close(completed=False, error=f"{type(exc).__name__}: {exc}", status="failed",
                     **facts)
        raise
    flush()
    facts.update(_result_facts(result, error))
    facts["warnings"] = notes + list(facts.get("warnings") or [])
    facts["total_time_s"] = time.perf_counter() - t_all
    finished = facts["status"] == "stable"
    if not finished:
        facts["error"] = facts["message"]
    summary = writer.close(completed=finished, **facts)
    if (sc["output"]["plots"] if plots is None else plots) and writer.rows > 1:
        summary["plots"] = record_plots(out, _plots(out))
    if isinstance(error, KeyboardInterrupt):
        raise error
    if check and not finished:
        raise CosimRunError(f"{facts['status']}: {facts['message']}", summary, out)
    return summary


def _result_facts(result: Any, error: BaseException | None) -> dict[str, Any]:
    """Summary facts of a (possibly partial) MasterResult."""
    if result is None:
        msg = str(error) if error is not None else "no result"
        return {"status": "failed", "message": msg, "mean_iterations": None,
                "max_iterations": None, "loop_time_s": 0.0, "init_time_s": 0.0,
                "time_per_step_s": None, "steps_done": 0}
    s = result.summary()
    done = int(result.iterations.size)
    return {"status": result.status, "message": result.message or (str(error) if error else ""),
            "order": s["order"], "mean_iterations": s["mean_iterations"],
            "max_iterations": s["max_iterations"], "max_residual": s["max_residual"],
            "not_converged_steps": s["not_converged_steps"], "steps_done": done,
            "t_end": s["t_end"], "loop_time_s": s["wall_time"], "init_time_s": s["init_time"],
            "time_per_step_s": s["wall_time"] / done if done else None,
            "warnings": s["warnings"]}


def _plots(out: Path) -> list[str]:
    from ..io.plots import plot_histories, plot_vehicle

    made = []
    for f in (plot_histories, plot_vehicle):
        try:
            p = f(out)
        except (ValueError, KeyError, IndexError, OSError) as exc:  # few rows, a full disk
            warnings.warn(f"plot {f.__name__} skipped: {exc}", RuntimeWarning, stacklevel=2)
            continue
        if p is not None:
            made.append(str(p))
    return made


# ---------------------------------------------------------------------------- command line

def print_cosim_summary(summary: dict[str, Any], out: Path) -> None:
    """The headline of a co-simulation run on stdout."""
    print(f"{'channel':<28} {'peak |value|':>14} {'unit':<7} {'at t (s)':>9}")
    print("-" * 62)
    shown = [n for n in summary["peaks"] if not n.startswith("coupling_")]
    if len(shown) > 40:
        shown = [n for n in shown if ".body." in n or n.startswith("wheelset1.")
                 or n.startswith("bridge.")]
    for name in shown:
        p = summary["peaks"][name]
        print(f"{name:<28} {p['abs_max']:>14.6g} {p['unit']:<7} {p['time']:>9.4f}")
    print("-" * 62)
    per = summary.get("time_per_step_s")
    print(f"{summary['scheme']}, H = {summary['H']:g} s ({summary['H_over_dt']} × dt), "
          f"{summary.get('steps_done', 0)} macro steps, iterations per step mean "
          f"{summary.get('mean_iterations') or 0:.2f} max {summary.get('max_iterations') or 0}")
    print(f"status {summary['status']}; wall time {summary['loop_time_s']:.2f} s stepping"
          + (f" ({1e3 * per:.2f} ms/step)" if per else "")
          + f", {summary['init_time_s'] + summary['static_init_time_s']:.2f} s initialization")
    print(f"results: {out / 'results.h5'}  summary: {out / 'summary.json'}")
    if summary.get("plots"):
        print(f"plots:   {'  '.join(summary['plots'])}")
