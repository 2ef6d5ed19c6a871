"""Convergence measures of the interface iteration: connection groups and residual scales.

The relative residual of a sweep is ``max_i |G_i(x) − x_i| / s_i`` with one scale per
connection group (:func:`group_of`, e.g. all ``Fz`` of the vehicle): the largest |value| of
the group seen so far in the run or in this sweep, but at least the group's floor (absolute,
in the group's units). Floors matter for groups that start at zero (forces of a system at
rest), where a relative residual of roundoff would keep a tight tolerance out of reach.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np


def group_of(name: str) -> str:
    """Connection group of a source variable ``fmu.path.leaf``: ``fmu:leaf`` without indices.

    ``vehicle.wheelset[3].left.Fz`` → ``vehicle:Fz``; ``track.wheelset[1].rail_z`` →
    ``track:rail_z``. All values of one group share one residual scale.
    """
    fmu, _, var = name.partition(".")
    leaf = re.sub(r"\[[^\]]*\]", "", var.rsplit(".", 1)[-1])
    return f"{fmu}:{leaf}"


def group_scales(groups: Sequence[str], running_max: np.ndarray, current: np.ndarray,
                 floors: dict[str, float], default_floor: float) -> np.ndarray:
    """Scale per component: max(group's running max |value|, group's current max, floor).

    ``groups`` (n,) group names, ``running_max`` (n,) max |value| seen so far per component,
    ``current`` (n,) the current values; ``floors`` per-group absolute floors (units of the
    group), ``default_floor`` for the others. Returns (n,) positive scales.
    """
    return GroupScales(groups, floors, default_floor)(running_max, current)


class GroupScales:
    """:func:`group_scales` for fixed ``groups`` and floors, with the groups resolved once
    (a macro step calls it every sweep)."""

    def __init__(self, groups: Sequence[str], floors: dict[str, float],
                 default_floor: float) -> None:
        names = sorted(set(groups))
        ids = np.array([names.index(g) for g in groups], dtype=np.int64)
        self.order = np.argsort(ids, kind="stable")
        self.ids = ids
        self.starts = np.searchsorted(ids[self.order], np.arange(len(names)))
        self.floors = np.array([floors.get(n, default_floor) for n in names])

    def __call__(self, running_max: np.ndarray, current: np.ndarray) -> np.ndarray:
        if not self.ids.size:
            return np.empty(0)
        mag = np.maximum(running_max, np.abs(current))[self.order]
        per_group = np.maximum(np.maximum.reduceat(mag, self.starts), self.floors)
        return per_group[self.ids]
