"""Fixtures of the master tests: the small pythonfmu FMUs, built once per session."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from filelock import FileLock

from ..conftest import shared_tmp

FMU_SOURCES = Path(__file__).parent / "fmus"


def build_fmu(source: Path, out: Path) -> Path:
    """Build ``source`` (a pythonfmu slave file) into ``out``; returns the .fmu path."""
    before = set(out.glob("*.fmu"))
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(source), "-d", str(out),
           "--handle-state", "--serialize-state"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"building {source.name} failed:\n{res.stderr}")
    new = sorted(set(out.glob("*.fmu")) - before)
    if len(new) != 1:
        raise RuntimeError(f"building {source.name} wrote {len(new)} FMUs: {new}")
    return new[0]


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """{"a": MassA.fmu, "b": MassB.fmu} (see tests/master/fmus/*.py)."""
    out = shared_tmp(tmp_path_factory, "master_fmus")
    with FileLock(str(out) + ".lock"):               # one build for all test workers
        paths = {key: out / f"Mass{key.upper()}.fmu" for key in ("a", "b")}
        for key, path in paths.items():
            if not path.is_file():
                assert build_fmu(FMU_SOURCES / f"mass_{key}.py", out) == path
    for p in paths.values():
        assert p.is_file(), f"pythonfmu did not write {p}"
    return paths
