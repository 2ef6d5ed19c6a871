"""Fixtures of the co-simulation tests: the small scenarios, a private FMU build cache and
the monolithic reference runs (tight Newton tolerance), each made once per session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator import fmi  # noqa: F401 - exit safety for every FMU loaded in this process
from orchestrator import scenario as scn
from orchestrator.io.results import read_results
from orchestrator.solvers.monolithic import run_monolithic

from ..conftest import shared_tmp

HERE = Path(__file__).parent
#: slab track, strongly coupled (explicit schemes diverge), 0.04 s
SMALL = HERE / "small.toml"
#: wheels on the girder, weakly coupled (explicit schemes stable), 0.1 s
GIRDER = HERE / "girder.toml"
REFERENCE_TOL = 1e-10


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared_tmp(tmp_path_factory, "cosim_fmu_cache")


def _reference(path: Path, out: Path) -> tuple[list[str], np.ndarray]:
    sc = scn.load(path, [f"solver.tolerance={REFERENCE_TOL}"])
    run_monolithic(sc, out, str(path))
    return read_results(out)


@pytest.fixture(scope="session")
def small_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], np.ndarray]:
    """(names, rows) of the monolithic run of small.toml at tolerance 1e-10."""
    return _reference(SMALL, tmp_path_factory.mktemp("mono_small"))
