"""``ttbi cosim``: the train–track–bridge system as a co-simulation of Vehicle.fmu and
TrackBridge.fmu (FMI 2.0) with one coupling scheme of :mod:`orchestrator.master`.

    summary = run_cosim("scenarios/quick.toml", ["simulation.duration=0.1"],
                        "iterative:iqn-ils", out_dir="out/cosim")
    cosim_main(["SCENARIO", "--scheme", "gauss-seidel", "--H", "4.8e-4", "--out", "DIR"])

What a run does:

1. reads the scenario and applies the ``--set`` overrides; the FMUs take the scenario as
   TOML text, so they are built (or reused from the cache, :func:`orchestrator.fmus.ensure_fmus`)
   for the *effective* text: the file's own text without overrides, else the overridden
   scenario written back as TOML (:func:`dumps_toml`);
2. connects the two FMUs by name (every output of one that is an input of the other,
   :func:`orchestrator.ssp.connections`: positions and wheel–rail forces vehicle → track–bridge,
   rail displacements, velocities and roll back);
3. starts both FMUs from the **coupled static equilibrium**: the two static problems (train at
   rest on the rails, track–bridge under the wheel loads) are iterated in initialization mode
   to a relative change below 1e-13 (:func:`coupled_static_inputs`) and the converged
   interface values are given to the master as start values of the inputs. This is the
   initial state of the monolithic solver (``MonolithicSolver.initialize``); the master's own
   propagation of start values (N + 1 sweeps) alone stops before the lateral forces have
   converged (measured: 4e-4 relative error of Fy at t = 0 on tests/cosim/small.toml);
4. runs the master (macro step ``H``, default the FMUs' dt; inputs set before
   ``doStep(t, H)`` are the values at ``t + H``, DESIGN.md §3) and streams every macro step
   to ``results.csv`` as the master produces it (``output.every`` counts macro steps);
5. writes ``summary.json`` (:class:`orchestrator.results.ResultWriter`, method ``"cosim"``)
   and the plots of ``ttbi run`` (:mod:`orchestrator.plots`).

``results.csv`` has the channels of ``ttbi run`` with the same names (track–bridge monitors,
then vehicle monitors; FMI structured names mapped back by :func:`channel_name`), followed by
``coupling_iterations`` (FMU sweeps of the macro step; 1 for explicit schemes) and
``coupling_residual`` (relative interface residual of the accepted sweep) instead of the
monolithic ``newton_iterations``. Rows are at ``t = k·H`` (s).

Errors: bad input (unreadable scenario, unknown scheme, ``H`` not a multiple of dt, missing
FMU file, a scenario without vehicle) raises :class:`CosimError` before any FMU steps (exit
code 2 of :func:`cosim_main`); a run that fails (not converged with ``on_nonconvergence =
"stop"``, diverged, an FMU error) keeps the rows computed so far in ``results.csv``, writes
``summary.json`` with ``completed = false``, ``status`` and ``error``, and raises
:class:`CosimRunError` (exit code 3) unless ``check=False``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
import warnings
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import coupling as cp
from . import scenario as scn
from .results import ResultWriter

#: component names of the coupled system (as in the SSP file, orchestrator/ssp.py)
VEHICLE, TRACK = "vehicle", "track_bridge"
#: FMU file of each component
FMU_FILES = {VEHICLE: "Vehicle.fmu", TRACK: "TrackBridge.fmu"}
#: columns appended to the monitor channels in results.csv
EXTRA_CHANNELS = (("coupling_iterations", "-", "FMU sweeps of the macro step"),
                  ("coupling_residual", "-", "relative interface residual of the accepted "
                                                 "sweep"))
#: exit codes of the command line (orchestrator/cli.py)
EXIT_OK, EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 130


#: Master.run options of the train–track–bridge co-simulation: IQN-ILS reuses no columns of
#: earlier macro steps (paper case, first 0.3 s, tol 1e-8: 6.12 sweeps per step with none,
#: 6.9 with 1–2 steps, 12.95 with 8 — the interface Jacobian changes from step to step)
COSIM_MASTER_OPTIONS: dict[str, Any] = {"reuse": 0}


class CosimError(ValueError):
    """A co-simulation that cannot start: bad scenario, scheme, macro step or FMU file."""


class CosimRunError(RuntimeError):
    """A co-simulation that started but did not finish as a stable run.

    ``summary`` is what ``summary.json`` holds (``status``: "unstable", "not-converged",
    "failed" or "interrupted"); ``out`` the output folder with the rows computed so far.
    """

    def __init__(self, message: str, summary: dict[str, Any], out: Path) -> None:
        super().__init__(message)
        self.summary, self.out = summary, out


# ---------------------------------------------------------------------------- TOML writer
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        text = repr(f)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)   # JSON string escapes are TOML escapes
    if isinstance(v, (list, tuple, np.ndarray)):
        items = [_toml_value(x, where) for x in v if x is not None]
        return "[" + ", ".join(items) + "]"
    if isinstance(v, Mapping):
        inner = ", ".join(f"{_toml_key(str(k))} = {_toml_value(x, where)}"
                          for k, x in v.items() if x is not None)
        return "{" + inner + "}"
    raise CosimError(f"{where}: cannot write {type(v).__name__} value {v!r} as TOML")


def dumps_toml(data: Mapping[str, Any], header: str = "") -> str:
    """TOML text of a scenario dict (raw or validated).

    Top-level scalars first, then one ``[section]`` table per dict value (nested dicts as
    ``[section.sub]``). Values: bool, int, float (``repr``, so exact: ``tomllib`` reads the
    same float back), str, lists of those, inline tables. ``None`` means "not set" (the
    default or derived value) and is left out. ``header`` lines are written as comments.
    """
    lines = [f"# {h}" for h in header.splitlines()] if header else []

    def table(prefix: str, body: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in body.items() if not isinstance(v, Mapping)]
        subs = [(k, v) for k, v in body.items() if isinstance(v, Mapping)]
        if prefix and (scalars or not subs):
            lines.append(f"[{prefix}]")
        for k, v in scalars:
            if v is not None:
                lines.append(f"{_toml_key(str(k))} = {_toml_value(v, f'{prefix}.{k}')}")
        for k, v in subs:
            table(f"{prefix}.{_toml_key(str(k))}" if prefix else _toml_key(str(k)), v)

    table("", data)
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- names
_INDEXED = re.compile(r"([A-Za-z_]\w*?)\[(\d+)\]")


def channel_name(fmi: str) -> str:
    """Model channel name of a structured FMI name: the inverse of
    :func:`orchestrator.slave_base.fmi_name`.

    ``wheelset[3].left.Fz`` → ``wheelset3.left.Fz``, ``car[1].bogie[2].az`` →
    ``car1.bogie2.az``, ``rail.left.'x=150.0'.uz`` → ``rail.left.x=150.0.uz``.
    """
    parts: list[str] = []
    i, n = 0, len(fmi)
    while i < n:
        if fmi[i] == "'":                       # quoted component, \\ and \' escaped
            j, buf = i + 1, []
            while j < n and fmi[j] != "'":
                if fmi[j] == "\\" and j + 1 < n:
                    j += 1
                buf.append(fmi[j])
                j += 1
            parts.append("".join(buf))
            i = j + 2                           # past the closing quote and the dot
            continue
        j = fmi.find(".", i)
        j = n if j < 0 else j
        tok = fmi[i:j]
        m = _INDEXED.fullmatch(tok)
        parts.append(f"{m.group(1)}{m.group(2)}" if m else tok)
        i = j + 1
    return ".".join(parts)


def _unit(fmi_unit: str | None) -> str:
    """Unit string of results.csv (as ``ttbi run``) for an FMI unit name."""
    if not fmi_unit:
        return "-"
    return {"m/s2": "m/s^2", "rad/s2": "rad/s^2"}.get(fmi_unit, fmi_unit)


def build_info(fmu: str | Path) -> dict[str, Any] | None:
    """``_fmu/build.json`` of one of the project's FMUs (what it was built for), or None."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            for name in zf.namelist():
                if name.endswith("/_fmu/build.json"):
                    return json.loads(zf.read(name))
    except (OSError, zipfile.BadZipFile, ValueError):
        return None
    return None


def monitor_channels(fmus: Mapping[str, Path]) -> list[tuple[str, str, str, str]]:
    """(channel, ``fmu.variable``, unit, description) of the monitors, in ``ttbi run`` order:
    track–bridge monitors, then vehicle monitors.

    The channel list and order come from each FMU's ``build.json`` (the model's own
    channel list); without it, every output that is not an interface port (``rail_*``,
    ``wheelset[i].x``), named by :func:`channel_name`.
    """
    from .fmi import read_model
    from .slave_base import fmi_name

    out = []
    for comp in (TRACK, VEHICLE):
        info = read_model(fmus[comp])
        meta = build_info(fmus[comp])
        if meta and meta.get("monitors") is not None:
            for ch in meta["monitors"]:
                name = ch if isinstance(ch, str) else ch[0]
                var = fmi_name(name)
                if var not in info.variables:
                    raise CosimError(f"{fmus[comp]}: monitor {name} has no FMU variable {var}")
                v = info.variables[var]
                unit = ch[1] if not isinstance(ch, str) else _unit(v.unit)
                desc = ch[2] if not isinstance(ch, str) else (v.description or "")
                out.append((name, f"{comp}.{var}", unit, desc if comp == TRACK else ""))
        else:
            for var in info.names("output"):
                leaf = var.rsplit(".", 1)[-1]
                if leaf.startswith("rail_") or re.fullmatch(r"wheelset\[\d+\]\.x", var):
                    continue
                v = info.variables[var]
                out.append((channel_name(var), f"{comp}.{var}", _unit(v.unit),
                            v.description or ""))
    return out


# ---------------------------------------------------------------------------- scenario
def effective_scenario(scenario_path: str | Path, overrides: Sequence[str] = ()) -> tuple[
        str, dict[str, Any], dict[str, dict[str, Any]]]:
    """(TOML text, raw dict, validated sections) of a scenario file with ``--set`` overrides.

    Without overrides the text is the file's own (so the FMUs are those ``build_fmus.py
    --scenario FILE`` builds); with overrides it is the overridden raw scenario written by
    :func:`dumps_toml`. Raises :class:`~orchestrator.scenario.ScenarioError`.
    """
    path = Path(scenario_path)
    raw = scn.apply_overrides(scn.read_toml(path), overrides)
    try:
        sections = scn.validate(raw)
    except scn.ScenarioError as exc:
        raise scn.ScenarioError(f"{path}: {exc}", exc.key) from None
    if not overrides:
        return path.read_text(encoding="utf-8"), raw, sections
    head = f"{path.name} with " + " ".join(f"--set {o}" for o in overrides)
    return dumps_toml(raw, header=head), raw, sections


def stop_time(sections: Mapping[str, Any]) -> float:
    """End time (s) of the run, a multiple of dt: ``simulation.duration``, else until the
    last wheelset has left the bridge, plus ``simulation.extra_time`` (as ``ttbi run``)."""
    from fmu_vehicle import make_vehicle

    from .fmus import _stop_time

    vehicle = make_vehicle(dict(sections))
    return float(_stop_time(dict(sections), np.asarray(vehicle.contact_x(0.0), float)))


def check_scheme(scheme: str, components: Sequence[str] = (VEHICLE, TRACK)) -> cp.SchemeSpec:
    """The parsed scheme; :class:`CosimError` naming the known schemes if unknown, or when
    its FMU order is not a permutation of ``components``."""
    try:
        spec = cp.SchemeSpec.parse(scheme)
        cp.resolve_order(spec.order, list(components))
    except cp.SchemeError as exc:
        msg = str(exc)
        if msg.startswith("order "):    # a misspelt option reads as an FMU order
            msg = (f"'{scheme}': {msg} (known: jacobi, gauss-seidel[:reverse|:A,B], iterative"
                   "[:constant[:ω]|:aitken|:iqn-ils|:iqn-imvj|:newton][:reverse|:A,B][:jacobi])")
        raise CosimError(msg) from None
    return spec


def scheme_with_relax(scheme: str, relax: str | None) -> str:
    """``--scheme iterative --relax aitken`` → ``iterative:aitken`` (``relax`` is one of
    ``constant[:ω]``, ``aitken``, ``iqn-ils``, ``iqn-imvj``, ``newton``; only with an
    iterative scheme)."""
    if not relax:
        return scheme
    if not scheme.strip().lower().startswith("iterative"):
        raise CosimError(f"--relax {relax}: only the iterative scheme is relaxed "
                         f"(got --scheme {scheme})")
    spec = check_scheme(scheme)
    if scheme.strip().lower() != "iterative" and spec.relax != "aitken":
        raise CosimError(f"--relax {relax} and --scheme {scheme} both give a relaxation")
    return f"{scheme}:{relax}"


def check_macro_step(H: float, dt: float) -> int:
    """Number of internal steps k = H / dt; :class:`CosimError` unless H = k·dt, k ≥ 1."""
    from .master import MasterError
    from .master import check_macro_step as _check

    try:
        _check(float(H), {"the FMUs": float(dt)})
    except MasterError as exc:
        raise CosimError(str(exc)) from None
    return int(round(H / dt))


def resolve_fmus(text: str, fmus: str | Path | Mapping[str, str | Path] | None,
                 fmu_cache: str | Path | None, log: Callable[[str], None] | None) -> tuple[
        dict[str, Path], bool]:
    """Component → FMU path, and whether the FMUs were built for this very scenario text.

    ``fmus`` None: built or reused by :func:`orchestrator.fmus.ensure_fmus` (cache
    ``fmu_cache``); a folder: its Vehicle.fmu and TrackBridge.fmu; a mapping: component or
    model identifier → path. A missing file is a :class:`CosimError`; a failed build raises
    :class:`orchestrator.fmus.FmuBuildError`.
    """
    from .fmus import ensure_fmus

    if fmus is None:
        built = ensure_fmus(text, fmu_cache, log=log)   # FmuBuildError: a failed build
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
                             f"({comp}); build the FMUs with `python build_fmus.py --scenario "
                             "FILE --out DIR`, or leave out --fmus to build them for the "
                             "scenario")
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
    value, relative to the largest |value| of its group (:func:`orchestrator.coupling.group_of`),
    is below ``rtol`` or stops decreasing (roundoff; measured contraction 0.08 per sweep).
    Returns ({component: {input: value}}, sweeps, last relative change); the instances are
    freed.
    """
    from .fmi import load_slave
    from .master import extracted, split_name

    slaves = {}
    try:
        for comp in (VEHICLE, TRACK):
            slaves[comp] = load_slave(extracted(fmus[comp]), f"{comp}_static")
            slaves[comp].setup(0.0, (parameters or {}).get(comp), initialize=False)
        links = [(split_name(s), split_name(d)) for s, d in conns]
        v2t = [(s[1], d[1]) for s, d in links if s[0] == VEHICLE]
        t2v = [(s[1], d[1]) for s, d in links if s[0] == TRACK]
        groups_v = np.array([cp.group_of(f"{VEHICLE}.{s}") for s, _ in v2t])
        groups_t = np.array([cp.group_of(f"{TRACK}.{s}") for s, _ in t2v])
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


def run_cosim(scenario_path: str | Path, overrides: Sequence[str] = (),
              scheme: str = "iterative:jacobian:reverse", *, H: float | None = None,
              tol: float = 1e-8, max_iter: int = 50, extrapolation: int = 1,
              on_nonconvergence: str = "stop",
              out_dir: str | Path | None = None, fmus: str | Path | Mapping | None = None,
              fmu_cache: str | Path | None = None, floors: Mapping[str, float] | None = None,
              plots: bool | None = None, check: bool = True,
              log: Callable[[str], None] | None = None,
              master_options: Mapping[str, Any] | None = None,
              step_hook: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Co-simulate a scenario; writes results.csv, channels.json, summary.json and plots.

    ``scenario_path`` TOML file, ``overrides`` ``--set`` strings (``section.key=value``);
    ``scheme`` a coupling scheme string (:class:`orchestrator.coupling.SchemeSpec`);
    ``H`` macro step (s, default the FMUs' dt; must be k·dt); ``tol`` relative interface
    residual of the iterative schemes; ``max_iter`` sweeps per macro step; ``extrapolation``
    order 0/1/2 of the predicted inputs; ``on_nonconvergence`` "stop" or "warn";
    ``out_dir`` (default ``out/<scenario stem>_cosim``); ``fmus`` prebuilt FMUs (folder or
    mapping; default: built for the scenario); ``fmu_cache`` build cache folder; ``floors``
    residual-scale floors per group (default :func:`default_floors`); ``plots`` (default
    ``output.plots``); ``check`` raise :class:`CosimRunError` when the run is not stable;
    ``master_options`` extra keywords of :meth:`orchestrator.master.Master.run` (``reuse``,
    ``filter_eps``, ``omega_max``, ``order``; defaults :data:`COSIM_MASTER_OPTIONS`);
    ``step_hook(n)`` is called after macro step n has been recorded (benchmarks time another
    solver in step with the co-simulation).

    Returns the summary dict (also in ``summary.json``): ``method`` "cosim", ``scheme``,
    ``H``, ``dt``, ``tol``, ``status`` ("stable", "unstable", "not-converged", "failed",
    "interrupted"), ``mean_iterations``, ``max_iterations``, ``loop_time_s`` (s, stepping),
    ``init_time_s``, ``static_init_time_s``, ``fmu_time_s`` (build or cache look-up),
    ``time_per_step_s``, ``peaks``… Raises :class:`CosimError` for bad input,
    :class:`~orchestrator.scenario.ScenarioError` for a bad scenario,
    :class:`orchestrator.fmus.FmuBuildError` when the FMUs cannot be built.
    """
    from .fmi import FMIError, read_model
    from .master import Master, MasterError, NonConvergenceError
    from .ssp import connections

    t_all = time.perf_counter()
    spec = check_scheme(scheme)
    if on_nonconvergence not in ("stop", "warn"):
        raise CosimError(f"on_nonconvergence must be 'stop' or 'warn', not "
                         f"'{on_nonconvergence}'")
    if extrapolation not in (0, 1, 2):
        raise CosimError(f"extrapolation order must be 0, 1 or 2, not {extrapolation}")
    if spec.iterative and not (tol > 0 and max_iter >= 1):
        raise CosimError(f"need tol > 0 and max_iter ≥ 1 (got {tol}, {max_iter})")
    text, _raw, sc = effective_scenario(scenario_path, overrides)
    dt = float(sc["simulation"]["dt"])
    H = dt if H is None else float(H)
    k_sub = check_macro_step(H, dt)
    out = Path(out_dir) if out_dir is not None else \
        Path("out") / f"{Path(scenario_path).stem}_cosim"

    t0 = time.perf_counter()
    paths, own_build = resolve_fmus(text, fmus, fmu_cache, log)
    fmu_time = time.perf_counter() - t0
    try:
        infos = {c: read_model(p) for c, p in paths.items()}
    except FMIError as exc:
        raise CosimError(str(exc)) from None
    for c, info in infos.items():
        if info.default_step is not None and abs(info.default_step - dt) > 1e-9 * dt:
            raise CosimError(f"{paths[c]} was built for dt = {info.default_step:g} s, the "
                             f"scenario has simulation.dt = {dt:g} s: rebuild the FMUs for "
                             "this scenario (leave out --fmus)")
    conns = [(f"{s}.{v}", f"{d}.{v}") for s, v, d in connections(infos[VEHICLE], infos[TRACK])]
    parameters: dict[str, dict[str, Any]] = {VEHICLE: {}, TRACK: {}}
    if not own_build:   # prebuilt FMUs: run the effective scenario, not the one they hold
        parameters = {VEHICLE: {"scenario": text}, TRACK: {"scenario": text}}
    channels = monitor_channels(paths)
    t_stop = stop_time(sc)
    floors = dict(default_floors(sc) if floors is None else floors)

    t0 = time.perf_counter()
    try:
        start, static_sweeps, static_change = coupled_static_inputs(paths, conns, parameters)
    except FMIError as exc:
        raise CosimError(f"the FMUs cannot be initialized: {exc}") from None
    static_time = time.perf_counter() - t0
    params = {c: {**parameters[c], **start[c]} for c in (VEHICLE, TRACK)}
    try:
        master = Master({VEHICLE: paths[VEHICLE], TRACK: paths[TRACK]}, conns, params, H=H,
                        t_stop=t_stop, record=[c[1] for c in channels], floors=floors)
    except MasterError as exc:
        raise CosimError(str(exc)) from None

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
        "fmus": {c: str(p) for c, p in paths.items()}, "fmu_time_s": fmu_time,
        "static_init_time_s": static_time, "static_sweeps": static_sweeps,
        "static_change": static_change, "floors": floors,
        "truncation": dict(sc["truncation"]),
    }
    writer = ResultWriter(out, names, units, desc)

    def callback(t: float, row: np.ndarray, info: Any) -> None:
        if info.n % every == 0 or info.n == n_steps:
            writer.write(t, np.concatenate([row, [info.iterations, info.residual]]))
        if step_hook is not None and info.n > 0:
            step_hook(info.n)

    result = None
    error: BaseException | None = None
    try:
        result = master.run(spec, tol=tol, max_iter=max_iter, extrapolation=extrapolation,
                            on_nonconvergence=on_nonconvergence, callback=callback,
                            **{**COSIM_MASTER_OPTIONS, **dict(master_options or {})})
    except MasterError as exc:
        writer.close(completed=False, error=str(exc), status="failed", **facts)
        raise CosimError(str(exc)) from None
    except (NonConvergenceError, FMIError, KeyboardInterrupt) as exc:
        error = exc
        result = getattr(exc, "result", None)
    except Exception as exc:
        writer.close(completed=False, error=f"{type(exc).__name__}: {exc}", status="failed",
                     **facts)
        raise
    facts.update(_result_facts(result, error))
    facts["total_time_s"] = time.perf_counter() - t_all
    finished = facts["status"] == "stable"
    if not finished:
        facts["error"] = facts["message"]
    summary = writer.close(completed=finished, **facts)
    if (sc["output"]["plots"] if plots is None else plots) and writer.rows > 1:
        summary["plots"] = _plots(out)
        (out / "summary.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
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
    from .plots import plot_histories, plot_vehicle

    made = []
    for f in (plot_histories, plot_vehicle):
        try:
            p = f(out)
        except (ValueError, KeyError, IndexError) as exc:   # e.g. a run with very few rows
            warnings.warn(f"plot {f.__name__} skipped: {exc}", RuntimeWarning, stacklevel=2)
            continue
        if p is not None:
            made.append(str(p))
    return made


# ---------------------------------------------------------------------------- command line
def add_cosim_arguments(p: argparse.ArgumentParser) -> None:
    """The arguments of ``ttbi cosim`` (see :func:`cmd_cosim`)."""
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="override a scenario value (TOML syntax), repeatable")
    p.add_argument("--scheme", default="iterative:jacobian:reverse",
                   help="coupling scheme: jacobi, gauss-seidel[:reverse], iterative[:constant"
                        "[:ω]|:aitken|:iqn-ils|:iqn-imvj|:newton|:jacobian][:reverse][:jacobi] "
                        "(default iterative:jacobian:reverse: Newton with the FMUs' partial "
                        "derivatives)")
    p.add_argument("--relax", default=None, metavar="KIND",
                   help="relaxation of --scheme iterative: constant[:ω], aitken, iqn-ils, "
                        "iqn-imvj, newton, jacobian (same as --scheme iterative:KIND)")
    p.add_argument("--H", type=float, default=None, metavar="S",
                   help="macro step (s), a multiple of simulation.dt (default dt)")
    p.add_argument("--tol", type=float, default=1e-8,
                   help="relative interface residual of the iterative schemes (default 1e-8)")
    p.add_argument("--max-iter", type=int, default=50,
                   help="sweeps per macro step at most (default 50)")
    p.add_argument("--extrapolation", type=int, default=1, choices=[0, 1, 2],
                   help="order of the input extrapolation (0: zero-order hold; default 1); "
                        "for iterative schemes it gives the first iterate")
    p.add_argument("--on-nonconvergence", default="stop", choices=["stop", "warn"],
                   help="a macro step that does not converge: stop (default) or accept "
                        "and warn")
    p.add_argument("--out", default=None,
                   help="output folder (default out/<scenario name>_cosim)")
    p.add_argument("--fmus", default=None, metavar="DIR",
                   help="use Vehicle.fmu and TrackBridge.fmu from DIR (default: build them "
                        "for the scenario, cached)")
    p.add_argument("--fmu-cache", default=None, metavar="DIR",
                   help="FMU build cache (default build/fmus/cache)")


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
    print(f"results: {out / 'results.csv'}  summary: {out / 'summary.json'}")
    if summary.get("plots"):
        print(f"plots:   {'  '.join(summary['plots'])}")


def cmd_cosim(args: argparse.Namespace) -> int:
    """``ttbi cosim`` on parsed arguments (:func:`add_cosim_arguments`); returns the exit code:
    0 stable run, 2 bad input, 3 a run that failed (not converged, diverged, FMU error) or
    an FMU build that failed, 130 interrupted. Messages go to stderr."""
    from .fmus import FmuBuildError

    out = Path(args.out) if args.out else Path("out") / f"{Path(args.scenario).stem}_cosim"
    try:
        scheme = scheme_with_relax(args.scheme, args.relax)
        summary = run_cosim(args.scenario, args.overrides, scheme, H=args.H, tol=args.tol,
                            max_iter=args.max_iter, extrapolation=args.extrapolation,
                            on_nonconvergence=args.on_nonconvergence, out_dir=out,
                            fmus=args.fmus, fmu_cache=args.fmu_cache,
                            log=lambda m: print(m, file=sys.stderr))
    except (CosimError, scn.ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except CosimRunError as exc:
        print(f"error: co-simulation {exc}; results so far are in {exc.out}", file=sys.stderr)
        return EXIT_FAILED
    except FmuBuildError as exc:
        print(f"error: the FMUs cannot be built: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"interrupted; results so far are in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print_cosim_summary(summary, out)
    return EXIT_OK


def cosim_main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone ``ttbi cosim`` command line; returns the exit code (see :func:`cmd_cosim`)."""
    ap = argparse.ArgumentParser(prog="ttbi cosim", description="Co-simulation of the "
                                 "train (Vehicle.fmu) and the track–bridge (TrackBridge.fmu).")
    add_cosim_arguments(ap)
    args = ap.parse_args(argv)
    warnings.simplefilter("default")
    return cmd_cosim(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(cosim_main())
