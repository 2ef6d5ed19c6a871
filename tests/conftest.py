"""Shared test helpers: scenario dicts built in code, validated like files."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import pytest

from orchestrator import scenario as scn

MINIMAL = {
    "simulation": {"dt": 1.0e-3, "speed": 25.0},
    "train": {"model": "moving_force", "axle_positions": [0.0], "axle_loads": [1.0e5]},
    "track": {"type": "none"},
    "bridge": {"n_spans": 1, "span_length": 25.0, "elements_per_span": 40, "E": 3.5e10,
               "I_vertical": 1.3901, "mass_per_length": 18358.0, "damping_ratio": 0.0},
}


def make_scenario(**sections) -> dict:
    """The minimal scenario with sections updated key by key, validated."""
    raw = copy.deepcopy(MINIMAL)
    for name, body in sections.items():
        raw.setdefault(name, {}).update(body)
    return scn.validate(raw)


@pytest.fixture
def minimal_raw() -> dict:
    return copy.deepcopy(MINIMAL)


def shared_tmp(factory: pytest.TempPathFactory, name: str) -> Path:
    """A folder for a session fixture's products, shared by the pytest-xdist workers of one
    run (the parent of their base temp), else a fresh temp folder. Products built in it
    must be guarded by a lock (ensure_fmus takes one; see :func:`build_once`)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        out = factory.getbasetemp().parent / name
        out.mkdir(exist_ok=True)
        return out
    return factory.mktemp(name)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """With pytest-xdist (``--dist loadgroup``, as ./test.sh runs it) the tests of one file
    run in one worker, so a module's fixtures (a comparison run, a build) are made once;
    the sweep's files share one sweep and one worker."""
    if not items or not items[0].config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        path = item.nodeid.split("::")[0]
        group = "sweep" if path.startswith("tests/sweep/") else path
        item.add_marker(pytest.mark.xdist_group(group))
