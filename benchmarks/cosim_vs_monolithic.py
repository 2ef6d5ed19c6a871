"""Co-simulation against the monolithic solver on the paper's case (issue 7, "Cost" and
"Explicit schemes").

Prints, from one run of this script:

* the wall time of the monolithic run (model build + time loop, at the scenario's Newton
  tolerance unless ``--reference-tol``);
* for each converged iterative co-simulation (default ``iterative:jacobian``, ``iqn-imvj``,
  ``aitken``, ``iqn-ils``, all ``:reverse``, at ``--tol 1e-8``, H = dt, same truncation;
  ``--repeat N``: the fastest of N interleaved runs of each; the FMUs are built from
  the same scenario): its wall time (stepping loop; and with FMU instantiation and the
  coupled static initialization), the ratio to the monolithic run (target ≤ 1.5), the mean
  and maximum iterations (FMU sweeps) per macro step, and its largest relative difference
  from the monolithic run (wheel forces, bridge mid-span uz);
* with ``--paired``: each iterative scheme and the monolithic solver advanced in lockstep
  in one process, timed separately (the fairest ratio on a machine whose speed drifts);
* with ``--breakdown`` (and ``--paired``): where the co-simulation step's time goes (doStep
  of each FMU, FMU states, getReal/setReal, the interface Jacobian, recording, the master's
  rest; :class:`Breakdown`), each also as a multiple of the monolithic step;
* with ``--matched``: the same paired timing at the monolithic Newton's convergence criterion
  (every force residual below its tolerance × the static wheel load, :func:`matched`), with
  both runs' differences from a monolithic run 1 000 times tighter;
* for each explicit scheme (default ``jacobi``, ``gauss-seidel``): the largest stable H,
  found by doubling H from dt until a run is unstable (diverged, a wheel-force error above
  half the peak force, or one growing tenfold: :func:`orchestrator.compare.stability`), and
  where it became
  unstable; then whether the first iterative scheme (``--beyond``) is stable at that H
  (when it is above dt: at H = dt the iterative runs above answer it).

Usage: ``python benchmarks/cosim_vs_monolithic.py [--scenario FILE] [--duration S]
[--set K=V] [--tol 1e-8] [--paired [--breakdown]] [--matched] [--repeat N] [--json PATH]``
(``--explicit none`` skips the explicit schemes) (``--duration`` shortens every run to
S seconds of simulated time; the full paper case takes about a minute monolithically and much
longer co-simulated). Timings are wall-clock and noisy on a shared machine (±30 % between
runs measured): ``--repeat`` takes the fastest of N interleaved runs of each.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator import scenario as scn
from orchestrator.apps.compare import (
    compare_overrides,
    error_metrics,
    quantity_channels,
    stability,
)
from orchestrator.apps.cosim import VEHICLE, default_floors, run_cosim
from orchestrator.io.results import ResultWriter, read_results
from orchestrator.solvers.monolithic import MonolithicSolver, run_monolithic

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def _cosim(args: argparse.Namespace, ov: list[str], scheme: str, H: float, out: Path,
           ref: tuple, channels: dict, dt: float) -> dict[str, Any]:
    """One co-simulation run with its errors against the reference and its verdict."""
    s = run_cosim(args.scenario, ov, scheme, H=H, tol=args.tol, max_iter=args.max_iter,
                  out_dir=out, fmu_cache=args.fmu_cache, plots=False, check=False)
    metrics, _, _, growth = error_metrics(ref, read_results(out), dt, channels)
    stable, reason = stability(s, metrics, growth)
    return {"scheme": scheme, "H": H, "H_over_dt": int(round(H / dt)), "status": s["status"],
            "stable": stable, "reason": reason, "loop_time_s": s.get("loop_time_s") or 0.0,
            "setup_time_s": (s.get("init_time_s") or 0.0) + (s.get("static_init_time_s")
                                                               or 0.0),
            "mean_iterations": s.get("mean_iterations"),
            "max_iterations": s.get("max_iterations"), "steps_done": s.get("steps_done"),
            "errors": metrics, "error_growth": growth[0]}


#: the model classes inside the FMUs and their calls that :class:`Breakdown` times as physics
MODEL_CALLS = {
    "fmu_track_bridge.stepping": ("TrackBridgeStepper", (
        "trial_step", "commit", "get_state", "set_state", "monitor_vector", "last_compliance",
        "rail_outputs")),
    "fmu_vehicle.model": ("VehicleModel", (
        "trial_step", "commit", "get_state", "set_state", "monitor_vector", "last_jacobian",
        "wheel_forces", "contact_x")),
}


class Breakdown:
    """Where the time of a paired co-simulation step goes: timers around the master's FMU
    calls (:class:`orchestrator.fmi.Slave`) and around its interface Jacobian and recording
    (:class:`orchestrator.master.loop.Loop`), installed for one run. A call counts in the
    part of the outermost timed call it is made in (the partial derivatives read for the
    Jacobian count there, not as getReal); the monolithic steps made inside the recording
    callback are left out. Steps 2… are timed (the first includes one-time work).

    Beside the parts, the time spent inside the models' own calls (:data:`MODEL_CALLS`) of
    the FMUs' copies of the model code: the physics of the step; the rest of the step is
    the FMI layer, the FMU runtime and the master."""

    def __init__(self) -> None:
        from orchestrator.fmi import Slave
        from orchestrator.master.loop import Loop

        self.parts: dict[str, float] = {}
        self.on = False
        self._outer: str | None = None
        self._excluded = 0.0
        self._patches: list[tuple[type, str, Any]] = []
        self.steps, self._start, self._last = 0, 0.0, 0.0
        self._mono = self._mono_last = 0.0     # monolithic time since step 1, its last step
        self._wrap(Slave, "do_step", lambda o: f"doStep {o.instance_name}")
        for name in ("get_state", "set_state", "free_state"):
            self._wrap(Slave, name, "get/set/free FMU state")
        self._wrap(Slave, "set_real_vr", "setReal (coupled inputs)")
        self._wrap(Slave, "get_real_vr", "getReal (coupled outputs)")
        self._wrap(Loop, "interface_jacobian", "partials read + interface Jacobian")
        self._wrap(Loop, "record_row", "recording (monitors read, checks, results file)")
        self.model = 0.0                  # inside the FMUs' model calls (s)
        self._in_model = False

    def _wrap(self, cls: type, name: str, part: Any) -> None:
        orig = getattr(cls, name)
        bd = self

        def timed(obj: Any, *a: Any, **k: Any) -> Any:
            if not bd.on or bd._outer is not None:
                return orig(obj, *a, **k)
            bd._outer = part(obj) if callable(part) else part
            ex0, t0 = bd._excluded, time.perf_counter()
            try:
                return orig(obj, *a, **k)
            finally:
                key = bd._outer
                bd.parts[key] = (bd.parts.get(key, 0.0) + time.perf_counter() - t0
                                 - (bd._excluded - ex0))
                bd._outer = None

        self._patches.append((cls, name, orig))
        setattr(cls, name, timed)

    def _wrap_models(self) -> None:
        """Time the model calls of the FMUs' copies of the model code (modules loaded by
        the FMUs under their own package, ``ttbi_<kind>_<key>.…``; the monolithic solver's
        own modules are not touched)."""
        bd = self
        for name, module in list(sys.modules.items()):
            for suffix, (cls_name, calls) in MODEL_CALLS.items():
                if not (name.startswith("ttbi_") and name.endswith("." + suffix)):
                    continue
                cls = getattr(module, cls_name)
                for call in calls:
                    orig = getattr(cls, call)

                    def timed(obj: Any, *a: Any, _orig: Any = orig, **k: Any) -> Any:
                        if not bd.on or bd._in_model:
                            return _orig(obj, *a, **k)
                        bd._in_model = True
                        t0 = time.perf_counter()
                        try:
                            return _orig(obj, *a, **k)
                        finally:
                            bd.model += time.perf_counter() - t0
                            bd._in_model = False

                    self._patches.append((cls, call, orig))
                    setattr(cls, call, timed)

    def step_started(self, n: int) -> None:
        """Called at the start of the monolithic step after macro step n."""
        now = time.perf_counter()
        if n == 1:
            self._wrap_models()
            self.on, self._start = True, now
        self._last, self.steps = now, n - 1

    def mono_time(self, seconds: float) -> None:
        """The monolithic step just made took ``seconds``."""
        self._excluded += seconds
        if self.on:
            self._mono += seconds
            self._mono_last = seconds

    def close(self) -> dict[str, float]:
        """Remove the timers; ms per step of each part, the master's rest and the total."""
        for cls, name, orig in reversed(self._patches):
            setattr(cls, name, orig)
        n = max(self.steps, 1)
        # the monolithic steps between the first and the last timed point: all but the last
        total = self._last - self._start - (self._mono - self._mono_last)
        out = {k: 1e3 * v / n for k, v in sorted(self.parts.items(), key=lambda kv: -kv[1])}
        out["master (iteration, extrapolation, checks, the rest)"] = (
            1e3 * total / n - sum(out.values()))
        out["co-simulation step (steps 2…)"] = 1e3 * total / n
        out["of which inside the models' calls (physics)"] = 1e3 * self.model / n
        out["of which the FMI layer, FMU runtime and master"] = 1e3 * (total - self.model) / n
        return out


def paired(args: argparse.Namespace, ov: list[str], ref_sc: dict, scheme: str,
           out: Path, *, tol: float | None = None, floors: dict[str, float] | None = None,
           tag: str = "paired", breakdown: bool = False) -> dict[str, Any]:
    """The co-simulation and the monolithic solver advanced in lockstep in one process: after
    each macro step (H = dt) the monolithic solver makes its step (with its monitors and a
    results row, as ``ttbi run`` does), timed on its own. Both thus run under the same
    machine conditions, which drift by up to ±40 % over a minute on a shared machine.
    ``tol`` (default ``--tol``) and ``floors`` (default: the master's) of the co-simulation;
    its results go to ``out/<scheme>_<tag>``; ``breakdown``: also where the co-simulation's
    time goes (:class:`Breakdown`; its timers add about 1 µs per timed call, some 35 calls
    per step: under 0.5 % of a step)."""
    solver = MonolithicSolver.from_params(ref_sc, args.scenario)
    solver.initialize()
    names, units, desc = solver.channel_names()
    writer = ResultWriter(out / "monolithic_paired", names, units, desc)
    clock = {"mono": 0.0, "steps": 0}

    bd = Breakdown() if breakdown else None

    def hook(n: int) -> None:
        if bd is not None:
            bd.step_started(n)
        t0 = time.perf_counter()
        it = solver.step()
        writer.write(n * solver.dt, solver.row(it))
        dt = time.perf_counter() - t0
        clock["mono"] += dt
        clock["steps"] += 1
        if bd is not None:
            bd.mono_time(dt)

    try:
        with writer:
            s = run_cosim(args.scenario, ov, scheme, tol=args.tol if tol is None else tol,
                          max_iter=args.max_iter, floors=floors,
                          out_dir=out / f"{scheme.replace(':', '_')}_{tag}",
                          fmu_cache=args.fmu_cache, plots=False, check=False, step_hook=hook)
    finally:
        parts = bd.close() if bd is not None else None
    cosim = s["loop_time_s"] - clock["mono"]
    n = clock["steps"]
    return {"scheme": scheme, "steps": n, "monolithic_s": clock["mono"], "cosim_s": cosim,
            "out": str(out / f"{scheme.replace(':', '_')}_{tag}"),
            "ratio": cosim / clock["mono"] if clock["mono"] else None,
            "mean_iterations": s.get("mean_iterations"), "status": s["status"],
            "breakdown_ms_per_step": parts}


def matched(args: argparse.Namespace, ov: list[str], ref_sc: dict, ref: tuple, mono: dict,
            channels: dict, iterative: list[str], out: Path, dt: float,
            record: dict[str, Any]) -> None:
    """Paired timing at the monolithic Newton's own convergence criterion.

    The monolithic Newton stops when every wheel–rail force residual is below
    tol_m × P0 (P0 the static wheel load). The master's relative residual scales each force
    group by its largest |value| (floored at 1e-3 P0), so at the same ``tol`` its test on
    the lateral forces is up to 1 000 times stricter. Here the force groups are floored at
    P0 and the co-simulation's tolerance is tol_m × P0 / max |Fz| (max over the reference
    run): every force's test is then at least as strict as the monolithic one. Both runs
    are compared with a monolithic run at tol_m / 1000.
    """
    from fmu_vehicle import make_vehicle

    P0 = float(make_vehicle(dict(ref_sc)).static_wheel_load)
    rn, rd = ref
    peak = float(np.max(np.abs(rd[:, [rn.index(c) for c in channels["wheel_force"]]])))
    tol_m = float(mono["tolerance"])
    tol_c = tol_m * P0 / max(peak, P0)
    floors = dict(default_floors(ref_sc))
    floors[f"{VEHICLE}:Fz"] = floors[f"{VEHICLE}:Fy"] = P0
    tight_sc = scn.load(args.scenario, list(ov) + [f"solver.tolerance={tol_m * 1e-3!r}"])
    run_monolithic(tight_sc, out / "monolithic_tight", args.scenario)
    tight = read_results(out / "monolithic_tight")
    e_mono = error_metrics(tight, ref, dt, channels)[0]
    print(f"\npaired timing at the monolithic criterion (force scales floored at P0 = "
          f"{P0:.6g} N, tol {tol_m:g} × P0 / max|Fz| = {tol_c:.3g}); max rel. difference "
          f"Fz / uz from a monolithic run at tol {tol_m * 1e-3:g}:")
    print(f"  {'monolithic at tol ' + format(tol_m, 'g'):<28} "
          f"{e_mono['wheel_force']['max_rel'] or 0:.2e} / "
          f"{e_mono['bridge_uz']['max_rel'] or 0:.2e}")
    for scheme in iterative:
        p = paired(args, ov, ref_sc, scheme, out, tol=tol_c, floors=floors, tag="matched")
        e = error_metrics(tight, read_results(p["out"]), dt, channels)[0]
        p.update(tol=tol_c, floors=floors, errors_vs_tight=e, monolithic_errors_vs_tight=e_mono)
        record.setdefault("matched", []).append(p)
        print(f"  {scheme:<28} {p['steps']} steps: co-simulation {p['cosim_s']:.2f} s, "
              f"monolithic {p['monolithic_s']:.2f} s, ratio {p['ratio']:.2f} "
              f"({p['mean_iterations'] or 0:.2f} sweeps/step, {p['status']}); "
              f"{e['wheel_force']['max_rel'] or 0:.2e} / {e['bridge_uz']['max_rel'] or 0:.2e}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(SCENARIO), help="scenario (default paper.toml)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="simulated time of every run (s; default: the scenario's)")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE", help="scenario override, repeatable")
    ap.add_argument("--tol", type=float, default=1e-8, help="iterative tolerance (1e-8)")
    ap.add_argument("--max-iter", type=int, default=50, help="sweeps per step at most (50)")
    ap.add_argument("--iterative",
                    default="iterative:jacobian:reverse,iterative:iqn-imvj:reverse,"
                            "iterative:aitken:reverse,iterative:iqn-ils:reverse",
                    help="iterative schemes timed at H = dt (comma-separated)")
    ap.add_argument("--explicit", default="jacobi,gauss-seidel",
                    help="explicit schemes whose largest stable H is searched")
    ap.add_argument("--max-doublings", type=int, default=6,
                    help="H = dt·2^k up to k = this (default 6: 64 dt)")
    ap.add_argument("--beyond", default=None,
                    help="iterative scheme run at the H where an explicit one failed "
                         "(default: the first of --iterative; 'none' to skip)")
    ap.add_argument("--reference-tol", type=float, default=None,
                    help="Newton tolerance of the monolithic run (default: the scenario's)")
    ap.add_argument("--out", default=None, help="folder of the runs (default: temporary)")
    ap.add_argument("--fmu-cache", default=None, help="FMU build cache")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write the numbers")
    ap.add_argument("--paired", action="store_true",
                    help="also time each iterative scheme in lockstep with the monolithic "
                         "solver in one process (see paired())")
    ap.add_argument("--breakdown", action="store_true",
                    help="with --paired: also print where the co-simulation step's time goes "
                         "(see Breakdown)")
    ap.add_argument("--matched", action="store_true",
                    help="also time each iterative scheme paired at the monolithic Newton's "
                         "convergence criterion (see matched())")
    ap.add_argument("--repeat", type=int, default=1, metavar="N",
                    help="time the monolithic run and each iterative scheme N times, "
                         "interleaved, and report the fastest of each (default 1)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: must be ≥ 1")

    user = list(args.overrides)
    if args.duration is not None:
        user.append(f"simulation.duration={args.duration!r}")
    ov, sc, span, rail_x = compare_overrides(args.scenario, user)
    dt = float(sc["simulation"]["dt"])
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="cosim_bench_"))
    out.mkdir(parents=True, exist_ok=True)

    ref_ov = list(ov) + ([f"solver.tolerance={args.reference_tol!r}"]
                         if args.reference_tol is not None else [])
    ref_sc = scn.load(args.scenario, ref_ov)
    mono = run_monolithic(ref_sc, out / "monolithic", args.scenario)
    ref = read_results(out / "monolithic")
    channels = quantity_channels(ref[0], span, rail_x)
    iterative = [s for s in args.iterative.split(",") if s]
    # timings: the fastest of --repeat interleaved runs of each (the machine is shared; the
    # minimum is the least disturbed run)
    mono_loops = [mono["loop_time_s"]]
    cosim_runs: dict[str, list[dict[str, Any]]] = {s: [] for s in iterative}
    for rep in range(args.repeat):
        if rep:
            mono_loops.append(run_monolithic(ref_sc, out / f"monolithic_{rep}",
                                             args.scenario)["loop_time_s"])
        for scheme in iterative:
            cosim_runs[scheme].append(_cosim(args, ov, scheme, dt,
                                             out / f"{scheme.replace(':', '_')}_{rep}", ref,
                                             channels, dt))
    mono["loop_time_s"] = min(mono_loops)
    mono["time_per_step_s"] = mono["loop_time_s"] / mono["steps"]
    m_loop, m_total = mono["loop_time_s"], mono["loop_time_s"] + mono["build_time_s"]
    print(f"scenario {args.scenario} {' '.join(user)}: {mono['steps']} steps of {dt:g} s, "
          f"{mono['dofs']} DOFs, truncation {'on' if sc['truncation']['enabled'] else 'off'}")
    print(f"monolithic (Newton tol {mono['tolerance']:g}): time loop {m_loop:.2f} s "
          f"({1e3 * mono['time_per_step_s']:.2f} ms/step, {mono['newton_iterations_mean']:.2f} "
          f"Newton its/step), build {mono['build_time_s']:.2f} s, total {m_total:.2f} s"
          + (f"; loop times of the {args.repeat} runs "
             f"{', '.join(f'{t:.2f}' for t in mono_loops)} s" if args.repeat > 1 else ""))

    record: dict[str, Any] = {"scenario": args.scenario, "overrides": user, "dt": dt,
                              "monolithic": {"loop_time_s": m_loop, "total_time_s": m_total,
                                             "tolerance": mono["tolerance"]},
                              "iterative": [], "explicit": [], "beyond": [],
                              "repeat": args.repeat, "monolithic_loop_times_s": mono_loops}
    print(f"\nconverged iterative co-simulation, H = dt, tol {args.tol:g}:")
    print(f"{'scheme':<22} {'loop (s)':>9} {'ratio':>6} {'+setup (s)':>10} {'total ratio':>11} "
          f"{'its mean':>8} {'max':>4}  {'max rel. diff Fz / uz':>22}")
    print("(ratio: stepping time per step against the monolithic time loop's; total ratio: "
          "with FMU set-up and static initialization against build + loop, finished runs)")
    for scheme in iterative:
        runs = cosim_runs[scheme]
        r = min(runs, key=lambda q: q["loop_time_s"] / max(q["steps_done"] or 0, 1))
        r["loop_times_s"] = [q["loop_time_s"] for q in runs]
        done = r["steps_done"] or 0
        # per simulated step, so that a run that stopped early still gives the rate
        r["ratio"] = (r["loop_time_s"] / done) / (m_loop / mono["steps"]) if done else None
        r["total_ratio"] = (r["loop_time_s"] + r["setup_time_s"]) / m_total \
            if done == mono["steps"] else None
        record["iterative"].append(r)
        e = r["errors"]
        ratio = f"{r['ratio']:.2f}" if r["ratio"] is not None else "–"
        total = f"{r['total_ratio']:.2f}" if r["total_ratio"] is not None else "–"
        print(f"{scheme:<22} {r['loop_time_s']:>9.2f} {ratio:>6} "
              f"{r['setup_time_s']:>10.2f} {total:>11} "
              f"{r['mean_iterations'] or 0:>8.2f} {r['max_iterations'] or 0:>4}  "
              f"{e['wheel_force']['max_rel'] or 0:>10.2e} / {e['bridge_uz']['max_rel'] or 0:.2e}"
              + ("" if r["stable"] else f"  UNSTABLE: {r['reason']}"))

    if args.paired:
        print("\npaired timing (co-simulation and monolithic solver in lockstep, one process):")
        for scheme in iterative:
            p = paired(args, ov, ref_sc, scheme, out, breakdown=args.breakdown)
            record.setdefault("paired", []).append(p)
            print(f"  {scheme:<28} {p['steps']} steps: co-simulation {p['cosim_s']:.2f} s, "
                  f"monolithic {p['monolithic_s']:.2f} s, ratio {p['ratio']:.2f} "
                  f"({p['mean_iterations'] or 0:.2f} sweeps/step, {p['status']})")
            if p["breakdown_ms_per_step"]:
                mono_ms = 1e3 * p["monolithic_s"] / max(p["steps"], 1)
                print(f"    where a co-simulation step's time goes (ms/step; the monolithic "
                      f"step: {mono_ms:.3f} ms):")
                for part, ms in p["breakdown_ms_per_step"].items():
                    print(f"      {ms:7.3f}  {ms / mono_ms:5.2f}× mono  {part}")

    if args.matched:
        matched(args, ov, ref_sc, ref, mono, channels, iterative, out, dt, record)

    print(f"\nexplicit schemes, H doubled from dt (up to {2 ** args.max_doublings} dt):")
    failed_at: list[float] = []
    for scheme in [s for s in args.explicit.split(",") if s and s != "none"]:
        largest, where = None, None
        for k in range(args.max_doublings + 1):
            H = dt * 2 ** k
            r = _cosim(args, ov, scheme, H, out / f"{scheme}_{2 ** k}dt", ref, channels, dt)
            record["explicit"].append(r)
            print(f"  {scheme:<14} H = {2 ** k:>3} dt: {'stable' if r['stable'] else 'UNSTABLE'}"
                  f"  Fz max rel {r['errors']['wheel_force']['max_rel'] or 0:.3g}, "
                  f"uz {r['errors']['bridge_uz']['max_rel'] or 0:.3g}, error growth "
                  f"{r['error_growth'] if r['error_growth'] is not None else float('nan'):.3g}"
                  + ("" if r["stable"] else f" ({r['reason'][:110]})"))
            if not r["stable"]:
                where = H
                break
            largest = H
        record.setdefault("largest_stable_H", {})[scheme] = largest
        if where is not None:
            failed_at.append(where)
        print(f"  -> {scheme}: largest stable H = "
              + (f"{largest:g} s ({int(round(largest / dt))} dt)" if largest else "none")
              + (f"; unstable at H = {where:g} s ({int(round(where / dt))} dt)"
                 if where else f"; stable up to {2 ** args.max_doublings} dt"))

    beyond = args.beyond or (iterative[0] if iterative else "none")
    failed_at = [H for H in failed_at if H > 1.5 * dt]   # H = dt: the runs above
    if beyond != "none" and failed_at:
        print(f"\n{beyond} where the explicit schemes failed:")
        for H in sorted(set(failed_at)):
            r = _cosim(args, ov, beyond, H, out / f"beyond_{int(round(H / dt))}dt", ref,
                       channels, dt)
            record["beyond"].append(r)
            print(f"  H = {int(round(H / dt))} dt: {'stable' if r['stable'] else 'UNSTABLE'}, "
                  f"its {r['mean_iterations'] or 0:.2f}, Fz max rel "
                  f"{r['errors']['wheel_force']['max_rel'] or 0:.3g}, error growth "
                  f"{r['error_growth'] if r['error_growth'] is not None else float('nan'):.3g}"
                  + ("" if r["stable"] else f" ({r['reason'][:110]})"))
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1, default=str), encoding="utf-8")
    print(f"\nruns in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
