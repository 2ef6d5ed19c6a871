"""The paper's case run monolithically, with and without matrix truncation (paper §2.4).

Prints, from one run of this script:

* wall time of the truncated run (set-up + time loop) and of the untruncated run, and their
  ratio (the paper: 321 s vs 1680 s on an i7-10700K);
* the one-solve floor measured in lockstep with the truncated run (after every step, a solve
  and two mat-vecs on its current window, timed apart): the ratio least affected by the
  machine's drifting speed;
* two linear-algebra floors on the same window matrices as the truncated run: the
  one-solve floor (per step one solve with the window's Newmark matrix and the two mat-vecs
  of its right-hand side: the least a Newmark step costs) and the full floor (the run's
  factorizations, compliance-column solves and step solves, 2 mat-vecs per step), and the
  ratio of the truncated run's time loop to each;
* with ``--spans10``: the same truncated run on 10 spans, per-step time against 3 spans
  (cost should grow with the train, not the bridge), also each against its own paired
  floor (the ratio of the two ratios does not drift with the machine's speed).

Usage: ``python benchmarks/paper_case.py [--duration S] [--skip-full] [--spans10] [--set K=V]``
(``--duration`` shortens every run to S seconds of simulated time).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu_track_bridge.stepping import Window
from orchestrator.scenario import load
from orchestrator.scenario.layout import step_count
from orchestrator.solvers.monolithic import (
    MonolithicSolver,
    check_track_length,
    monolithic_duration,
)

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def timed_run(overrides: list[str], paired_floor: bool = False) -> dict:
    """Set up and run the monolithic solver on the paper scenario; timing and counters.
    ``paired_floor``: after every step (outside its timing) one floor step, a solve and two
    mat-vecs on the run's current window, timed apart: the floor measured in lockstep with
    the run, at the same moments of the machine's speed."""
    t0 = time.perf_counter()
    sc = load(SCENARIO, overrides)
    solver = MonolithicSolver.from_params(sc, str(SCENARIO))
    duration = monolithic_duration(sc, solver)
    check_track_length(sc, solver, duration)
    n_steps = step_count(duration, solver.dt)
    solver.initialize()
    setup = time.perf_counter() - t0
    tb = solver.track
    names = [c[0] for c in tb.channels()]
    peak = np.zeros(len(names))
    f_max = 0.0
    rng = np.random.default_rng(2)
    loop = paired = 0.0
    for _ in range(n_steps):
        t1 = time.perf_counter()
        solver.step()
        peak = np.maximum(peak, np.abs(tb.monitor_vector()))
        f_max = max(f_max, float(tb.F[..., 0].max()))
        t2 = time.perf_counter()
        loop += t2 - t1
        if paired_floor:                 # the floor's step right after, on the same window
            w = tb.window
            n = w.dofs.size
            if getattr(w, "_bench_xy", None) is None:
                w._bench_xy = rng.random((2, n))
            x, y = w._bench_xy
            t3 = time.perf_counter()
            w.factor.solve(w.M @ x + w.C @ y)
            paired += time.perf_counter() - t3
    return {"solver": solver, "setup": setup, "loop": loop, "paired_floor": paired,
            "steps": n_steps,
            "wall": setup + loop, "windows": tb.window_log,
            "iterations": float(np.mean(solver.stats.iterations)),
            "vehicle_calls": solver.stats.vehicle_calls, "dofs": tb.n,
            "peak": {**dict(zip(names, peak.tolist())), "wheel_Fz": f_max}}


def floor_loop(solver: MonolithicSolver, windows: list[dict]) -> tuple[float, float]:
    """(time of the bare loop, of which factorizations): per window, factor its Newmark
    matrix, solve its columns in one block, then per step 2 mat-vecs and its solves."""
    tb = solver.track
    rng = np.random.default_rng(0)
    total = factor = 0.0
    for st in windows:
        t0 = time.perf_counter()
        w = Window(tb, st["lo"], st["hi"])
        tf = time.perf_counter() - t0
        n = w.dofs.size
        x, y = rng.random(n), rng.random(n)
        t1 = time.perf_counter()
        if st["column_solves"]:
            B = np.zeros((n, st["column_solves"]))
            B[rng.integers(0, n, st["column_solves"]), np.arange(st["column_solves"])] = 1.0
            w.factor.solve(B)
        per_step = st["step_solves"] / max(st["steps"], 1)
        n_solves = 0
        for k in range(st["steps"]):
            r = w.M @ x + w.C @ y
            n_target = round((k + 1) * per_step)
            while n_solves < n_target:
                r = w.factor.solve(r)
                n_solves += 1
        total += tf + time.perf_counter() - t1
        factor += tf
    return total, factor


def one_solve_floor(solver: MonolithicSolver, windows: list[dict]) -> float:
    """Time of a bare loop of one solve and two mat-vecs per step on the run's windows (the
    factorizations not timed)."""
    tb = solver.track
    rng = np.random.default_rng(1)
    total = 0.0
    for st in windows:
        w = Window(tb, st["lo"], st["hi"])
        n = w.dofs.size
        x, y = rng.random(n), rng.random(n)
        t1 = time.perf_counter()
        for _ in range(st["steps"]):
            w.factor.solve(w.M @ x + w.C @ y)
        total += time.perf_counter() - t1
    return total


def report(name: str, r: dict) -> None:
    print(f"{name}: {r['steps']} steps, {r['dofs']} DOFs, set-up {r['setup']:.2f} s, "
          f"loop {r['loop']:.2f} s ({1e3 * r['loop'] / r['steps']:.3f} ms/step), "
          f"total {r['wall']:.2f} s; Newton iterations/step {r['iterations']:.2f}, "
          f"vehicle calls {r['vehicle_calls']}")
    for st in r["windows"]:
        print(f"   window [{st['lo']:7.2f}, {st['hi']:7.2f}] m: {st['dofs']:6d} DOFs, "
              f"{st['steps']:5d} steps, {st['step_solves']:5d} step solves, "
              f"{st['column_solves']:4d} column solves ({st['columns_kept']} kept), "
              f"factor {1e3 * st['factor_time_s']:.0f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time of every run (default: the whole passage)")
    ap.add_argument("--skip-full", action="store_true", help="skip the untruncated run")
    ap.add_argument("--spans10", action="store_true", help="also run 10 spans")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="SECTION.KEY=VALUE",
                    help="scenario override for every run, e.g. truncation.boundary_length=10")
    args = ap.parse_args()
    common = ["output.rail_x=[149.0]", *args.overrides]   # rail at the middle of span 2
    if args.duration is not None:
        common.append(f"simulation.duration={args.duration}")
    with tempfile.TemporaryDirectory():
        tr = timed_run(common + ["truncation.enabled=true"], paired_floor=True)
        report("truncated", tr)
        n = tr["steps"]
        print(f"one-solve floor in lockstep with the run (after every step, on its window): "
              f"{tr['paired_floor']:.2f} s ({1e3 * tr['paired_floor'] / n:.3f} ms/step); "
              f"truncated loop / paired one-solve floor = {tr['loop'] / tr['paired_floor']:.2f}")
        floor, factor = floor_loop(tr["solver"], tr["windows"])
        one = one_solve_floor(tr["solver"], tr["windows"])
        loop_total = tr["loop"] + sum(w["factor_time_s"] for w in tr["windows"][1:])
        print(f"one-solve floor (1 solve + 2 mat-vecs per step, same windows): {one:.2f} s "
              f"({1e3 * one / n:.3f} ms/step); truncated loop / one-solve floor = "
              f"{tr['loop'] / one:.2f}")
        print(f"full linear-algebra floor (same windows, factorizations, column and step "
              f"solves, 2 mat-vecs per step): {floor:.2f} s (factorizations {factor:.2f} s); "
              f"truncated loop with its factorizations / full floor = {loop_total / floor:.2f}")
        if not args.skip_full:
            full = timed_run(common + ["truncation.enabled=false"])
            report("untruncated", full)
            print(f"wall time without / with truncation: {full['wall']:.2f} / "
                  f"{tr['wall']:.2f} s = {full['wall'] / tr['wall']:.2f}")
            for k in ("rail.left.x=149.0.uz", "bridge.span2.mid.uz", "bridge.span2.mid.az",
                      "wheel_Fz"):
                a, b = tr["peak"][k], full["peak"][k]
                print(f"   peak {k}: truncated {a:.6g}, untruncated {b:.6g}, "
                      f"difference {100 * (a - b) / b:+.3f} %")
        if args.spans10:
            ten = timed_run(common + ["truncation.enabled=true", "bridge.n_spans=10"],
                            paired_floor=True)
            report("truncated, 10 spans", ten)
            a = tr["loop"] / tr["steps"]
            b = ten["loop"] / ten["steps"]
            print(f"per-step time 10 spans / 3 spans: {1e3 * b:.3f} / {1e3 * a:.3f} ms = "
                  f"{b / a:.2f}; each against its own paired one-solve floor: "
                  f"{ten['loop'] / ten['paired_floor']:.2f} / "
                  f"{tr['loop'] / tr['paired_floor']:.2f} = "
                  f"{(ten['loop'] / ten['paired_floor']) / (tr['loop'] / tr['paired_floor']):.2f}"
                  " (the machine's drift between the two runs taken out)")


if __name__ == "__main__":
    main()
