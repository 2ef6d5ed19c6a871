"""The parameters of an FMU instance: the scenario text and scalar overrides of its keys.

``scenario`` is the whole TOML scenario (default: the one the FMU was built for). A scalar
parameter overrides its scenario key **only when it has been set** through FMI to a value
other than its start value (the value of the built scenario): tools that write every start
value (SSP parameter sets, GUIs) thus do not pin the keys of a changed ``scenario``. Reading
a parameter returns the value in effect.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from typing import Any

from ..errors import FmuError, ScenarioError
from ..scenario import registry, validate
from ..scenario.resources import check
from ..scenario.trains import contact_count
from .variables import N_CARS, SCENARIO, Param

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Sections = dict[str, dict[str, Any]]


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else repr(v)


class Parameters:
    """Scenario text plus overrides of one instance, and their validated sections.

    ``declared`` the slave's PARAMETERS (``SCENARIO`` first); ``built_text`` the scenario the
    FMU was built for; ``n_wheelsets`` and ``train`` (a description) what it was built for:
    a scenario with another number of wheelsets is refused (FMI 2.0 variables are fixed).
    """

    def __init__(self, declared: tuple[Param, ...], built_text: str, n_wheelsets: int,
                 train: str) -> None:
        self.declared = declared
        self.built_text = built_text
        self.built = validate(tomllib.loads(built_text))
        self.n_wheelsets = n_wheelsets
        self.train = train
        self.text = built_text
        self.overrides: dict[str, Any] = {}
        self._cache: tuple[tuple, Sections] | None = None
        self._fmu_only = frozenset(p.name for p in declared if p.fmu_only)
        self._key: tuple | None = None          # key(), until a parameter changes

    # -- values ------------------------------------------------------------------------
    @staticmethod
    def value_in(sections: Mapping[str, Mapping[str, Any]], p: Param) -> Any:
        """A scalar parameter's value in validated sections: its key, 1 for ``n_cars`` of a
        train without cars, the key's declared default where the key does not apply (e.g.
        slab keys without a slab track), or a neutral value."""
        if p.fmu_only:
            return p.default
        value = sections.get(p.section or "", {}).get(p.key or "")
        if value is None and p is N_CARS:
            return 1
        if value is None:
            k = registry().key(p.section or "", p.key or "")
            value = None if k is None else k.default
        if value is None:
            return {"Real": math.nan, "Integer": 0, "Boolean": False, "String": ""}[p.kind]
        return value

    def get(self, p: Param) -> Any:
        """The value in effect (what fmi2Get returns)."""
        if p.name in self.overrides:
            return self.overrides[p.name]
        if p is SCENARIO or p.section is None:
            return self.text
        if p.fmu_only:
            return p.default
        try:
            sections = self.sections()
        except FmuError:
            sections = self.built
        return self.value_in(sections, p)

    def _is_default(self, p: Param, value: Any) -> bool:
        """Whether ``value`` is the start value (within the 16 digits it is written with)."""
        built = self.value_in(self.built, p)
        if p.kind == "Real" and isinstance(built, (int, float)):
            return math.isclose(float(value), float(built), rel_tol=1e-14, abs_tol=0.0)
        return bool(value == built)

    def set(self, p: Param, value: Any) -> None:
        if p.name == "scenario":
            self.text = str(value)
        elif self._is_default(p, value):
            self.overrides.pop(p.name, None)
        else:
            self.overrides[p.name] = value
        self._cache = self._key = None

    def key(self) -> tuple:
        """What the model depends on: equal keys give equal models."""
        if self._key is None:
            self._key = (self.text, tuple(sorted(
                (k, v) for k, v in self.overrides.items() if k not in self._fmu_only)))
        return self._key

    def restore(self, text: str, overrides: Mapping[str, Any]) -> None:
        """The scenario text and parameters of a saved FMU state (a rollback: usually the
        current ones, which keeps the validated sections)."""
        if text == self.text and overrides == self.overrides:
            return
        self.text, self.overrides = text, dict(overrides)
        self._cache = self._key = None

    # -- validated scenario ------------------------------------------------------------
    def sections(self) -> Sections:
        """Validated sections from the current scenario text and the parameters set;
        :class:`FmuError` naming the parameter or the scenario key at fault."""
        key = self.key()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        try:
            raw = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            raise FmuError(f"parameter scenario is not valid TOML: {exc}") from exc
        by_where = {}
        for p in self.declared:
            if p.section is None or p.fmu_only or p.name not in self.overrides:
                continue
            value = self.overrides[p.name]
            if p is N_CARS and raw.get("train", {}).get("model", "moving_force") != "multibody":
                if value != 1:
                    raise FmuError(f"parameter n_cars = {value}: the scenario's train is not "
                                   "a multibody train (it has no cars to count)")
                continue
            if p.kind == "Real":
                value = float(value)
            raw.setdefault(p.section, {})
            if not isinstance(raw[p.section], dict):
                raise FmuError(f"parameter scenario: [{p.section}] is not a table")
            raw[p.section][p.key] = value
            by_where[p.where] = p
        try:
            sections = validate(raw)
        except ScenarioError as exc:
            bad = by_where.get(exc.key or "")
            if bad is not None:
                raise FmuError(f"parameter {bad.name} = {_fmt(self.overrides[bad.name])}: "
                               f"{exc}") from exc
            raise FmuError(f"parameter scenario: {exc}") from exc
        try:      # a mesh the process cannot hold is refused before it is built
            check(sections, "build")
        except ScenarioError as exc:
            raise FmuError(f"parameter scenario: {exc}") from exc
        n = contact_count(sections)
        if n != self.n_wheelsets:
            raise FmuError(
                f"the scenario's train has {n} wheelsets but this FMU was built for "
                f"{self.train} ({self.n_wheelsets} wheelsets; FMI 2.0 variables are fixed "
                "when an FMU is built): rebuild the FMUs for this scenario (ttbi build-fmus "
                "--scenario FILE)")
        self._cache = (key, sections)
        return sections
