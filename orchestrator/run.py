"""Runs: moving constant forces over the track–bridge model, static load cases, modes.

The physics lives in :mod:`fmu_track_bridge`; this module drives it in time, feeds the
moving loads and streams monitors to a :class:`~orchestrator.results.ResultWriter`.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from fmu_track_bridge.irregularity import fade_in
from fmu_track_bridge.model import TrackBridgeModel
from fmu_track_bridge.newmark import stability_message

from .results import ResultWriter
from .scenario import ScenarioError
from .trains import axle_arrays


class RunError(RuntimeError):
    """A run that cannot go on (divergence, NaN); the message names the time and cause."""


@dataclass(frozen=True)
class MovingForces:
    """Axles at ``x(t) = start + v·t − offsets`` (m), each a constant downward force (N)."""

    offsets: np.ndarray
    loads: np.ndarray
    start: float
    speed: float

    @classmethod
    def from_scenario(cls, sc: dict) -> MovingForces:
        offsets, loads = axle_arrays(sc["train"])
        return cls(offsets, loads, sc["train"]["start_position"], sc["simulation"]["speed"])

    def positions(self, t: float) -> np.ndarray:
        return self.start + self.speed * t - self.offsets


def run_duration(sc: dict, x_end: float, last_offset: float) -> float:
    """Simulated time (s): ``simulation.duration`` or until the last axle passes x_end."""
    s = sc["simulation"]
    if s["duration"] is not None:
        return s["duration"]
    start = sc["train"]["start_position"]
    t_leave = (x_end - (start - last_offset)) / s["speed"]
    if t_leave <= 0:
        raise ScenarioError(f"train.start_position = {start:g} m: the whole train is already "
                            f"past the end of the model (x = {x_end:g} m)",
                            "train.start_position")
    return t_leave + s["extra_time"]


def step_count(duration: float, dt: float) -> int:
    """Number of steps of size dt that cover ``duration`` (rounded to the nearest step)."""
    return max(1, int(math.floor(duration / dt + 0.5)))


#: displacements beyond this (m) mean the integration has diverged, whatever the structure
DIVERGENCE_LIMIT = 1.0e3


def check_finite(u: np.ndarray, t: float) -> None:
    """Raise :class:`RunError` when the displacement vector is not finite or absurdly large."""
    umax = float(np.max(np.abs(u))) if u.size else 0.0
    if not np.isfinite(umax):
        raise RunError(f"the solution is not finite at t = {t:.6g} s (diverged)")
    if umax > DIVERGENCE_LIMIT:
        raise RunError(f"the solution diverged at t = {t:.6g} s: |u| = {umax:.3g} m "
                       f"> {DIVERGENCE_LIMIT:g} m (check simulation.dt, gamma, beta)")


def _progress(total: int, desc: str):
    return tqdm(total=total, desc=desc, unit="step", delay=2.0, mininterval=0.5,
                leave=False, disable=None)


def run_moving_force(sc: dict, out_dir: str | Path, scenario_path: str = "") -> dict[str, Any]:
    """Moving constant forces on the model with Newmark-β; writes results and summary.

    Returns the summary dict (also written to ``out_dir/summary.json``).
    """
    t_build = time.perf_counter()
    model = TrackBridgeModel.from_params(sc)
    s = sc["simulation"]
    train = MovingForces.from_scenario(sc)
    duration = run_duration(sc, model.x_end, float(train.offsets[-1]))
    dt = s["dt"]
    n_steps = step_count(duration, dt)
    msg = stability_message(s["gamma"], s["beta"])
    if msg:
        warnings.warn(msg, stacklevel=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nm = model.integrator(dt, s["gamma"], s["beta"])
    build_time = time.perf_counter() - t_build

    try:
        channels = model.default_channels(sc["output"])
    except ValueError as exc:
        raise ScenarioError(str(exc), "output") from None
    W = model.channel_matrix(channels, model.n_dofs, model.free)
    is_acc = np.array([c.kind == "a" for c in channels])
    fr = model.free

    def load(t: float) -> np.ndarray:
        return model.load_vector(train.positions(t), train.loads)[fr]

    u = np.zeros(fr.size)
    v = np.zeros(fr.size)
    a = nm.initial_acceleration(u, v, load(0.0))
    every = sc["output"]["every"]
    facts: dict[str, Any] = {
        "scenario": scenario_path, "method": "moving_force", "dofs": int(model.n_dofs),
        "dofs_per_component": model.dof_counts(),
        "free_dofs": int(fr.size), "dt": dt, "steps": n_steps, "duration": n_steps * dt,
        "build_time_s": build_time, "rayleigh_alpha_beta": list(model.rayleigh),
    }
    writer = ResultWriter(out_dir, [c.name for c in channels], [c.unit for c in channels],
                          [c.description for c in channels])
    with writer, _progress(n_steps, "run") as bar:
        def record(t: float) -> None:
            writer.write(t, np.where(is_acc, W @ a, W @ u))

        record(0.0)
        t_loop = time.perf_counter()
        for n in range(1, n_steps + 1):
            t = n * dt
            u, v, a = nm.step(u, v, a, load(t))
            if n % every == 0 or n == n_steps:
                record(t)
                check_finite(u, t)
            if n % 256 == 0:
                bar.update(256)
        facts["loop_time_s"] = time.perf_counter() - t_loop
        facts["time_per_step_s"] = facts["loop_time_s"] / n_steps
        summary = writer.close(**facts)
    return summary


def static_response(sc: dict, front_x: float) -> dict[str, Any]:
    """Static response with the train's first axle at ``front_x`` (m).

    Returns the vertical support reactions (N, upward on the bridge), their sum, the total
    applied load on the bridge and the mid-span deflections (m, + down).
    """
    model = TrackBridgeModel.from_params(sc)
    train = MovingForces.from_scenario(sc)
    x = front_x - train.offsets
    f = model.load_vector(x, train.loads)
    u = model.static(f)
    reactions = model.vertical_reactions(u, f)
    _, _, on = model.vertical_load_interp(x)
    mids = model.bridge.span_midpoints()
    idx, val, _ = model.bridge.interp(mids, "uz")
    return {
        "reactions": reactions["supports"].tolist(),
        "subgrade_reaction": reactions["subgrade"],
        "reaction_sum": float(reactions["supports"].sum() + reactions["subgrade"]),
        "applied_load": float(train.loads[on].sum()),
        "midspan_uz": (val * u[idx]).sum(axis=1).tolist(),
    }


def _unit(channel: str) -> str:
    last = channel.rsplit(".", 1)[-1]
    if last in ("az", "ay", "ax"):
        return "m/s^2"
    if last.startswith("F"):
        return "N"
    if last in ("x", "uz", "uy"):
        return "m"
    return "-"


def load_irregularity(sc: dict, x_range: tuple[float, float], scenario_path: str = ""):
    """The scenario's track irregularity over ``x_range`` (m), or None for a perfect track."""
    from fmu_track_bridge.irregularity import Irregularity, read_csv_profile

    irr = sc["irregularity"]
    if irr["spectrum"] == "none":
        return None
    profile = None
    if irr["spectrum"] == "file":
        path = Path(irr["file"])
        if not path.is_absolute() and scenario_path:
            path = Path(scenario_path).parent / path
        try:
            profile = read_csv_profile(str(path))
        except (OSError, ValueError) as exc:
            raise ScenarioError(f"irregularity.file = {irr['file']!r}: {exc}",
                                "irregularity.file") from None
    try:
        return Irregularity.from_params(irr, x_range, profile=profile)
    except ValueError as exc:
        raise ScenarioError(f"[irregularity]: {exc}", "irregularity") from None


def run_rigid_track(sc: dict, out_dir: str | Path, scenario_path: str = "") -> dict[str, Any]:
    """A vehicle on a rigid track with the scenario's irregularity; streams the vehicle's
    monitors (car-body, bogie and wheelset accelerations, wheel forces, Q/P, ΔP/P)."""
    from fmu_vehicle import make_vehicle

    from .rigid_track import simulate_rigid_track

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
    rows = simulate_rigid_track(sc, None if irr is None else fade_in(irr.evaluate, start))
    t, first = next(rows)
    names = list(first)
    facts: dict[str, Any] = {"scenario": scenario_path, "method": "rigid_track",
                             "dofs": probe.n_dofs,
                             "dt": s["dt"],
                             "build_time_s": time.perf_counter() - t0}
    writer = ResultWriter(out_dir, names, [_unit(n) for n in names])
    # Q/P and ΔP/P are unbounded when a wheel unloads: not a sign of divergence.
    checked = np.array([not n.endswith((".QP", ".dPP")) for n in names])
    n = 0
    with writer:
        writer.write(t, np.array([first[k] for k in names]))
        t_loop = time.perf_counter()
        for t, row in rows:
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


def run(sc: dict, out_dir: str | Path, scenario_path: str = "") -> dict[str, Any]:
    """Run a validated scenario by its train model and track type."""
    model, track = sc["train"]["model"], sc["track"]["type"]
    if model == "moving_force" and track in ("none", "slab"):
        return run_moving_force(sc, out_dir, scenario_path)
    if model != "moving_force" and track == "rigid":
        return run_rigid_track(sc, out_dir, scenario_path)
    if model != "moving_force":
        from .monolithic import run_monolithic

        return run_monolithic(sc, out_dir, scenario_path)
    raise ScenarioError(
        f"train.model = {model!r} on track.type = {track!r}: moving forces need a structure "
        "(track.type = 'none' or 'slab'); a rigid track carries vehicle models only",
        "track.type")
