"""FMI 2.0 co-simulation slave ``Vehicle``: the train of :mod:`fmu_vehicle` as an FMU.

A thin adapter: the physics is :func:`fmu_vehicle.make_vehicle` (``VehicleModel`` for
``multibody`` trains, ``VerticalUnitModel`` for ``sprung_mass``/``moving_mass``); the FMI
machinery (variables, parameters, initialization, substeps, errors, FMU state) is
:class:`CoSimSlave` (``orchestrator/slave_base.py``). This file runs only inside
``Vehicle.fmu``: ``build_fmus.py`` bundles it in a private copy of this package, next to the
``_fmu`` subpackage it imports (see :mod:`orchestrator.fmus`).

Variables (wheelset ``i`` = 1 … n_wheelsets, front first; side ``s`` ∈ {left, right}):

=================================  =========  ==============================================
name                               causality  meaning
=================================  =========  ==============================================
``wheelset[i].<s>.rail_z``         input      rail vertical displacement at the contact (m,
                                              + down), irregularity included
``wheelset[i].<s>.rail_vz``        input      its total time derivative (m/s)
``wheelset[i].<s>.rail_y``         input      rail lateral displacement (m, + right)
``wheelset[i].<s>.rail_vy``        input      its total time derivative (m/s)
``wheelset[i].<s>.rail_phi``       input      rail roll (rad, about +x); not used by the
                                              conical-tread contact, accepted for the pair
``wheelset[i].x``                  output     contact position along the track (m)
``wheelset[i].<s>.Fz``, ``.Fy``    output     wheel→rail force (N, + pushes the rail down /
                                              to the right)
``car[c].body.az``, ``.ay``        output     car-body acceleration (m/s², z down, y right)
``car[c].bogie[j].az``, ``.ay``    output     bogie-frame acceleration (m/s²)
``wheelset[i].az``, ``.ay``        output     wheelset acceleration (m/s²)
``wheelset[i].QP``, ``.dPP``       output     derailment coefficient Q/P and wheel
                                              unloading ΔP/P of the worse wheel (-)
``'d(wheelset[i].<s>.Fz)/d(          output     partial derivatives of the wheel forces
wheelset[j].<s'>.rail_z)'`` …                  (Fz, Fy) with respect to the rail inputs
                                              they depend on (multibody: rail_z, rail_y,
                                              rail_vy; vertical units: rail_z, rail_vz)
                                              of the same car, last doStep (N/m, N s/m)
``scenario``                       parameter  the scenario (TOML text)
``speed``, ``n_cars``, ``dt``      parameter  simulation.speed (m/s), train.n_cars,
                                              simulation.dt (s)
=================================  =========  ==============================================

All inputs are end-of-step values (at t + H for ``doStep(t, H)``); every output is at the
FMU's current time. One internal step is ``model.trial_step(dt, rail)`` then
``model.commit()``: the vehicle's Newmark step with the contact forces implicit at the end of
the step (Newton), the contacts at the vehicle's own positions ``contact_x(t)``.

Initialization: in Instantiated and Initialization Mode the outputs are those of the train at
rest in static equilibrium on the rail state given by the current inputs
(``model.reset_static(rail)``, recomputed lazily when an input changes); that state is the
state at t = 0 after ``exitInitializationMode``. Errors, substeps and state: see
:mod:`orchestrator.slave_base`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import make_vehicle
from ._fmu.slave_base import DT, N_CARS, SCENARIO, SPEED, CoSimSlave, Port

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

    def _multibody(self) -> bool:
        return self._built_sections["train"]["model"] == "multibody"

    def partial_keys(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The inputs the forces depend on: rail z, y, vy for the multibody car (conical
        treads, creep), rail z, vz for the vertical units (contact spring or rigid)."""
        return ("Fz", "Fy"), (("z", "y", "vy") if self._multibody() else ("z", "vz"))

    def partial_pairs(self) -> np.ndarray:
        """A car's wheel forces depend on the rail state under its own wheelsets only."""
        car = np.arange(self.n_wheelsets) // (4 if self._multibody() else 1)
        return car[:, None] == car[None, :]

    def model_partials(self) -> np.ndarray:
        keys = [p.key for p in self.INPUTS]
        cols = [keys.index(k) for k in self.partial_keys()[1]]
        return self.model.last_jacobian()[..., cols]

    def _outputs_now(self) -> dict[str, np.ndarray]:
        Fz, Fy = self.model.wheel_forces()
        return {"x": self.model.contact_x(self.model.time), "Fz": Fz, "Fy": Fy}

    def static(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self.model.reset_static(inputs)
        return self._outputs_now()

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        self.model.trial_step(dt, inputs)
        self.model.commit()
        return self._outputs_now()

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        return model.monitors()

    def channel_info(self, name: str) -> tuple[str, str]:
        """Unit and description of a ``VehicleModel.monitors()`` channel, from its name."""
        last = name.rsplit(".", 1)[-1]
        body = name.rsplit(".", 1)[0]
        if last in ("az", "ay"):
            axis = "vertical (+ down)" if last == "az" else "lateral (+ right)"
            return "m/s2", f"{body} {axis} acceleration"
        if last in ("Fz", "Fy"):
            return "N", f"{body} wheel-rail force on the rail, {last}"
        if last == "QP":
            return "", f"{body} derailment coefficient Q/P (worse wheel)"
        if last == "dPP":
            return "", f"{body} wheel unloading ratio dP/P (worse wheel, + unloading)"
        return "", name
