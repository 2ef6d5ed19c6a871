"""The loader's buffer path of fmi2GetReal / fmi2SetReal (orchestrator/fmu_build/loader.c,
point 8; the slave's get_real_into / set_real_from): blocks of 16 values or more reach the
slave as memoryviews of the host's arrays instead of one Python object per value.

Reference: the same variables read and written one value per call, which always goes
through pythonfmu's own conversion (the loader's buffer path starts at 16 values). Both
must give the same bits.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from orchestrator.fmi import FMIError

from ._support import opened
from .test_state import DT, _track_inputs


def _one_by_one(s, names):
    return np.array([s.get_real(n)[0] for n in names])


@pytest.mark.parametrize("name", ["TrackBridge", "Vehicle"])
def test_block_reads_equal_reads_of_one_value(fmus, name):
    with opened(fmus[name], name.lower()) as s:
        outs = s.names("output")
        assert len(outs) > 100                            # ports, monitors and partials
        if name == "TrackBridge":
            _track_inputs(s, 0)
        s.do_step(0.0, DT)
        block = s.get_real(outs)
        np.testing.assert_array_equal(block, _one_by_one(s, outs))
        assert np.isfinite(block).sum() > 0.9 * block.size
        part = outs[5:40]                                 # a block that is not all of them
        np.testing.assert_array_equal(s.get_real(part), _one_by_one(s, part))


def test_block_writes_equal_writes_of_one_value(fmus):
    with opened(fmus["TrackBridge"], "tb") as s:
        _track_inputs(s, 0)
        s.do_step(0.0, DT)
        state = s.get_state()
        ins = [n for n in s.names("input") if n.endswith((".Fz", ".Fy"))]
        assert len(ins) >= 16
        u = 7e4 + 10.0 * np.arange(len(ins))
        outs = s.names("output")
        runs = []
        for block in (True, False):
            s.set_state(state)
            _track_inputs(s, 1)
            if block:
                s.set_real(ins, u)
            else:
                for n, x in zip(ins, u, strict=True):
                    s.set_real(n, x)
            np.testing.assert_array_equal(_one_by_one(s, ins), u)
            s.do_step(DT, DT)
            runs.append(s.get_real(outs))
        s.free_state(state)
        np.testing.assert_array_equal(runs[0], runs[1])


def test_an_exception_in_the_buffer_path_is_an_fmi_error_with_its_message(fmus):
    """In this process fmpy runs the FMU's Python in this interpreter, so its slave class
    can be reached and made to fail."""
    with opened(fmus["TrackBridge"], "tb") as s:
        s.do_step(0.0, DT)
        outs = s.names("output")[:20]
        classes = {m.CoSimSlave for k, m in list(sys.modules.items())   # every FMU's copy
                   if k.endswith("fmu_runtime.slave") and hasattr(m, "CoSimSlave")
                   and "resources" in str(getattr(m, "__file__", ""))}
        assert classes
        orig = {c: c._read_array for c in classes}

        def broken(self, plan, n):
            raise RuntimeError("made to fail by the test")

        for c in classes:
            c._read_array = broken
        try:
            with pytest.raises(FMIError, match="made to fail by the test") as exc:
                s.get_real(outs)
        finally:
            for c, f in orig.items():
                c._read_array = f
        assert "fmi2GetReal: the Python slave raised an exception" in str(exc.value)
        assert any("made to fail" in m.message for m in s.log)
        np.testing.assert_array_equal(s.get_real(outs), _one_by_one(s, outs))   # usable


def test_after_fmi2Reset_blocks_come_from_the_new_slave(fmus):
    """pythonfmu's fmi2Reset makes a new Python slave (PySlaveInstance::initialize); the
    loader must take that one's buffer methods, not keep the old slave's."""
    with opened(fmus["TrackBridge"], "tb") as s:
        _track_inputs(s, 0)
        s.do_step(0.0, DT)
        outs = s.names("output")
        stepped = s.get_real(outs)
        s._call("fmi2Reset", s._fmu.reset)
        s.setup()
        fresh = s.get_real(outs)
        np.testing.assert_array_equal(fresh, _one_by_one(s, outs))
        assert not np.array_equal(fresh, stepped, equal_nan=True)


def test_host_block_write_of_a_read_only_array(fmus):
    """The host's block setReal (more than 32 values, a ctypes view of the array) takes a
    read-only array too (it is copied first): the 40 rail inputs of the vehicle read back
    as written, bit for bit."""
    with opened(fmus["Vehicle"], "v") as s:
        ins = [n for n in s.names("input") if ".rail_" in n]
        assert len(ins) > 32
        vrs = [s.vr(n) for n in ins]
        u = 1e-4 * np.arange(1, len(ins) + 1)
        u.flags.writeable = False
        s.set_real_vr(vrs, u)
        np.testing.assert_array_equal(_one_by_one(s, ins), u)
        np.testing.assert_array_equal(s.get_real_vr(vrs), u)       # the block read too
