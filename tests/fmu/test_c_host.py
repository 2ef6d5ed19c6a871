"""The FMUs in a host that is not Python: a plain C program (tests/fmu/c/host.c, compiled
with ``cc``) loads ``binaries/linux64/<id>.so`` of each unzipped FMU, as the FMU Compliance
Checker, OMSimulator or Dymola do, started with an EMPTY environment (no PATH, no
LD_PRELOAD, no PYTHONPATH, no venv): the FMUs' loader finds and starts the Python they were
built with by itself.

References: the same fixed-step Jacobi scheme run by fmpy in this Python process
(tests/fmu/_support.jacobi_fmpy, libcosim's order) gives bit-identical values; the loader's
messages for a missing Python, a wrong version and a missing package (docs/fmus.md).
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.fmi import read_model
from orchestrator.fmu_build import ensure_fmus

from ._support import jacobi_fmpy

HERE = Path(__file__).parent
GIRDER = HERE.parent / "cosim" / "girder.toml"     # explicit coupling stable on the girder
DT = 5e-4
STEPS = 1000


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import fmpy

    cc = shutil.which("cc")
    assert cc, "the tests need a C compiler (cc)"
    exe = tmp_path_factory.mktemp("host") / "host"
    subprocess.run([cc, "-O2", "-Wall", "-Werror", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    "-o", str(exe), str(HERE / "c" / "host.c"), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="module")
def girder_fmus(fmu_cache: Path) -> dict[str, Path]:
    return ensure_fmus(GIRDER, fmu_cache)


def _unzip(fmu: Path, folder: Path) -> Path:
    if not folder.is_dir():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder)
        for so in (folder / "binaries" / "linux64").glob("*.so"):
            so.chmod(0o755)
    return folder


def _run(host: Path, plan: Path, env: dict[str, str] | None = None
         ) -> subprocess.CompletedProcess:
    return subprocess.run([str(host), str(plan)], capture_output=True, text=True,
                          env=env or {}, timeout=600)


def _plan(path: Path, fmus: list[tuple[Path, str]], record: list[tuple[int, int]],
          connect: list[tuple[int, int, int, int]] = (), steps: int = STEPS) -> Path:
    lines = [f"fmu {d} {name}" for d, name in fmus]
    lines += [f"connect {i} {a} {j} {b}" for i, a, j, b in connect]
    lines += [f"record {i} {vr}" for i, vr in record]
    lines.append(f"steps {steps} {DT!r}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(out: str) -> np.ndarray:
    return np.array([[float(x) for x in ln.split()[3:]] for ln in out.splitlines()
                     if ln.startswith("row ")])


@pytest.mark.parametrize("name", ["Vehicle", "TrackBridge"])
def test_each_fmu_alone_in_a_c_host_with_an_empty_environment(host, fmus, tmp_path, name):
    """Instantiate, initialize, 1000 steps, terminate, free, exit 0; the FMU runs on its
    input start values (the coupled static equilibrium): the train stays at rest on the
    rail, the track–bridge stays deflected under the standing train."""
    d = _unzip(fmus[name], tmp_path / name)
    info = read_model(fmus[name])
    outs = info.names("output")[:6]
    res = _run(host, _plan(tmp_path / "plan", [(d, name.lower())],
                           [(0, info.variables[n].vr) for n in outs]))
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "host: exit 0" in res.stdout and "log Error" not in res.stdout
    rows = _rows(res.stdout)
    assert rows.shape == (STEPS + 1, len(outs)) and np.isfinite(rows).all()


def test_the_loader_takes_the_slaves_buffer_path_in_a_c_host(host, fmus, tmp_path):
    """The Python that the loader itself started gives it the slave's get_real_into /
    set_real_from (loader.c, point 8), as fmpy's Python does (tests/fmu/test_buffer_path.py
    checks the values)."""
    d = _unzip(fmus["TrackBridge"], tmp_path / "tb")
    info = read_model(fmus["TrackBridge"])
    res = _run(host, _plan(tmp_path / "plan", [(d, "track_bridge")],
                           [(0, info.variables[info.names("output")[0]].vr)], steps=3),
               env={"TTBI_FMU_LOADER_DEBUG": "1"})
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "track_bridge: buffer path for fmi2GetReal/fmi2SetReal: yes" in res.stderr


def test_the_pair_in_a_c_host_equals_the_same_scheme_in_fmpy(host, girder_fmus, tmp_path):
    """Vehicle and TrackBridge coupled by the C host (Jacobi, H = dt, 1000 steps, empty
    environment) against the same scheme run by fmpy in this process: bit for bit."""
    V, T = girder_fmus["Vehicle"], girder_fmus["TrackBridge"]
    iv, it = read_model(V), read_model(T)
    conns = [(0, iv.variables[n].vr, 1, it.variables[n].vr) for n in iv.names("output")
             if n in it.variables and it.variables[n].causality == "input"]
    conns += [(1, it.variables[n].vr, 0, iv.variables[n].vr) for n in it.names("output")
              if n in iv.variables and iv.variables[n].causality == "input"]
    record = ["vehicle.wheelset[1].left.Fz", "vehicle.car[1].body.az",
              "track_bridge.bridge.span[1].mid.uz", "track_bridge.wheelset[2].right.rail_z"]
    rec = [(0 if r.startswith("vehicle.") else 1,
            (iv if r.startswith("vehicle.") else it).variables[r.split(".", 1)[1]].vr)
           for r in record]
    plan = _plan(tmp_path / "plan", [(_unzip(V, tmp_path / "V"), "vehicle"),
                                     (_unzip(T, tmp_path / "T"), "track_bridge")], rec, conns)
    res = _run(host, plan)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    got = _rows(res.stdout)[1:]
    ref = jacobi_fmpy(V, T, STEPS, DT, record, set_before_exit=True)
    np.testing.assert_array_equal(got, ref)
    assert np.ptp(ref[:, 0]) > 1000.0                  # coupled dynamics, not a flat line


def _local_ini(folder: Path, **keys: str) -> None:
    (folder / "resources" / "ttbi_fmu_python.local.ini").write_text(
        "".join(f"{k}={v}\n" for k, v in keys.items()))


def test_what_the_loader_says_when_python_cannot_be_used(host, fmus, tmp_path):
    """No Python, the wrong version, a missing package: fmi2Instantiate returns NULL after
    a log message naming what is missing and how to fix it; the host exits normally
    (rc 2 of host.c: instantiate returned NULL), no crash at exit."""
    fmu = fmus["Vehicle"]
    cases = {
        "no_python": ({"TTBI_FMU_LIBPYTHON": "/nonexistent/libpython3.11.so.1.0"}, {},
                      ["no usable Python: cannot load '/nonexistent/libpython3.11.so.1.0'",
                       "Fix: set TTBI_FMU_PYTHON"]),
        "no_python_anywhere": ({}, {"version": "3.99", "libpython": "/gone/libpython3.99.so",
                                    "executable": "/gone/python3.99"},
                               ["no Python 3.99 found for this FMU. Tried:",
                                "Fix: install Python 3.99"]),
        "wrong_version": ({}, {"version": "3.10"},
                          ["Python version mismatch:", "but this FMU was built for Python 3.10",
                           "Fix: set TTBI_FMU_PYTHON to a Python 3.10 interpreter"]),
        "missing_package": ({}, {"requires": "numpy,ttbi_no_such_package"},
                            ["the slave's Python packages cannot be imported",
                             "ttbi_no_such_package (ModuleNotFoundError",
                             "-m pip install ttbi_no_such_package"]),
    }
    for case, (env, ini, expected) in cases.items():
        d = _unzip(fmu, tmp_path / case)
        if ini:
            _local_ini(d, **ini)
        res = _run(host, _plan(tmp_path / f"{case}.plan", [(d, "v")], []), env)
        assert res.returncode == 2, (case, res.returncode, res.stdout[-2000:], res.stderr)
        assert "fmi2Instantiate of v returned NULL" in res.stdout, case
        for text in expected:
            assert text in res.stdout, (case, text, res.stdout[-2000:])
