"""Run a vehicle over a rigid track (``track.type = "rigid"``): rail = irregularity only.

``simulate_rigid_track(sc, irregularity)`` is a generator of ``(t, {channel: value})`` rows,
the first at t = 0 (static equilibrium), then one per time step ``simulation.dt`` on the exact
grid t_n = n·dt. Channels are the vehicle model's monitors (SI units, z down, y right), e.g.
``car1.body.az``, ``car1.body.ay``, ``car1.bogie1.az``, ``wheelset1.az``,
``wheelset1.left.Fz``, ``wheelset1.right.Fy``, ``wheelset1.QP``, ``wheelset1.dPP``, plus
``wheelset<i>.x`` (contact position, m).

``irregularity``: ``f(x) -> {"z_left", "z_right", "y_left", "y_right"}`` with arrays (m) of
the shape of x (m); missing entries are zero; ``None`` is a perfect track. The rail velocity
at a contact moving at speed v is v·df/dx, taken from (in this order) slopes ``<name>_dx``
returned with the values (as ``fmu_track_bridge.irregularity``'s ``evaluate`` returns them),
from ``irregularity.derivative(x)`` (same keys), or from a central difference with
h = 1e-4 m (error h²/6 times the third derivative: below 1e-6 relative for wavelengths above
0.3 m).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fmu_track_bridge.irregularity import fade_in
from fmu_vehicle import make_vehicle
from fmu_vehicle.stepping import channel_info

from ..errors import RunError
from ..scenario.layout import bridge_end, run_duration, step_count
from . import interrupts
from .common import closed_on_error, load_irregularity, result_writer
from .resolution import scenario_warnings

Irregularity = Callable[[np.ndarray], Mapping[str, np.ndarray]]
_H = 1.0e-4
_KEYS = ("z_left", "z_right", "y_left", "y_right")


def _sample(f: Irregularity, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """(4, n) values of z_left, z_right, y_left, y_right at x, and their slopes d/dx when the
    callable returns them as ``<name>_dx`` for every rail it gives (else None)."""
    d = f(x)
    unknown = set(d) - set(_KEYS) - {k + "_dx" for k in _KEYS}
    if unknown:
        raise KeyError(f"irregularity returned unknown keys {sorted(unknown)}; "
                       f"expected some of {_KEYS} (and their slopes <name>_dx)")

    def col(k: str) -> np.ndarray:
        return np.broadcast_to(np.asarray(d.get(k, 0.0), float), x.shape)

    vals = np.stack([col(k) for k in _KEYS])
    given = [k for k in _KEYS if k in d]
    if given and all(k + "_dx" in d for k in given):
        return vals, np.stack([col(k + "_dx") for k in _KEYS])
    return vals, None


def rail_state(irregularity: Irregularity | None, x: np.ndarray,
               speed: float) -> dict[str, np.ndarray]:
    """Rail input (z, vz, y, vy, phi), arrays (n, 2), for contacts at x (m) moving at speed."""
    n = x.shape[0]
    if irregularity is None:
        return {k: np.zeros((n, 2)) for k in ("z", "vz", "y", "vy", "phi")}
    s, ds = _sample(irregularity, x)
    if ds is None:
        deriv = getattr(irregularity, "derivative", None)
        if deriv is not None:
            ds = _sample(deriv, x)[0]
        else:
            ds = (_sample(irregularity, x + _H)[0] - _sample(irregularity, x - _H)[0]) \
                / (2.0 * _H)
    return {"z": s[0:2].T.copy(), "vz": speed * ds[0:2].T, "y": s[2:4].T.copy(),
            "vy": speed * ds[2:4].T, "phi": np.zeros((n, 2))}


def simulate_rigid_track(sc: Mapping[str, Mapping[str, Any]],
                         irregularity: Irregularity | None = None
                         ) -> Iterator[tuple[float, dict[str, float]]]:
    """Yield ``(t, channels)`` for the train of validated scenario ``sc`` on a rigid track.

    Duration: ``simulation.duration``, else until the last wheelset has passed the end of the
    bridge (x_start + spans + gaps) plus ``simulation.extra_time``. With an irregularity the
    train starts in static equilibrium on the irregular rail at t = 0.
    """
    model = make_vehicle(sc)
    dt = float(sc["simulation"]["dt"])
    v = model.speed
    duration = run_duration(sc, float(model.contact_x(0.0).min()), bridge_end(sc))
    n_steps = step_count(duration, dt)

    def row() -> dict[str, float]:
        out = model.monitors()
        for i, xi in enumerate(model.contact_x(model.time)):
            out[f"wheelset{i + 1}.x"] = float(xi)
        return out

    if irregularity is not None:
        try:
            model.reset_static(rail_state(irregularity, model.contact_x(0.0), v))
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise RunError(f"t = 0 s: static equilibrium on the rails: {exc}") from exc
    yield 0.0, row()
    for n in range(1, n_steps + 1):
        t = n * dt
        try:
            model.step(dt, rail_state(irregularity, model.contact_x(t), v))
        except (RuntimeError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise RunError(f"t = {t:.6g} s: {exc}") from exc
        yield t, row()


def run_rigid_track(sc: dict, out_dir: str | Path, scenario_path: str = "") -> dict[str, Any]:
    """A vehicle on a rigid track with the scenario's irregularity; streams the vehicle's
    monitors (car-body, bogie and wheelset accelerations, wheel forces, Q/P, ΔP/P)."""
    t0 = time.perf_counter()
    probe = make_vehicle(sc)
    x0 = probe.contact_x(0.0)
    s = sc["simulation"]
    b = sc["bridge"]
    x_far = ((b["x_start"] or 0.0) + b["n_spans"] * (b["span_length"] + b["gap"])
             + s["speed"] * ((s["duration"] or 0.0) + s["extra_time"]) + 50.0)
    irr = load_irregularity(sc, (float(x0.min()) - 50.0, float(x0.max()) + x_far),
                            scenario_path)
    start = float(x0.max())
    notes = scenario_warnings(sc)
    rows = simulate_rigid_track(sc, None if irr is None else fade_in(irr, start))
    t, first = next(rows)
    names = list(first)
    facts: dict[str, Any] = {"scenario": scenario_path, "method": "rigid_track",
                             "dofs": probe.n_dofs,
                             "dt": s["dt"],
                             "build_time_s": time.perf_counter() - t0, "warnings": notes}
    writer = result_writer(sc, out_dir, names, [channel_info(n)[0] for n in names], None,
                           method="rigid_track", scenario_path=scenario_path)
    # Q/P and ΔP/P are unbounded when a wheel unloads: not a sign of divergence.
    checked = np.array([not n.endswith((".QP", ".dPP")) for n in names])
    n = 0
    with closed_on_error(writer, facts):
        writer.write(t, np.array([first[k] for k in names]))
        t_loop = time.perf_counter()
        for t, row in rows:
            interrupts.check()
            values = np.array([row[k] for k in names])
            writer.write(t, values)
            n += 1
            if not np.isfinite(values[checked]).all():
                raise RunError(f"the vehicle response is not finite at t = {t:.6g} s")
        facts["steps"] = n
        facts["duration"] = t
        facts["loop_time_s"] = time.perf_counter() - t_loop
        facts["time_per_step_s"] = facts["loop_time_s"] / max(n, 1)
        return writer.close(**facts)


