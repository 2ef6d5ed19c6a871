"""``ttbi compare``: coupling schemes against the monolithic reference.

    table = run_compare("scenarios/quick.toml", ["simulation.duration=0.05"],
                        ["jacobi", "gauss-seidel", "iterative:aitken", "iterative:iqn-ils"],
                        [None, "2dt", 9.6e-4], "out/compare")

One monolithic run with a tight Newton tolerance is the reference; every scheme runs at
every macro step H through both FMUs. The error measures (per quantity, channels pooled,
rows matched by step index), the stability verdict and the observed order are defined in
docs/architecture.md ("The comparison"); they are computed from the runs' results.h5, at full
double precision. Outputs in ``out_dir``: ``compare.json``, ``compare.md``, ``overlay.png``,
``error.png`` (:mod:`orchestrator.apps.compare_plots`) and one folder per run.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu_track_bridge.model import format_x

from ..errors import RunError
from ..io.results import read_results
from ..scenario import load
from ..scenario.layout import middle_span as middle_span_index
from ..scenario.layout import span_middle
from .cosim import (
    CosimError,
    check_macro_step,
    check_scheme,
    effective_scenario,
    interface_of,
    resolve_fmus,
    run_cosim,
    split_interface,
    warm_kernels,
)

#: the main job's comparison: the explicit schemes on the affine interface (exact without
#: iteration, docs/coupling.md), the plain explicit exchange (rail interface: diverges on a
#: slab track) and the fastest iterative scheme
DEFAULT_SCHEMES = ("jacobi", "gauss-seidel", "jacobi@rail", "iterative:jacobian:reverse")
#: ``--schemes all``: every explicit variant and the iterative schemes iterating on the
#: forces (track–bridge first), which converge in the fewest sweeps on the slab track
#: (quick scenario, whole crossing, tol 1e-8, extrapolation 1: iqn-imvj 5.2, aitken 6.1,
#: iqn-ils 11.9 sweeps per step)
ALL_SCHEMES = ("jacobi", "gauss-seidel", "gauss-seidel:reverse", "jacobi@rail",
               "gauss-seidel@rail", "iterative:aitken:reverse", "iterative:iqn-ils:reverse",
               "iterative:iqn-imvj:reverse", "iterative:jacobian:reverse")
#: quantity key → (label, unit)
QUANTITIES: dict[str, tuple[str, str]] = {
    "wheel_force": ("wheel–rail force Fz (all wheels)", "N"),
    "rail_uz": ("rail mid-span uz (both rails)", "m"),
    "rail_az": ("rail mid-span az (both rails)", "m/s^2"),
    "bridge_uz": ("bridge mid-span uz", "m"),
    "bridge_az": ("bridge mid-span az", "m/s^2"),
    "carbody_az": ("car-body az (all cars)", "m/s^2"),
}
class CompareError(RunError):
    """The monolithic reference run failed: nothing to compare against."""


#: a run whose wheel-force max_rel exceeds this is unstable
FORCE_ERROR_LIMIT = 0.5
#: a wheel-force error growing by more than this over the run (first to last quarter) …
GROWTH_LIMIT = 10.0
#: … to a last-quarter RMS above this fraction of the reference RMS force is unstable
LATE_LIMIT = 1e-3


# ---------------------------------------------------------------------------- set-up
def middle_span(sections: dict[str, Any]) -> tuple[int, float]:
    """(1-based index, x of the mid-span in m, as in channel names) of the middle span:
    span (n + 1) // 2."""
    k = middle_span_index(sections)
    return k, float(format_x(span_middle(sections, k)))


def compare_overrides(scenario_path: str | Path, overrides: Sequence[str]) -> tuple[
        list[str], dict[str, Any], int, float | None]:
    """The overrides of every compared run: the user's plus ``output.rail_x`` at the middle
    of the middle span (slab track) and ``output.every = 1``.

    Returns (overrides, validated sections, middle span index, rail monitor x or None).
    """
    sc = load(scenario_path, overrides)
    k, x_mid = middle_span(sc)
    extra = list(overrides)
    rail_x: float | None = None
    if sc["track"]["type"] == "slab":
        xs = [float(x) for x in sc["output"]["rail_x"] or []]
        if not any(abs(x - x_mid) < 1e-6 for x in xs):
            xs.append(x_mid)
        extra.append("output.rail_x=[" + ", ".join(repr(x) for x in xs) + "]")
        rail_x = x_mid
    if sc["output"]["every"] != 1:
        extra.append("output.every=1")
    return extra, load(scenario_path, extra), k, rail_x


def quantity_channels(names: Sequence[str], span: int, rail_x: float | None) -> dict[
        str, list[str]]:
    """Channel names of each quantity among ``names`` (empty list: not in the results)."""
    rail = [] if rail_x is None else [f"rail.{s}.x={format_x(rail_x)}" for s in
                                      ("left", "right")]
    pick = {
        "wheel_force": [n for n in names if re.fullmatch(r"wheelset\d+\.(left|right)\.Fz", n)],
        "rail_uz": [f"{r}.uz" for r in rail],
        "rail_az": [f"{r}.az" for r in rail],
        "bridge_uz": [f"bridge.span{span}.mid.uz"],
        "bridge_az": [f"bridge.span{span}.mid.az"],
        "carbody_az": [n for n in names if re.fullmatch(r"car\d+\.body\.az", n)],
    }
    have = set(names)
    return {q: [n for n in chans if n in have] for q, chans in pick.items()}


def parse_H(value: float | str | None, dt: float) -> float:
    """A macro step (s) from a number, ``None`` (= dt) or a string ``"dt"``, ``"4dt"``,
    ``"4*dt"``, ``"9.6e-4"``."""
    if value is None:
        return dt
    if isinstance(value, (int, float)):
        return float(value)
    text = str(value).strip().lower().replace(" ", "")
    m = re.fullmatch(r"([0-9.eE+-]*)\*?dt", text)
    try:
        if m:
            return (float(m.group(1)) if m.group(1) else 1.0) * dt
        return float(text)
    except ValueError as exc:
        raise CosimError(f"--H {value}: expected a time step in s or k·dt (e.g. 4dt)") \
            from exc


def split_schemes(text: str) -> list[str]:
    """``"jacobi,gauss-seidel:vehicle,track_bridge,iterative:aitken"`` → the scheme strings
    (a comma followed by a name that does not start a scheme continues an FMU order);
    ``all`` stands for :data:`ALL_SCHEMES`."""
    if text.strip().lower() == "all":
        return list(ALL_SCHEMES)
    out: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if out and not re.match(r"(jacobi|gauss-seidel|iterative)\b", part.lower()):
            out[-1] += "," + part
        else:
            out.append(part)
    return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "_", text).strip("_")


# ---------------------------------------------------------------------------- metrics
def _step_index(t: np.ndarray, dt: float) -> np.ndarray:
    return np.rint(np.asarray(t, float) / dt).astype(np.int64)


def error_metrics(ref: tuple[list[str], np.ndarray], run: tuple[list[str], np.ndarray],
                  dt: float, channels: dict[str, list[str]]) -> tuple[
        dict[str, dict[str, float | None]], dict[str, np.ndarray], np.ndarray,
        tuple[float | None, float | None]]:
    """Errors of one run against the reference (see the module docstring).

    ``ref`` and ``run`` are (names, rows) of the runs' results (column 0 time, s; as
    :func:`orchestrator.io.results.read_results` returns them); ``channels``
    quantity → channel names. Returns (quantity → {max_rel, rms_rel, max_abs} (None when the
    quantity is absent or no row is common), quantity → relative error over the common rows
    (max over the quantity's channels / max |reference|), the common times (s),
    (error_growth, last-quarter RMS relative error) of the wheel force, None without rows).
    """
    rn, rd = ref
    cn, cd = run
    ri, ci = _step_index(rd[:, 0], dt), _step_index(cd[:, 0], dt) if cd.size else \
        np.zeros(0, np.int64)
    common, r_rows, c_rows = np.intersect1d(ri, ci, return_indices=True)
    metrics: dict[str, dict[str, float | None]] = {}
    series: dict[str, np.ndarray] = {}
    growth: tuple[float | None, float | None] = (None, None)
    for q, chans in channels.items():
        if not chans or common.size == 0:
            metrics[q] = {"max_rel": None, "rms_rel": None, "max_abs": None}
            continue
        R = rd[:, [rn.index(c) for c in chans]]
        D = cd[c_rows][:, [cn.index(c) for c in chans]] - R[r_rows]
        peak = float(np.max(np.abs(R))) or 1.0
        rms = float(np.sqrt(np.mean(R ** 2))) or 1.0
        absd = np.abs(D)
        finite = np.isfinite(absd).all()
        metrics[q] = {
            "max_rel": float(np.max(absd)) / peak if finite else math.inf,
            "rms_rel": float(np.sqrt(np.mean(D ** 2))) / rms if finite else math.inf,
            "max_abs": float(np.max(absd)) if finite else math.inf,
        }
        series[q] = np.max(absd, axis=1) / peak
        if q == "wheel_force" and D.shape[0] >= 9:
            n4 = (D.shape[0] - 1) // 4
            first = float(np.sqrt(np.mean(D[1:1 + n4] ** 2)))
            last = float(np.sqrt(np.mean(D[-n4:] ** 2)))
            growth = (last / first if first > 0 else None, last / rms)
    return metrics, series, rd[r_rows, 0], growth


def divergence_time(t: np.ndarray, force_error: np.ndarray | None,
                    limit: float = FORCE_ERROR_LIMIT) -> float | None:
    """The first time (s) at which the wheel-force error ``force_error`` (|Δ| / max |ref|
    per row, as :func:`error_metrics` returns it) exceeds ``limit`` or is not finite; None
    when it never does."""
    if force_error is None or force_error.size == 0:
        return None
    bad = ~(force_error <= limit)        # NaN counts as diverged
    return float(t[int(np.argmax(bad))]) if bad.any() else None


def stability(summary: dict[str, Any], metrics: dict[str, dict[str, float | None]],
              growth: tuple[float | None, float | None] = (None, None)) -> tuple[bool, str]:
    """(stable, reason) of one run (see the module docstring); ``growth`` as returned by
    :func:`error_metrics`."""
    status = summary.get("status", "failed")
    if status != "stable":
        return False, f"{status}: {summary.get('message') or summary.get('error') or ''}".strip()
    f = metrics.get("wheel_force", {}).get("max_rel")
    if f is not None and not f <= FORCE_ERROR_LIMIT:
        return False, (f"wheel-force error {f:.3g} of the peak force > {FORCE_ERROR_LIMIT:g} "
                       "(contact lost or forces unphysical)")
    ratio, late = growth
    if ratio is not None and late is not None and ratio > GROWTH_LIMIT and late > LATE_LIMIT:
        return False, (f"wheel-force error grows ×{ratio:.3g} from the first to the last "
                       f"quarter of the run, to {late:.3g} of the RMS force (growing "
                       "oscillation)")
    return True, ""


def observed_orders(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per run label: least-squares slope of log(max_rel) vs log(H) over its stable runs.

    Iterative schemes: only the runs with H > dt (at H = dt a converged iteration
    reproduces the reference up to the tolerance; for H = k·dt its error is that of the
    FMUs' linear interpolation of the inputs over the k internal steps).
    """
    out: dict[str, dict[str, float | None]] = {}
    labels = list(dict.fromkeys(r["label"] for r in runs))
    for label in labels:
        rs = [r for r in runs if r["label"] == label and r["stable"]
              and not (r["scheme"].startswith("iterative") and r["H_over_dt"] == 1)]
        if len({r["H"] for r in rs}) < 2:
            continue
        out[label] = {}
        for q in QUANTITIES:
            pts = [(r["H"], r["errors"][q]["max_rel"]) for r in rs
                   if r["errors"][q]["max_rel"] not in (None, 0.0)
                   and math.isfinite(r["errors"][q]["max_rel"])]
            if len({h for h, _ in pts}) < 2:
                out[label][q] = None
                continue
            x = np.log([h for h, _ in pts])
            y = np.log([e for _, e in pts])
            out[label][q] = float(np.polyfit(x, y, 1)[0])
    return out


# ---------------------------------------------------------------------------- the study
def _reference_run(scenario_path: str | Path, overrides: Sequence[str],
                   out_dir: Path) -> dict[str, Any]:
    """The monolithic reference run (its summary); CompareError when it fails."""
    from ..solvers.monolithic import run_monolithic

    sc = load(scenario_path, list(overrides))
    try:
        return run_monolithic(sc, out_dir, str(scenario_path))
    except RunError as exc:
        raise CompareError(f"the monolithic reference run failed: {exc}; its results so far "
                           f"are in {out_dir}") from exc


def _run_line(task: Mapping[str, Any], summary: Mapping[str, Any]) -> str:
    return (f"  {task['label']}, H = {task['H']:g} s: {summary.get('status')}, iterations "
            f"{_fmt(summary.get('mean_iterations'))}, {summary.get('loop_time_s') or 0:.2f} s")


def _build_fmus(kwargs: Mapping[str, Any]) -> None:
    """Build (or find in the cache) the FMUs a co-simulation run will use, and compile
    their kernels (:func:`orchestrator.apps.cosim.warm_kernels`)."""
    text, _, sections = effective_scenario(kwargs["scenario_path"], kwargs["overrides"])
    interface = split_interface(kwargs["scheme"])[1] or "rail"
    paths, _ = resolve_fmus(text, None, kwargs["fmu_cache"], None, interface)
    warm_kernels(paths, float(sections["simulation"]["dt"]))


def _run_parallel(reference: Mapping[str, Any], tasks: Sequence[Mapping[str, Any]],
                  jobs: int, fmus: str | Path | None, say: Callable[[str], None]
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The reference and the runs in ``jobs`` processes: the FMUs every run needs are
    built first (one build per distinct FMU pair, alongside the reference), then the runs.
    Ctrl-C reaches the workers too: each stops at its next step as a single run does, the
    runs not started are cancelled, and KeyboardInterrupt is raised here."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, wait

    ctx = multiprocessing.get_context("spawn")     # no fork of BLAS threads and numba
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        try:
            say(f"monolithic reference and the FMU builds, {jobs} processes …")
            ref_future = pool.submit(_reference_run, **reference)
            if fmus is None:
                builds: dict[tuple, Mapping[str, Any]] = {}
                for t in tasks:
                    kw = t["kwargs"]
                    key = (tuple(kw["overrides"]), split_interface(kw["scheme"])[1])
                    builds.setdefault(key, kw)
                for b in [pool.submit(_build_fmus, kw) for kw in builds.values()]:
                    b.result()
            futures = [pool.submit(run_cosim, **t["kwargs"]) for t in tasks]
            summaries: list[dict[str, Any] | None] = [None] * len(tasks)
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when="FIRST_COMPLETED")
                for f in done:
                    i = futures.index(f)
                    result = summaries[i] = f.result()
                    say(_run_line(tasks[i], result))
            ref_summary = ref_future.result()
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return ref_summary, [s for s in summaries if s is not None]


def run_compare(scenario_path: str | Path, overrides: Sequence[str] = (),
                schemes: Sequence[str] = DEFAULT_SCHEMES,
                Hs: Sequence[float | str | None] = (None,), out_dir: str | Path | None = None,
                *, tol: float = 1e-8, max_iter: int = 50,
                extrapolation: int | Sequence[int] = 0, on_nonconvergence: str = "stop",
                reference_tol: float = 1e-10, fmus: str | Path | None = None,
                fmu_cache: str | Path | None = None, plots: bool = True,
                jobs: int = 1, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Monolithic reference plus every scheme at every macro step; writes compare.json,
    compare.md and the plots; returns the compare.json contents.

    ``jobs`` > 1 runs the reference and the schemes in that many processes (the FMUs built
    first, alongside the reference); each run is the same computation as with ``jobs=1``
    (bit-identical results), its wall time is measured while the others run.

    ``schemes`` scheme strings; ``Hs`` macro steps (s, ``None`` or ``"dt"`` = dt, ``"4dt"``);
    ``extrapolation`` one order or a list (every scheme runs with each); ``tol``,
    ``max_iter``, ``on_nonconvergence`` of the iterative schemes; ``reference_tol`` Newton
    tolerance of the monolithic run (relative to the static wheel load); ``out_dir``
    (default ``out/<scenario stem>_compare``). Bad input (scheme, H, scenario) raises
    :class:`~orchestrator.cosim.CosimError` or :class:`~orchestrator.scenario.ScenarioError`
    before any run; a failed monolithic reference raises :class:`CompareError`; a
    co-simulation run that fails is recorded as unstable and the study goes on.
    """
    say = log or (lambda m: None)
    out = Path(out_dir) if out_dir is not None else \
        Path("out") / f"{Path(scenario_path).stem}_compare"
    specs = []
    for s in schemes:
        base, iface = split_interface(s)
        specs.append(str(check_scheme(base)) + (f"@{iface}" if iface else ""))
    if not specs:
        raise CosimError("no coupling scheme to compare")
    orders = [extrapolation] if isinstance(extrapolation, int) else list(extrapolation)
    for p in orders:
        if p not in (0, 1, 2):
            raise CosimError(f"extrapolation order must be 0, 1 or 2, not {p}")
    ov, sc, span, rail_x = compare_overrides(scenario_path, overrides)
    dt = float(sc["simulation"]["dt"])
    steps: list[tuple[float, int]] = []
    for h in Hs:
        H = parse_H(h, dt)
        k = check_macro_step(H, dt)
        if k not in [s[1] for s in steps]:
            steps.append((k * dt, k))

    out.mkdir(parents=True, exist_ok=True)
    tasks: list[dict[str, Any]] = []
    for spec in specs:
        base, iface = split_interface(spec)
        for p in orders:
            for H, k in steps:
                interface = interface_of(check_scheme(base), iface, k)
                # the affine interface runs the monolithic Newton inside the vehicle FMU:
                # with the reference's tolerance it reproduces the reference
                run_ov = ov + ([f"solver.tolerance={reference_tol!r}"]
                               if interface == "affine" else [])
                tasks.append({
                    "label": f"{base}@{interface}" + ("" if len(orders) == 1 and p == 0
                                                      else f" p{p}"),
                    "spec": spec, "p": p, "H": H, "k": k, "interface": interface,
                    "kwargs": dict(scenario_path=scenario_path, overrides=run_ov,
                                   scheme=f"{base}@{interface}", H=H, tol=tol,
                                   max_iter=max_iter, extrapolation=p,
                                   on_nonconvergence=on_nonconvergence,
                                   out_dir=out / _slug(f"{spec}_p{p}_H{k}dt"), fmus=fmus,
                                   fmu_cache=fmu_cache, plots=False, check=False)})
    reference: dict[str, Any] = dict(
        scenario_path=scenario_path, overrides=[*ov, f"solver.tolerance={reference_tol!r}"],
        out_dir=out / "monolithic")
    jobs = max(1, min(int(jobs), len(tasks) + 1))
    if jobs == 1:
        say(f"monolithic reference (tolerance {reference_tol:g}) …")
        ref_summary = _reference_run(**reference)
        summaries = []
        for task in tasks:
            say(f"{task['label']}, H = {task['H']:g} s ({task['k']} dt) …")
            summaries.append(run_cosim(**task["kwargs"]))
            say(_run_line(task, summaries[-1]))
    else:
        ref_summary, summaries = _run_parallel(reference, tasks, jobs, fmus, say)
    ref = read_results(out / "monolithic")
    channels = quantity_channels(ref[0], span, rail_x)
    mono_loop = float(ref_summary["loop_time_s"])
    mono_total = mono_loop + float(ref_summary["build_time_s"])
    mono_time = float(ref_summary["duration"])

    runs: list[dict[str, Any]] = []
    series_all: list[tuple[str, np.ndarray, dict[str, np.ndarray]]] = []
    for task, summary in zip(tasks, summaries):
        label, spec, p, H, k = (task[n] for n in ("label", "spec", "p", "H", "k"))
        folder = task["kwargs"]["out_dir"]
        run = read_results(folder)
        metrics, series, t_common, growth = error_metrics(ref, run, dt, channels)
        stable, reason = stability(summary, metrics, growth)
        loop = float(summary.get("loop_time_s") or 0.0)
        total = loop + float(summary.get("init_time_s") or 0.0) + \
            float(summary.get("static_init_time_s") or 0.0)
        done = int(summary.get("steps_done") or 0)
        finished = done == summary.get("macro_steps")
        diverged_at = divergence_time(t_common, series.get("wheel_force"))
        stopped_at = None if finished or not run[1].size else float(run[1][-1, 0])
        # per simulated second, so that a run stopped early compares fairly
        ratio = (loop / (done * H)) / (mono_loop / mono_time) \
            if done and mono_loop else None
        runs.append({
            "label": label, "scheme": spec, "extrapolation": p, "H": H,
            "interface": summary.get("interface"),
            "H_over_dt": k, "folder": str(folder), "status": summary["status"],
            "stable": stable, "reason": reason,
            "message": summary.get("message", ""),
            "steps_done": summary.get("steps_done"),
            "macro_steps": summary.get("macro_steps"),
            "mean_iterations": summary.get("mean_iterations"),
            "max_iterations": summary.get("max_iterations"),
            "wall_time_s": loop, "wall_time_ratio": ratio, "total_time_s": total,
            "total_time_ratio": total / mono_total if mono_total and finished
            else None,
            "errors": metrics, "error_growth": growth[0],
            "late_force_error": growth[1], "diverged_at": diverged_at,
            "stopped_at": stopped_at,
        })
        series_all.append((f"{label}, H={k}dt", t_common, series))
    table: dict[str, Any] = {
        "scenario": str(scenario_path), "overrides": list(ov), "dt": dt, "jobs": jobs,
        "duration": float(ref_summary["duration"]), "middle_span": span, "rail_x": rail_x,
        "tol": tol, "max_iter": max_iter, "reference_tol": reference_tol,
        "channels": channels,
        "aggregation": "channels of a quantity pooled: max_rel = max|Δ| / max|ref|, "
                       "rms_rel = RMS(Δ) / RMS(ref), Δ on the rows t = k·H common to both "
                       "runs (matched by step index), ref max/RMS over all reference rows",
        "monolithic": {"wall_time_s": mono_loop, "total_time_s": mono_total,
                       "newton_iterations_mean": ref_summary.get("newton_iterations_mean"),
                       "folder": str(out / "monolithic")},
        "runs": runs,
        "orders": observed_orders(runs),
    }
    if plots:
        from .compare_plots import plot_errors, plot_overlay

        table["plots"] = [plot_overlay(out / "overlay.png", ref, channels, runs),
                          plot_errors(out / "error.png", series_all, runs, tol=tol)]
    (out / "compare.json").write_text(json.dumps(_jsonable(table), indent=1),
                                      encoding="utf-8")
    (out / "compare.md").write_text(render_markdown(table), encoding="utf-8")
    return table


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None if math.isnan(o) else ("inf" if o > 0 else "-inf")
    return o


def _fmt(v: Any, spec: str = ".3g") -> str:
    if v is None:
        return "–"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    return format(v, spec)


def render_markdown(table: dict[str, Any]) -> str:
    """compare.md: settings, the error table, iterations and cost, observed orders."""
    lines = [f"# Coupling schemes against the monolithic reference: {table['scenario']}", "",
             f"dt = {table['dt']:g} s, duration {table['duration']:g} s; iterative tol "
             f"{table['tol']:g}, max_iter {table['max_iter']}; monolithic Newton tolerance "
             f"{table['reference_tol']:g} of the static wheel load; monolithic wall time "
             f"{table['monolithic']['wall_time_s']:.2f} s (time loop)"
             + (f"; the runs went {table['jobs']} at a time, each in a process of its own "
                "(wall times measured side by side)" if table.get("jobs", 1) > 1 else "")
             + ".", "",
             f"Errors: {table['aggregation']}. Quantities: "
             + "; ".join(f"`{q}` = {QUANTITIES[q][0]} ({', '.join(c) or 'not available'})"
                         for q, c in table["channels"].items()) + ".", "",
             "## Maximum relative error (max |Δ| / max |ref|) and RMS relative error", ""]
    qs = list(QUANTITIES)
    lines.append("| scheme | H | " + " | ".join(f"{q} max | {q} rms" for q in qs) + " |")
    lines.append("|---|---|" + "---|---|" * len(qs))
    for r in table["runs"]:
        cells = []
        for q in qs:
            e = r["errors"][q]
            cells += [_fmt(e["max_rel"]), _fmt(e["rms_rel"])]
        lines.append(f"| {r['label']} | {r['H_over_dt']} dt | " + " | ".join(cells) + " |")
    lines += ["", "## Iterations, cost, stability", "",
              "| scheme | H (s) | H/dt | iterations mean | max | wall (s) | ratio to "
              "monolithic | total ratio | stable | error growth | note |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table["runs"]:
        lines.append(
            f"| {r['label']} | {r['H']:.4g} | {r['H_over_dt']} | {_fmt(r['mean_iterations'])} "
            f"| {_fmt(r['max_iterations'], 'd') if r['max_iterations'] is not None else '–'} "
            f"| {r['wall_time_s']:.2f} | {_fmt(r['wall_time_ratio'])} "
            f"| {_fmt(r['total_time_ratio'])} | {'stable' if r['stable'] else 'unstable'} "
            f"| {_fmt(r['error_growth'])} | {r['reason'].replace('|', '/')[:160]} |")
    lines += ["", "Wall time: the co-simulation's stepping loop; ratio: its wall time per "
              "simulated second against the monolithic time loop's (fair for runs stopped "
              "early); total ratio (finished runs): with FMU instantiation and "
              "initialization against the monolithic run with its model build.", ""]
    if table["orders"]:
        lines += ["## Observed order (log–log slope of max_rel against H, stable runs)", "",
                  "| scheme | " + " | ".join(qs) + " |", "|---|" + "---|" * len(qs)]
        for label, sl in table["orders"].items():
            lines.append(f"| {label} | " + " | ".join(_fmt(sl.get(q), ".2f") for q in qs)
                         + " |")
        lines.append("")
    if table.get("plots"):
        lines += ["Plots: " + ", ".join(f"`{Path(p).name}`" for p in table["plots"]), ""]
    return "\n".join(lines)
