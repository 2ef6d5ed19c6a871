"""FMI 2.0 co-simulation slave ``TrackBridge``: the track–bridge of :mod:`fmu_track_bridge`
as an FMU.

A thin adapter: the physics is :class:`fmu_track_bridge.stepping.TrackBridgeStepper` (the
assembled slab track and bridge, Newmark-β with the moving-window truncation, rail state at the
contacts with the irregularity); the FMI machinery (variables, parameters, initialization,
substeps, errors, FMU state) is :class:`CoSimSlave` (``orchestrator/slave_base.py``). This
file runs only inside ``TrackBridge.fmu``: ``build_fmus.py`` bundles it in a private copy of
this package, next to the ``_fmu`` subpackage it imports (see :mod:`orchestrator.fmus`).

Variables (wheelset ``i`` = 1 … n_wheelsets, front first; side ``s`` ∈ {left, right}):

=====================================  =========  ==========================================
name                                   causality  meaning
=====================================  =========  ==========================================
``wheelset[i].x``                      input      longitudinal position of the contacts (m)
``wheelset[i].<s>.Fz``, ``.Fy``        input      wheel→rail force on the rail (N, + down /
                                                  + right), at the rail centroid
``wheelset[i].<s>.rail_z``             output     rail vertical displacement at the contact
                                                  (m, + down), irregularity included
``wheelset[i].<s>.rail_vz``            output     its total time derivative along the moving
                                                  contact (m/s)
``wheelset[i].<s>.rail_y``, ``_vy``    output     the same laterally (m, m/s, + right)
``wheelset[i].<s>.rail_phi``           output     rail roll about +x (rad)
``bridge.span[k].mid.uz``, ``.az``     output     girder mid-span vertical displacement (m)
                                                  and acceleration (m/s²), + down
``slab.span[k].mid.uz``, ``.az``       output     slab on the track centre line (slab track)
``bridge.'x=<x>'.uz`` …                output     extra monitors of ``[output]`` (girder_x,
                                                  rail_x, slab_x), names as in results.csv
``'d(wheelset[i].<s>.rail_z)/d(        output     partial derivatives of the rail outputs
wheelset[j].<s'>.Fz)'`` …                         (rail_z … rail_phi) with respect to the
                                                  contact forces (Fz, Fy) of every wheel,
                                                  last doStep: the track's dynamic
                                                  compliance (m/N, m/(N s), rad/N)
``scenario``                           parameter  the scenario (TOML text)
``speed``, ``n_cars``, ``dt``          parameter  simulation.speed (m/s), train.n_cars,
                                                  simulation.dt (s)
``truncation``, ``boundary_length``    parameter  truncation.enabled, truncation.boundary_length
                                                  (m)
``slab_spacing``, ``slab_element``     parameter  track.slab_spacing (m), track.slab_element
=====================================  =========  ==========================================

All inputs are end-of-step values (at t + H for ``doStep(t, H)``); outputs are at the FMU's
current time. One internal step is ``stepper.trial_step(dt, x, Fz, Fy)`` then
``stepper.commit()``; for H = k·dt the inputs (contact positions too) are interpolated
linearly over the substeps.

Initialization: in Instantiated and Initialization Mode the outputs are those of the static
equilibrium under the current force inputs at the current contact positions
(``stepper.initialize(x, Fz, Fy)``, moving with the train: quasi-static velocity),
recomputed lazily when an input changes; that state is the state at t = 0 after
``exitInitializationMode``. The input start values are the built train's positions and
static wheel loads at t = 0, so the FMU runs on its own (a train standing at its start).

Not supported inside the FMU: ``irregularity.spectrum = "file"`` (the FMU reads no files;
the scenario is refused with a message). Errors, substeps and state: see
:mod:`orchestrator.slave_base`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._fmu.slave_base import DT, N_CARS, SCENARIO, SPEED, CoSimSlave, FmuError, Param, Port
from .stepping import RAIL_KEYS, TrackBridgeStepper

TRUNCATION = Param("truncation", "Boolean", "truncation", "enabled", "",
                   "moving-window matrix truncation on/off (truncation.enabled)")
BOUNDARY_LENGTH = Param("boundary_length", "Real", "truncation", "boundary_length", "m",
                        "track kept ahead of the first and behind the last wheelset "
                        "(truncation.boundary_length)")
SLAB_SPACING = Param("slab_spacing", "Real", "track", "slab_spacing", "m",
                     "gap between slabs, 0 = continuous (track.slab_spacing)")
SLAB_ELEMENT = Param("slab_element", "String", "track", "slab_element", "",
                     "slab element type: thin_plate, double_beam or mindlin "
                     "(track.slab_element)")

_AT = "at the contact (irregularity included)"


class TrackBridge(CoSimSlave):
    """The track–bridge of the scenario under contact forces (see the module docstring)."""

    KIND = "track_bridge"
    PARAMETERS = (SCENARIO, SPEED, N_CARS, DT, TRUNCATION, BOUNDARY_LENGTH, SLAB_SPACING,
                  SLAB_ELEMENT)
    INPUTS = (
        Port("x", "x", "m", "longitudinal position of the wheelset's contacts, end of step",
             per_side=False),
        Port("Fz", "Fz", "N", "vertical wheel-rail force on the rail (+ down), end of step"),
        Port("Fy", "Fy", "N", "lateral wheel-rail force on the rail (+ right), end of step"),
    )
    OUTPUTS = (
        Port("z", "rail_z", "m", f"rail vertical displacement (+ down) {_AT}"),
        Port("vz", "rail_vz", "m/s", f"rail vertical velocity along the contact {_AT}"),
        Port("y", "rail_y", "m", f"rail lateral displacement (+ right) {_AT}"),
        Port("vy", "rail_vy", "m/s", f"rail lateral velocity along the contact {_AT}"),
        Port("phi", "rail_phi", "rad", "rail roll about +x at the contact"),
    )

    PARTIALS = (("z", "vz", "y", "vy", "phi"), ("Fz", "Fy"))

    def model_partials(self) -> np.ndarray:
        return self.model.last_compliance()

    def make_model(self, sections: dict[str, dict[str, Any]]) -> TrackBridgeStepper:
        if sections["irregularity"]["spectrum"] == "file":
            raise FmuError("irregularity.spectrum = 'file' is not supported inside the FMU "
                           "(it reads no files): use a spectrum, or 'none'")
        if sections["track"]["type"] not in ("slab", "none"):
            raise FmuError(f"track.type = {sections['track']['type']!r} has no track-bridge "
                           "model: use 'slab' or 'none'")
        return TrackBridgeStepper.from_params(sections, self.n_wheelsets)

    @staticmethod
    def _rail(r: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.asarray(r[k], float) for k in RAIL_KEYS}

    def static(self, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return self._rail(self.model.initialize(inputs["x"], inputs["Fz"], inputs["Fy"]))

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        r = self.model.trial_step(dt, inputs["x"], inputs["Fz"], inputs["Fy"])
        self.model.commit()
        return self._rail(r)

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        return model.monitors()

    def monitor_names(self, model: Any) -> list[str]:
        return [c[0] for c in model.channels()]
