"""Bad input and failures: clear messages, nothing from fmpy's internals, results kept.

Reference: the issue's list (unknown scheme, H not a multiple of dt, missing FMU file,
connection to a variable that does not exist, non-convergence) plus an FMU that fails in
doStep with a logged reason, and a run that diverges.
"""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from orchestrator.fmi import FMIError
from orchestrator.master import Master, MasterError, NonConvergenceError

from ._reference import fmu_parameters
from .conftest import FMU_SOURCES

DT = 1.0e-4
CONNECTIONS = [("a.x1", "b.x1"), ("a.v1", "b.v1"), ("b.Fc", "a.F")]
P = fmu_parameters({"x10": 0.01})


def _master(fmus, **kw):
    args = {"parameters": P, "H": DT, "t_stop": 0.01, "record": ["a.x1", "b.x2"]}
    args.update(kw)
    conns = args.pop("connections", CONNECTIONS)
    return Master(fmus, conns, **args)


def _clean(msg: str) -> None:
    for internal in ("Traceback", "FMICallException", "fmpy", "ctypes"):
        assert internal not in msg, msg


def test_unknown_scheme(fmus):
    with pytest.raises(MasterError, match="unknown coupling scheme 'jakobi'; known: jacobi, "
                                          "gauss-seidel") as err:
        _master(fmus).run("jakobi")
    _clean(str(err.value))
    with pytest.raises(MasterError, match="order a,c is not a permutation of the FMUs a, b"):
        _master(fmus).run("gauss-seidel:a,c")


def test_H_not_a_multiple_of_dt(fmus):
    with pytest.raises(MasterError) as err:
        _master(fmus, H=1.5e-4)
    msg = str(err.value)
    assert "H = 0.00015 s is not an integer multiple" in msg
    assert "a: dt = 0.0001 s" in msg and "allowed: H = k × 0.0001 s" in msg
    assert "0.0002, 0.0003" in msg
    with pytest.raises(MasterError, match="must be positive"):
        _master(fmus, H=-1e-4)


def test_missing_fmu_file(fmus, tmp_path):
    with pytest.raises(MasterError, match=r"FMU 'b': FMU file not found: .*Missing\.fmu"):
        _master({"a": fmus["a"], "b": tmp_path / "Missing.fmu"})


@pytest.mark.parametrize("connections, match", [
    ([("a.x3", "b.x1")], r"connection a\.x3 → b\.x1: source 'a\.x3': FMU 'a' \(MassA\.fmu\) "
                         r"has no variable 'x3'; did you mean x1"),
    ([("c.x1", "b.x1")], r"source 'c\.x1': no FMU called 'c' \(FMUs: a, b\)"),
    ([("a.x1", "b.Fc")], r"destination 'b\.Fc' has causality 'output', expected input"),
    ([("a.F", "b.x1")], r"source 'a\.F' has causality 'input', expected output"),
    ([("a.x1", "b.x1"), ("a.v1", "b.x1")], r"input b\.x1 has two sources: a\.x1 and a\.v1"),
    ([("ax1", "b.x1")], r"'ax1' is not of the form <fmu>\.<variable>"),
    ([], "no connections between the FMUs"),
])
def test_bad_connections(fmus, connections, match):
    with pytest.raises(MasterError, match=match) as err:
        _master(fmus, connections=connections)
    _clean(str(err.value))


@pytest.mark.parametrize("kw, match", [
    ({"parameters": {"c": {"m": 1.0}}}, "parameters for unknown FMU 'c'"),
    ({"parameters": {"a": {"mass": 1.0}}}, r"parameter 'a\.mass': FMU 'a' \(MassA\.fmu\) has "
                                           "no such variable"),
    ({"parameters": {"a": {"m1": "heavy"}}}, r"parameter 'a\.m1' is Real; cannot set it to "
                                             "'heavy'"),
    ({"record": ["a.x9"]}, r"recorded variable 'a\.x9': FMU 'a' \(MassA\.fmu\) has no variable"),
    ({"bounds": {"a.z": 1.0}}, r"bounds for a\.z: neither a recorded or coupled variable"),
    ({"t_stop": 0.0}, r"t_stop = 0.0 s must be after t_start = 0.0 s"),
])
def test_bad_setup(fmus, kw, match):
    with pytest.raises(MasterError, match=match):
        _master(fmus, **kw)


def test_needs_two_fmus(fmus):
    with pytest.raises(MasterError, match="at least two FMUs, got 1"):
        Master({"a": fmus["a"]}, [], H=DT, t_stop=0.01)


def test_bad_run_options(fmus):
    m = _master(fmus)
    with pytest.raises(MasterError, match="on_nonconvergence must be 'stop' or 'warn'"):
        m.run("iterative", on_nonconvergence="ignore")
    with pytest.raises(MasterError, match="extrapolation order must be 0, 1 or 2, not 3"):
        m.run("jacobi", extrapolation=3)


def test_iterative_needs_fmu_state(fmus, tmp_path):
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(FMU_SOURCES / "mass_a.py"),
           "-d", str(tmp_path)]  # no --handle-state
    subprocess.run(cmd, check=True, capture_output=True)
    m = _master({"a": tmp_path / "MassA.fmu", "b": fmus["b"]})
    with pytest.raises(MasterError, match=r"fmi2GetFMUstate/fmi2SetFMUstate, which a cannot "
                                          r"do \(canGetAndSetFMUstate=false\)"):
        m.run("iterative:aitken")
    assert m.run("gauss-seidel").status == "stable"  # explicit schemes need no rollback


def test_nonconvergence_stop_reports_time_residual_iterations(fmus):
    with pytest.raises(NonConvergenceError) as err:
        _master(fmus).run("iterative:constant:0.1", tol=1e-12, max_iter=3)
    e = err.value
    assert e.t == pytest.approx(DT) and e.iterations == 3 and e.residual > 1e-12
    msg = str(e)
    assert msg.startswith("macro step 1 (t = 0 → 0.0001 s) did not converge: relative "
                          "residual ")
    assert "> tol 1e-12 after 3 iterations (iterative:constant:0.1)" in msg
    assert e.result.status == "not-converged"
    assert e.result.times.tolist() == [0.0]  # the rows so far: the initial one


def test_nonconvergence_warn_continues(fmus):
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = _master(fmus).run("iterative:constant:0.1", tol=1e-12, max_iter=3,
                                on_nonconvergence="warn")
    assert res.status == "stable" and len(res.times) == 101
    assert not res.converged.any() and (res.residuals > 1e-12).all()
    assert (res.iterations == 3).all() and len(res.warnings) == 100


def test_fmu_failure_keeps_results_and_reports_the_fmu_log(fmus, tmp_path):
    out = tmp_path / "rows.csv"
    params = {"a": {**P["a"], "fail_at": 0.005}, "b": P["b"]}
    with open(out, "w", newline="") as f:
        w = csv.writer(f)

        def write(t, row, info):
            w.writerow([t, *row, info.iterations])

        with pytest.raises(FMIError) as err:
            _master(fmus, parameters=params).run("iterative:iqn-ils", tol=1e-10,
                                                 callback=write)
    msg = str(err.value)
    assert "a: fmi2DoStep failed (status DISCARD) at t = 0.0049 s" in msg
    assert "MassA: simulated failure at t = 0.005 s (fail_at = 0.005 s)" in msg
    _clean(msg)
    res = err.value.result
    assert res.status == "failed" and res.times[-1] == pytest.approx(0.0049)
    assert len(res.times) == 50 and np.isfinite(res.values).all()
    rows = list(csv.reader(open(out)))
    assert len(rows) == 50 and float(rows[-1][0]) == pytest.approx(0.0049)


def test_divergence_stops_with_status_unstable(fmus):
    strong = fmu_parameters({"m1": 1.0, "m2": 2.0, "kc": 2e9, "x10": 1e-3, "x20": 1e-3})
    seen = []
    res = _master(fmus, parameters=strong, bound=1e6).run(
        "jacobi", callback=lambda t, row, info: seen.append(t))
    assert res.status == "unstable"
    assert res.message.startswith("diverged at t = ") and "|value| > bound 1e+06" in res.message
    assert seen == res.times.tolist() and len(seen) > 5  # rows so far kept and streamed
    assert res.times[-1] < 0.01


def test_fmu_failure_during_initialization(fmus):
    params = {"a": {**P["a"], "m1": 0.0}, "b": P["b"]}
    with pytest.raises(FMIError, match="float division by zero") as err:
        _master(fmus, parameters=params).run("jacobi")
    assert err.value.result.status == "failed" and err.value.result.times.size == 0
