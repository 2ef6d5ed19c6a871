"""Cost of the FMI layer around the two models, on the paper case.

    python benchmarks/fmu_overhead.py [--scenario scenarios/paper.toml] [--steps 100]

Builds (or reuses) Vehicle.fmu and TrackBridge.fmu for the scenario (orchestrator.fmus),
loads them with orchestrator.fmi and prints:

* per-call costs: fmi2SetReal of all inputs, fmi2GetReal of the coupled outputs and of all
  outputs (with monitors), fmi2DoStep beyond the model step, fmi2GetFMUstate +
  fmi2SetFMUstate (+ free), fmi2SerializeFMUstate / fmi2DeSerializeFMUstate and the size;
  with ``--partials`` (FMUs built with their partial-derivative outputs, as
  ``iterative:jacobian`` uses them) also fmi2GetReal of all partial derivatives, which the
  scheme reads once per step;
* the share of the FMI layer in one coupled paper-case step: the same explicit (Jacobi)
  exchange run once through the FMUs and once with the model objects in-process
  (VehicleModel and TrackBridgeStepper, the code the FMUs wrap), both from the static state
  of the FMUs' defaults; the difference per step is the FMI overhead.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fmu_track_bridge.stepping import TrackBridgeStepper
from fmu_vehicle import make_vehicle
from orchestrator import scenario as scn
from orchestrator.fmi import Slave, load_slave, parse_partial
from orchestrator.fmu_build import ensure_fmus

ROOT = Path(__file__).resolve().parents[1]
RAIL = ("z", "vz", "y", "vy", "phi")


def per_call(f: Callable[[], object], n: int) -> float:
    """Mean wall time (s) of f over n calls (after one warm-up call)."""
    f()
    t = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t) / n


def interface(V: Slave, T: Slave) -> tuple[list[int], list[int], list[int], list[int]]:
    """Value references: vehicle outputs → track inputs, track outputs → vehicle inputs."""
    v2t = [n for n in V.names("output") if n in set(T.names("input"))]
    t2v = [n for n in T.names("output") if n in set(V.names("input"))]
    return ([V.vr(n) for n in v2t], [T.vr(n) for n in v2t],
            [T.vr(n) for n in t2v], [V.vr(n) for n in t2v])


class FmuLoop:
    """Jacobi steps through FMI, continuing from the state the FMUs are in."""

    def __init__(self, V: Slave, T: Slave, dt: float) -> None:
        self.V, self.T, self.dt = V, T, dt
        self.vo, self.ti, self.to, self.vi = interface(V, T)
        self.u_t, self.u_v = V.get_real_vr(self.vo), T.get_real_vr(self.to)
        self.t_v = self.t_t = 0.0

    def run(self, steps: int) -> None:
        V, T = self.V, self.T
        for _ in range(steps):
            V.set_real_vr(self.vi, self.u_v)
            T.set_real_vr(self.ti, self.u_t)
            a = time.perf_counter()
            V.do_step(V.time, self.dt)
            b = time.perf_counter()
            T.do_step(T.time, self.dt)
            self.t_t += time.perf_counter() - b
            self.t_v += b - a
            self.u_t, self.u_v = V.get_real_vr(self.vo), T.get_real_vr(self.to)


class DirectLoop:
    """The same exchange with the model objects in-process (the code the FMUs wrap), from
    the same initialization as the FMUs' default inputs: two sweeps (vehicle static on the
    rail the track gives under the vehicle's static forces)."""

    def __init__(self, sc: dict) -> None:
        self.veh = veh = make_vehicle(sc)
        self.tb = tb = TrackBridgeStepper.from_params(sc, veh.n_wheelsets)
        self.dt = float(sc["simulation"]["dt"])
        Fz, Fy = veh.wheel_forces()
        self.rail = tb.initialize(veh.contact_x(0.0), Fz, Fy)
        veh.reset_static(self.rail)
        self.F = veh.wheel_forces()
        tb.initialize(veh.contact_x(0.0), *self.F)
        self.n = 0
        self.t_v = self.t_t = 0.0

    def run(self, steps: int) -> None:
        veh, tb, dt = self.veh, self.tb, self.dt
        for _ in range(steps):
            self.n += 1
            x = veh.contact_x(self.n * dt)
            a = time.perf_counter()
            veh.trial_step(dt, self.rail)
            veh.commit()
            veh.monitors()
            b = time.perf_counter()
            rail = tb.trial_step(dt, x, *self.F)
            tb.commit()
            tb.monitors()
            self.t_t += time.perf_counter() - b
            self.t_v += b - a
            self.F = veh.wheel_forces()
            self.rail = rail


def interleaved(fmu: FmuLoop, direct: DirectLoop, steps: int, block: int = 10
                ) -> tuple[float, float]:
    """Median time per step (s) of the FMU loop and of the direct loop, run in alternating
    blocks (the machine's load then affects both alike)."""
    tf, td = [], []
    for _ in range(max(1, steps // block)):
        t = time.perf_counter()
        fmu.run(block)
        tf.append((time.perf_counter() - t) / block)
        t = time.perf_counter()
        direct.run(block)
        td.append((time.perf_counter() - t) / block)
    return float(np.median(tf)), float(np.median(td))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.toml")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--partials", action="store_true",
                    help="FMUs with partial-derivative outputs; time reading them too")
    args = ap.parse_args(argv)
    sc = scn.load(args.scenario)
    dt = float(sc["simulation"]["dt"])
    t = time.perf_counter()
    paths = ensure_fmus(args.scenario, partials=args.partials)
    print(f"FMUs for {args.scenario.name}: {time.perf_counter() - t:.1f} s (build or cache)")
    t = time.perf_counter()
    V = load_slave(paths["Vehicle"], "vehicle")
    T = load_slave(paths["TrackBridge"], "track_bridge")
    V.setup(initialize=False)
    T.setup(initialize=False)
    vo, ti, to, vi = interface(V, T)
    # initialization as in the direct loop: two sweeps, then exit
    T.set_real_vr(ti, V.get_real_vr(vo))
    V.set_real_vr(vi, T.get_real_vr(to))
    T.set_real_vr(ti, V.get_real_vr(vo))
    T.get_real_vr(to)
    V.exit_initialization()
    T.exit_initialization()
    print(f"load + initialize both FMUs: {time.perf_counter() - t:.2f} s")

    nw = len(vo) // 5
    v_all = [V.vr(n) for n in V.names("output")]
    t_all = [T.vr(n) for n in T.names("output")]
    n = args.calls
    u_v, u_t = V.get_real_vr(vi), T.get_real_vr(ti)
    rows = [
        (f"vehicle setReal, {len(vi)} rail inputs", per_call(lambda: V.set_real_vr(vi, u_v), n)),
        (f"vehicle getReal, {len(vo)} coupled outputs", per_call(lambda: V.get_real_vr(vo), n)),
        (f"vehicle getReal, all {len(v_all)} outputs", per_call(lambda: V.get_real_vr(v_all), n)),
        (f"track setReal, {len(ti)} force inputs", per_call(lambda: T.set_real_vr(ti, u_t), n)),
        (f"track getReal, {len(to)} coupled outputs", per_call(lambda: T.get_real_vr(to), n)),
        (f"track getReal, all {len(t_all)} outputs", per_call(lambda: T.get_real_vr(t_all), n)),
    ]

    if args.partials:
        for name, s in (("vehicle", V), ("track", T)):
            pv = [s.vr(p) for p in s.names("output") if parse_partial(p)]
            rows.append((f"{name} getReal, all {len(pv)} partial derivatives",
                         per_call(lambda s=s, pv=pv: s.get_real_vr(pv), max(20, n // 10))))

    def state_cycle(s: Slave) -> None:
        st = s.get_state()
        s.set_state(st)
        s.free_state(st)

    for name, s in (("vehicle", V), ("track", T)):
        rows.append((f"{name} get + set + free FMU state", per_call(lambda s=s: state_cycle(s),
                                                                    max(20, n // 20))))
        blob = s.serialize_state()
        rows.append((f"{name} serialize state ({len(blob) / 1024:.0f} KiB)",
                     per_call(lambda s=s: s.serialize_state(), 20)))
        rows.append((f"{name} deserialize + set + free",
                     per_call(lambda s=s, b=blob: state_cycle_from(s, b), 20)))
    print(f"\nper call ({nw} wheelsets; mean of {n} calls):")
    for label, sec in rows:
        print(f"  {label:44s} {sec * 1e6:10.1f} µs")

    loop, direct = FmuLoop(V, T, dt), DirectLoop(sc)
    fmi_step, model_step = interleaved(loop, direct, args.steps)
    k = max(1, args.steps // 10) * 10
    over = fmi_step - model_step
    exchange = sum(sec for label, sec in rows[:6] if "coupled" in label or "inputs" in label)
    print(f"\ncoupled Jacobi step (dt = {dt:g} s), median of blocks of 10 steps, {k} steps "
          "each, run alternately:")
    print(f"  in-process models        {model_step * 1e3:8.3f} ms  (mean: vehicle "
          f"{direct.t_v / k * 1e3:.3f} ms, track-bridge {direct.t_t / k * 1e3:.3f} ms, "
          "monitors included)")
    print(f"  through the two FMUs     {fmi_step * 1e3:8.3f} ms  (mean fmi2DoStep: vehicle "
          f"{loop.t_v / k * 1e3:.3f} ms, track-bridge {loop.t_t / k * 1e3:.3f} ms)")
    print(f"  FMI overhead             {over * 1e3:8.3f} ms = {100 * over / fmi_step:.1f} % of "
          "the FMU step")
    print(f"    of which set/get of the {len(vi) + len(ti)} coupled inputs and outputs "
          f"{exchange * 1e3:.3f} ms = {100 * exchange / fmi_step:.1f} %")
    V.free()
    T.free()
    return 0


def state_cycle_from(s: Slave, blob: bytes) -> None:
    st = s.deserialize_state(blob)
    s.set_state(st)
    s.free_state(st)


if __name__ == "__main__":
    raise SystemExit(main())
