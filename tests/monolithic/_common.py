"""Shared helpers of the monolithic-solver tests: validated scenarios built in code."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from orchestrator import scenario as scn
from tests.conftest import MINIMAL

#: a coarse slab track for fast tests: 1 m slab elements, one plate element across
COARSE_SLAB = {"type": "slab", "slab_element_length": 1.0, "slab_lateral_divisions": 1}

#: every damping key of the slab track set to zero
NO_TRACK_DAMPING = {k: 0.0 for k in ("pad_damping_z", "pad_damping_y", "layer_damping_z",
                                     "layer_damping_y", "subgrade_damping_z",
                                     "subgrade_damping_y")}

#: every damper of the multibody car set to zero
NO_VEHICLE_DAMPING = {k: 0.0 for k in ("primary_cx", "primary_cy", "primary_cz",
                                       "secondary_cx", "secondary_cy", "secondary_cz",
                                       "yaw_damper_c")}


def scenario(**sections: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The minimal scenario (tests/conftest.py) with its [train] replaced by ``train`` and
    the other sections updated key by key, validated. With ``track.type = "none"`` the
    wheels run on the girder under the rail lines.
    """
    raw = copy.deepcopy(MINIMAL)
    raw["train"] = {}
    for name, body in sections.items():
        raw.setdefault(name, {}).update(copy.deepcopy(body))
    return scn.validate(raw)


def contact_field(model, u: np.ndarray, x: np.ndarray, component: str,
                  deriv: int = 0) -> np.ndarray:
    """Field of the running lines at the contacts x (nw,) → (nw, 2), from the full u."""
    out = np.zeros((x.size, 2))
    for side in range(2):
        idx, val, _ = model.contact_interp(side, x, component, deriv=deriv)
        out[:, side] = (val * u[idx]).sum(axis=1)
    return out
