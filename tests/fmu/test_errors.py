"""Bad input through FMI: the FMU logs the reason with status fmi2Error and refuses the
step (fmi2DoStep returns fmi2Discard: the only non-OK status a pythonfmu slave can return
without crashing its host, see orchestrator/slave_base.py); the process goes on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import simulate_fmu

from orchestrator.fmi import FMIError

from ._support import force_names, opened

DT = 5e-4


def _logged(slave, status="ERROR") -> str:
    return "\n".join(m.message for m in slave.log if m.status == status)


def _refused(slave, t=0.0, H=DT) -> FMIError:
    with pytest.raises(FMIError) as info:
        slave.do_step(t, H)
    assert info.value.status == "DISCARD"
    return info.value


@pytest.mark.parametrize("name", ["Vehicle", "TrackBridge"])
def test_negative_speed(fmus, name):
    with opened(fmus[name], "bad", {"speed": -5.0}) as s:
        assert "parameter speed = -5: simulation.speed = -5: must be a number > 0" \
            in _logged(s)
        err = _refused(s)
        assert "doStep refused" in str(err) and "simulation.speed" in str(err)
        assert math.isnan(s.get_real([s.names("output")[0]])[0])
    with opened(fmus[name], "good") as s:          # the process goes on
        s.do_step(0.0, DT)


def test_unknown_scenario_key_and_malformed_toml(fmus, small_text):
    bad = small_text.replace("[simulation]", "[simulation]\nspeeed = 3.0")
    with opened(fmus["Vehicle"], "v", {"scenario": bad}) as s:
        assert "unknown key simulation.speeed; keys of [simulation]:" in _logged(s)
        _refused(s)
    with opened(fmus["TrackBridge"], "t", {"scenario": "[simulation\ndt = 1"}) as s:
        assert "parameter scenario is not valid TOML" in _logged(s)
        _refused(s)


def test_train_of_another_size_is_refused(fmus, small_text):
    longer = small_text.replace("exit_length = 10.0", "exit_length = 20.0")
    with opened(fmus["Vehicle"], "v", {"n_cars": 2, "scenario": longer}) as s:
        msg = _logged(s)
        assert "8 wheelsets but this FMU was built for 1 multibody car (4 wheelsets" in msg
        assert "rebuild the FMUs" in msg
        _refused(s)
    other = small_text.replace('slab_element = "double_beam"', 'slab_element = "thin_plate"')
    with opened(fmus["TrackBridge"], "t", {"scenario": other.replace("n_spans = 1",
                                                                     "n_spans = 2")}) as s:
        assert "other monitor channels than the FMU was built with" in _logged(s)


def test_nan_force_input_then_recovery(fmus):
    """A NaN force is refused before any arithmetic (the state stays at t); with a finite
    value the same step then gives exactly what it gives without the NaN episode."""
    f = force_names(4)
    with opened(fmus["TrackBridge"], "ref") as s:
        s.do_step(0.0, DT)
        ref = s.get_real(s.names("output"))
    with opened(fmus["TrackBridge"], "nan") as s:
        good = s.get_real([f["Fz"][1]])[0]
        s.set_real([f["Fz"][1]], [float("nan")])
        err = _refused(s)
        assert "input wheelset[1].right.Fz = nan is not finite" in str(err)
        s.set_real([f["Fz"][1]], [good])
        s.do_step(0.0, DT)
        np.testing.assert_array_equal(s.get_real(s.names("output")), ref)


def test_step_size_and_time_are_checked(fmus):
    with opened(fmus["Vehicle"], "v") as s:
        err = _refused(s, 0.0, 0.7 * DT)
        assert "is not a positive multiple of the internal time step dt = 0.0005 s" in str(err)
        err = _refused(s, 1.0, DT)
        assert "currentCommunicationPoint = 1 s but the FMU is at t = 0 s" in str(err)
        s.do_step(0.0, 2 * DT)               # k·dt is fine
        s.do_step(2 * DT, DT)


def test_newton_failure_is_refused_and_the_fmu_stays_at_t(fmus, small_text):
    """One Newton iteration allowed: the vehicle step fails; the FMU stays at t."""
    text = small_text.replace("[track]", "[contact]\nnewton_max_iter = 1\n\n[track]")
    with opened(fmus["Vehicle"], "v", {"scenario": text}) as s:
        x0 = s.get_real(["wheelset[1].x"])[0]
        s.set_real(["wheelset[1].left.rail_z"], [2e-4])
        err = _refused(s, 0.0, 3 * DT)
        assert "Newton did not converge in 1 iterations" in str(err)
        assert "the FMU stays at t = 0 s" in str(err)
        assert s.get_real(["wheelset[1].x"])[0] == x0


def test_parameters_are_fixed_after_initialization(fmus):
    with opened(fmus["Vehicle"], "v") as s:
        s.set_real(["speed"], [10.0])
        assert "parameter speed is fixed" in _logged(s)
        assert s.get_real(["speed"])[0] == 50.0
        s.do_step(0.0, DT)


def test_fmpy_simulate_with_a_bad_parameter_stops_and_the_process_goes_on(fmus, capfd):
    """fmpy's simulate_fmu stops at t = 0 after the refused step (it does not raise: see
    orchestrator/slave_base.py); the reason is in the FMI log (with debug logging, which
    pythonfmu needs to forward any message) and on stderr."""
    logged = []
    r = simulate_fmu(str(fmus["Vehicle"]), start_values={"speed": -1.0}, stop_time=0.01,
                     logger=lambda *a: logged.append(a[-1]), debug_logging=True)
    assert r["time"][-1] == 0.0
    assert any(b"simulation.speed = -1" in m for m in logged if isinstance(m, bytes))
    assert "simulation.speed = -1" in capfd.readouterr().err
    r = simulate_fmu(str(fmus["Vehicle"]), stop_time=0.002)
    assert len(r) == 5 and r["time"][-1] == pytest.approx(0.002)
