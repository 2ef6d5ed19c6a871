"""FMI 2.0 co-simulation slave ``Vehicle``: the train of :mod:`fmu_vehicle` as an FMU.

A thin adapter: the physics is :func:`fmu_vehicle.make_vehicle` (``VehicleModel`` for
``multibody`` trains, ``VerticalUnitModel`` for ``sprung_mass``/``moving_mass``); the FMI
machinery is :class:`orchestrator.fmu_runtime.slave.CoSimSlave`. Variables and their
meaning: docs/fmus.md.

Rail interface (``coupling = "rail"``, and FMUs built without the affine interface): one
internal step is ``model.trial_step(dt, rail)`` then ``model.commit()``: the vehicle's
Newmark step with the contact forces implicit at the end of the step (Newton), the contacts
at the vehicle's own positions ``contact_x(t)``; inputs are end-of-step values. Affine
interface (``coupling = "affine"``): each step solves the contact against the track's
affine model (:class:`fmu_vehicle.coupled.AffineVehicle`, docs/coupling.md). In
Instantiated and Initialization Mode the outputs are those of the train at rest in static
equilibrium on the rail state of the current inputs (``model.reset_static(rail)``).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from orchestrator.errors import FmuError
from orchestrator.fmu_runtime.affine import FORCE_TIME, coupling_mode
from orchestrator.fmu_runtime.slave import STEP_TOLERANCE, CoSimSlave
from orchestrator.fmu_runtime.variables import (
    COUPLING,
    DT,
    N_CARS,
    SCENARIO,
    SPEED,
    Block,
    Port,
)

from . import make_vehicle
from .coupled import AffineVehicle, ContactNewtonError, RailModel

_RAIL = "at the contact, end of step, irregularity included"


class Vehicle(CoSimSlave):
    """The train of the scenario (see the module docstring)."""

    KIND = "vehicle"
    PARAMETERS = (SCENARIO, SPEED, N_CARS, DT)
    INPUTS = (
        Port("z", "rail_z", "m", f"rail vertical displacement (+ down) {_RAIL}"),
        Port("vz", "rail_vz", "m/s", f"rail vertical velocity (+ down) {_RAIL}"),
        Port("y", "rail_y", "m", f"rail lateral displacement (+ right) {_RAIL}"),
        Port("vy", "rail_vy", "m/s", f"rail lateral velocity (+ right) {_RAIL}"),
        Port("phi", "rail_phi", "rad", f"rail roll about +x {_RAIL}"),
    )
    OUTPUTS = (
        Port("x", "x", "m", "longitudinal position of the wheelset's contacts",
             per_side=False),
        Port("Fz", "Fz", "N", "vertical wheel-rail contact force on the rail (+ down)"),
        Port("Fy", "Fy", "N", "lateral wheel-rail contact force on the rail (+ right)"),
    )

    PARTIALS = (("Fz", "Fy"), ("z", "vz", "y", "vy", "phi"))

    def make_model(self, sections: dict[str, dict[str, Any]]) -> Any:
        return make_vehicle(sections)

    # -- the affine interface (builds with info["affine"]) -------------------------------------
    def extra_inputs(self) -> tuple[Port | Block, ...]:
        lay = self._layout()
        return () if lay is None else (Block("affine_model", tuple(lay.entries())),)

    def extra_outputs(self) -> tuple[Port | Block, ...]:
        if not self._layout():
            return ()
        return (Block("affine_force", ((FORCE_TIME, "s", None, "time of the forces and "
                                        "contact positions (affine interface)"),)),)

    def _affine(self) -> bool:
        return self._layout() is not None and \
            coupling_mode(self.params.get(COUPLING)) == "affine"

    def _offer(self, v: np.ndarray) -> None:
        """Keep the track's model of the inputs when it is one: finite, with a positive
        vertical compliance d rail_z / d Fz at some contact (a master that zeroes the
        inputs before the first step, as fmpy's simulate_ssp does, passes none)."""
        lay = self._layout()
        assert lay is not None
        if not np.isfinite(v).all():
            return
        t, r0, S, D, F0 = lay.unpack(v)
        nc = 2 * self.n_wheelsets
        if not (np.diagonal(S[:nc, 0::2]) > 0.0).any():
            self._warn(f"doStep(t = {self.model.time:.9g} s): the affine model inputs are not "
                       "a track model (zero compliance): ignored, the model received before "
                       "is used")
            return
        self.av.offer(RailModel(t, r0, S, D, F0))

    def after_initialization(self) -> None:
        if not self._affine():
            return
        sol = self.params.sections().get("solver") or {}
        self.av = AffineVehicle(self.model, float(sol.get("tolerance", 1e-7)),
                                int(sol.get("max_iterations", 20)))
        self.av.start()
        self._offer(self._inputs["affine_model"])

    def macro_step(self, k: int, dt: float, new: dict[str, np.ndarray],
                   prev: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not self._affine():
            return super().macro_step(k, dt, new, prev)
        if k != 1:
            raise FmuError(f"the affine interface steps with H = dt = {dt:g} s only (H = "
                           f"{k} dt was asked); for H = k·dt set coupling = 'rail' and "
                           "iterate each step")
        self._offer(new["affine_model"])
        try:
            self.av.step(dt, STEP_TOLERANCE * dt)
        except ContactNewtonError as exc:
            raise FmuError(str(exc)) from exc
        return self._outputs_now()

    def _multibody(self) -> bool:
        return self.params.built["train"]["model"] == "multibody"

    def partial_keys(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The inputs the forces depend on: rail z, y, vy for the multibody car (conical
        treads, creep), rail z, vz for the vertical units (contact spring or rigid)."""
        return ("Fz", "Fy"), (("z", "y", "vy") if self._multibody() else ("z", "vz"))

    def partial_pairs(self) -> np.ndarray:
        """A car's wheel forces depend on the rail state under its own wheelsets only."""
        car = np.arange(self.n_wheelsets) // (4 if self._multibody() else 1)
        return car[:, None] == car[None, :]

    def output_inputs(self, output: str) -> list[str] | None:
        """A wheelset's position is kinematic (on no input); every other output of car c
        depends on the rail inputs the forces depend on, under car c's wheelsets."""
        m = re.match(r"(wheelset|car)\[(\d+)\]", output.removeprefix("'d("))
        if re.fullmatch(r"wheelset\[\d+\]\.x", output) or output.startswith("affine."):
            return []
        if m is None or self._layout() is not None:
            return None             # (affine builds: on the rail inputs and the model)
        per_car = 4 if self._multibody() else 1
        car = (int(m[2]) - 1) // per_car if m[1] == "wheelset" else int(m[2]) - 1
        keys = set(self.partial_keys()[1])
        ports = [p for p in self.INPUTS if p.key in keys]
        return [name for p in ports for name, idx in p.names(self.n_wheelsets)
                if idx[0] // per_car == car]

    def model_partials(self) -> np.ndarray:
        keys = [p.key for p in self.INPUTS]
        cols = [keys.index(k) for k in self.partial_keys()[1]]
        return self.model.last_jacobian()[..., cols]

    def _outputs_now(self) -> dict[str, np.ndarray]:
        Fz, Fy = self.model.wheel_forces()
        out = {"x": self.model.contact_x(self.model.time), "Fz": Fz, "Fy": Fy}
        if self._layout() is not None:
            out["affine_force"] = np.array([self.model.time])
        return out

    def model_state(self) -> Any:
        av = getattr(self, "av", None)
        if av is None or av.vehicle is not self.model:
            return self.model.get_state()
        return {"vehicle": self.model.get_state(), "affine": av.get_state()}

    def set_model_state(self, state: Any) -> None:
        if not (isinstance(state, dict) and "affine" in state and "vehicle" in state):
            self.model.set_state(state)
            return
        self.model.set_state(state["vehicle"])
        av = getattr(self, "av", None)
        if av is None or av.vehicle is not self.model:
            sol = self.params.sections().get("solver") or {}
            av = self.av = AffineVehicle(self.model, float(sol.get("tolerance", 1e-7)),
                                         int(sol.get("max_iterations", 20)))
        av.set_state(state["affine"])

    def static(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self.model.reset_static(inputs)
        return self._outputs_now()

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self.model.trial_step(dt, inputs)
        self.model.commit()
        return self._outputs_now()

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        return model.monitors()

    def model_monitor_vector(self) -> np.ndarray:
        vector = getattr(self.model, "monitor_vector", None)   # the multibody model's
        return vector() if vector is not None else super().model_monitor_vector()
