"""FMI 2.0 co-simulation slave ``TrackBridge``: the track–bridge of :mod:`fmu_track_bridge`
as an FMU.

A thin adapter: the physics is :class:`fmu_track_bridge.stepping.TrackBridgeStepper` (the
assembled slab track and bridge, Newmark-β with the moving-window truncation, rail state at
the contacts with the irregularity); the FMI machinery is
:class:`orchestrator.fmu_runtime.slave.CoSimSlave`. Variables and their meaning:
docs/fmus.md.

Rail interface (``coupling = "rail"``, and FMUs built without the affine interface): one
internal step is ``stepper.trial_step(dt, x, Fz, Fy)`` then ``stepper.commit()``; inputs
are end-of-step values (for H = k·dt interpolated linearly over the substeps, the contact
positions too). Affine interface (``coupling = "affine"``): each step is
:meth:`fmu_track_bridge.affine.AffineTrack.step` with the vehicle's forces and their time,
and the outputs carry the affine model of the next step (docs/coupling.md). In
Instantiated and Initialization Mode the outputs are those of the static
equilibrium under the current force inputs at the current contact positions
(``stepper.initialize(x, Fz, Fy)``, moving with the train: quasi-static velocity). Not
supported inside the FMU: ``irregularity.spectrum = "file"`` (the FMU reads no files).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from orchestrator.errors import FmuError
from orchestrator.fmu_runtime.affine import (
    FORCE_TIME,
    MONITOR_TIME,
    RAIL_WARNING,
    coupling_mode,
)
from orchestrator.fmu_runtime.slave import CoSimSlave
from orchestrator.fmu_runtime.variables import (
    COUPLING,
    DT,
    N_CARS,
    SCENARIO,
    SPEED,
    Block,
    Param,
    Port,
)

from .affine import AffineTrack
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

    # -- the affine interface (builds with info["affine"]) -------------------------------------
    def extra_inputs(self) -> tuple[Port | Block, ...]:
        if not self._layout():
            return ()
        return (Block("affine_force", ((FORCE_TIME, "s", None, "time of the vehicle's forces "
                                        "and contact positions (input of the affine "
                                        "interface)"),)),)

    def extra_outputs(self) -> tuple[Port | Block, ...]:
        lay = self._layout()
        if lay is None:
            return ()
        return (Block("affine_model", tuple(lay.entries())),
                Block("affine_monitor", ((MONITOR_TIME, "s", None, "time the monitor "
                                          "outputs belong to (affine interface: the "
                                          "communication point before the last one when "
                                          "the forces arrive late)"),)))

    def _affine(self) -> bool:
        return self._layout() is not None and \
            coupling_mode(self.params.get(COUPLING)) == "affine"

    def _with_model(self, rail: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The outputs of the affine interface beside the rail outputs."""
        lay = self._layout()
        if lay is None:
            return rail
        out = dict(rail)
        at = getattr(self, "affine", None)
        if self._affine() and at is not None and at.model is not None:
            m = at.model
            out["affine_model"] = lay.pack(m.t, m.r0, m.S, m.D, m.F_assumed)
            out["affine_monitor"] = np.array([at.monitor_time])
        else:
            out["affine_model"] = np.full(lay.size, np.nan)
            out["affine_monitor"] = np.array([self.model.time])
        return out

    def macro_step(self, k: int, dt: float, new: dict[str, np.ndarray],
                   prev: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not self._affine():
            return self._with_model(super().macro_step(k, dt, new, prev))
        if k != 1:
            raise FmuError(f"the affine interface steps with H = dt = {dt:g} s only (H = "
                           f"{k} dt was asked); for H = k·dt set coupling = 'rail' and "
                           "iterate each step")
        lay = self._layout()
        assert lay is not None
        F = np.stack([new["Fz"], new["Fy"]], axis=-1)
        x, t_force = new["x"], float(new["affine_force"][0])
        if self.model.step_index == 0 and not np.any(x) and not np.any(F):
            # a master that zeroes the inputs before the first step (fmpy's simulate_ssp):
            # no train has every contact at x = 0; keep the inputs of initialization
            self._warn("doStep(t = 0): every contact position and force input is zero (the "
                       "master set no inputs): the inputs of initialization are used")
            F = np.stack([prev["Fz"], prev["Fy"]], axis=-1)
            x, t_force = prev["x"], 0.0
        try:
            self.affine.step(F, t_force, x)
        except ValueError as exc:
            raise FmuError(str(exc)) from exc
        m = self.affine.model
        assert m is not None
        lost = lay.dropped(m.S, m.D)
        if lost > 1e-9 and not getattr(self, "_warned_dropped", False):
            self._warned_dropped = True
            self._warn(f"t = {m.t:.6g} s: the affine model's entries not exchanged reach "
                       f"{lost:.2g} of the largest exchanged one (wheelset pairs pruned at "
                       "build time): the coupling is no longer exact to round-off")
        return self._with_model(self._rail(self.model.rail_outputs()))

    def after_initialization(self) -> None:
        mode = coupling_mode(self.params.get(COUPLING)) if self._layout() else "rail"
        if mode == "affine":              # the first model with its sensitivity D_0
            F = np.stack([self._inputs["Fz"], self._inputs["Fy"]], axis=-1)
            rail = self.affine.start(self._inputs["x"], F, sensitivity=True)
            self._set_outputs(self._with_model(self._rail(rail)))
            self._monitors = self._monitor_vector_now()
        elif self.params.sections()["track"]["type"] == "slab":
            self._warn(RAIL_WARNING)

    def model_monitors(self) -> dict[str, float]:
        return dict(zip(self.monitor_names(self.model), self.model_monitor_vector().tolist()))

    def model_monitor_vector(self) -> np.ndarray:
        at = getattr(self, "affine", None)
        if self._affine() and at is not None and self._mode == "step":
            return at.monitors.copy()
        return self.model.monitor_vector()

    def model_state(self) -> Any:
        at = getattr(self, "affine", None)
        if at is None:
            return self.model.get_state()
        return {"stepper": self.model.get_state(), "affine": at.get_state()}

    def set_model_state(self, state: Any) -> None:
        if "affine" not in state:
            self.model.set_state(state)
            return
        at = self._affine_track()          # (its windows cache the Z columns)
        self.model.set_state(state["stepper"])
        at.set_state(state["affine"])

    def _affine_track(self) -> AffineTrack:
        at = getattr(self, "affine", None)
        if at is None or at.tb is not self.model:
            at = self.affine = AffineTrack(self.model)
        return at

    def model_partials(self) -> np.ndarray:
        return self.model.last_compliance()

    def output_inputs(self, output: str) -> list[str] | None:
        """The compliance (partial derivatives) depends on the contact positions only (the
        track is linear in the forces); everything else on every input."""
        if output.startswith("'d("):
            return [name for name, _ in self.INPUTS[0].names(self.n_wheelsets)]
        return None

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
        if self._affine():
            F = np.stack([inputs["Fz"], inputs["Fy"]], axis=-1)
            rail = self._affine_track().start(inputs["x"], F, sensitivity=False)
            return self._with_model(self._rail(rail))
        return self._with_model(self._rail(self.model.initialize(inputs["x"], inputs["Fz"],
                                                                 inputs["Fy"])))

    def step(self, dt: float, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        r = self.model.trial_step(dt, inputs["x"], inputs["Fz"], inputs["Fy"])
        self.model.commit()
        return self._rail(r)

    def model_monitors_of(self, model: Any) -> dict[str, float]:
        return model.monitors()

    def monitor_names(self, model: Any) -> list[str]:
        return [c[0] for c in model.channels()]
