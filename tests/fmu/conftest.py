"""Fixtures of the FMU tests: the FMUs of ``small.toml``, built once per session into a
temporary cache (orchestrator.fmus.ensure_fmus), and loading through orchestrator.fmi (whose
import installs the exit-safety hook of docs/architecture.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator import fmi  # noqa: F401 - exit safety for every FMU loaded in this process
from orchestrator import scenario as scn
from orchestrator.fmu_build import ensure_fmus

from ..conftest import shared_tmp

SMALL = Path(__file__).with_name("small.toml")


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared_tmp(tmp_path_factory, "fmu_cache")


@pytest.fixture(scope="session")
def fmus(fmu_cache: Path) -> dict[str, Path]:
    """{"Vehicle": path, "TrackBridge": path} built for tests/fmu/small.toml, with the
    partial-derivative outputs (as ttbi's own master builds them)."""
    return ensure_fmus(SMALL, fmu_cache, partials=True)


@pytest.fixture(scope="session")
def small_text() -> str:
    return SMALL.read_text(encoding="utf-8")


@pytest.fixture(scope="session")
def small_sections() -> dict:
    return scn.load(SMALL)
