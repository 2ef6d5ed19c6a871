"""Loading the coupled system from an SSP 1.0 system structure (SystemStructure.ssd).

Reference: the same system built in Python (components, connections, parameters); both runs
must give identical rows. SSP 1.0 elements used: ssd:Component@source, ssd:Connection,
ssd:ParameterBinding with inline ssv:ParameterSet, an external .ssv and a system-level
binding, ssd:DefaultExperiment.
"""

from __future__ import annotations

import shutil
import zipfile

import numpy as np
import pytest

from orchestrator.master import Master, MasterError, read_ssd

from ._reference import fmu_parameters

DT = 1.0e-4
P = fmu_parameters({"m1": 1.5, "k1": 800.0, "c1": 0.3, "m2": 2.0, "k2": 1500.0, "kc": 900.0,
                    "cc": 0.7, "x10": 0.01, "v20": -0.1})

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="two-masses"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">
  <ssd:System name="root">
    <ssd:Elements>
      <ssd:Component name="a" source="resources/MassA.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x1" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v1" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="a">
                <ssv:Parameters>
{a_params}
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="b" source="resources/MassB.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding source="b.ssv"/>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="a" startConnector="x1" endElement="b" endConnector="x1"/>
      <ssd:Connection startElement="a" startConnector="v1" endElement="b" endConnector="v1"/>
      <ssd:Connection startElement="b" startConnector="Fc" endElement="a" endConnector="F"/>
    </ssd:Connections>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="system">
            <ssv:Parameters>
              <ssv:Parameter name="b.cc"><ssv:Real value="{cc}"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="0.02"/>
</ssd:SystemStructureDescription>
"""

SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="b"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
{params}
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def _params(values: dict) -> str:
    return "\n".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                     for k, v in values.items())


@pytest.fixture
def ssd(fmus, tmp_path):
    (tmp_path / "resources").mkdir()
    for p in fmus.values():
        shutil.copy(p, tmp_path / "resources" / p.name)
    b = {k: v for k, v in P["b"].items() if k != "cc"}
    (tmp_path / "b.ssv").write_text(SSV.format(params=_params(b)))
    path = tmp_path / "SystemStructure.ssd"
    path.write_text(SSD.format(a_params=_params(P["a"]), cc=P["b"]["cc"]))
    return path


def test_read_ssd(ssd):
    spec = read_ssd(ssd)
    assert list(spec.fmus) == ["a", "b"] and spec.fmus["a"].name == "MassA.fmu"
    assert [(c.src, c.dst) for c in spec.connections] == [
        ("a.x1", "b.x1"), ("a.v1", "b.v1"), ("b.Fc", "a.F")]
    assert spec.parameters == P
    assert (spec.t_start, spec.t_stop) == (0.0, 0.02)


def test_master_from_ssd_equals_the_python_set_up(fmus, ssd):
    from_ssd = Master.from_ssd(ssd, H=2 * DT, record=["a.x1", "b.x2"])
    direct = Master(fmus, [("a.x1", "b.x1"), ("a.v1", "b.v1"), ("b.Fc", "a.F")], P,
                    H=2 * DT, t_stop=0.02, record=["a.x1", "b.x2"])
    r1 = from_ssd.run("iterative:iqn-ils", tol=1e-10)
    r2 = direct.run("iterative:iqn-ils", tol=1e-10)
    assert len(r1.times) == 101 and np.array_equal(r1.values, r2.values)
    assert np.abs(r1["a.x1"]).max() > 1e-3  # it moved


def test_ssp_archive_and_parameter_override(ssd, tmp_path):
    ssp = tmp_path / "two.ssp"
    with zipfile.ZipFile(ssp, "w") as z:
        for f in ("SystemStructure.ssd", "b.ssv", "resources/MassA.fmu", "resources/MassB.fmu"):
            z.write(ssd.parent / f, f)
    m = Master.from_ssd(ssp, H=DT, t_stop=0.005, parameters={"a": {"x0": 0.0}, "b": {"x0": 0.0,
                                                                                 "v0": 0.0}})
    res = m.run("gauss-seidel")
    assert res.status == "stable" and np.abs(res.values).max() == 0.0  # all at rest


def test_ssd_errors(ssd, tmp_path):
    with pytest.raises(MasterError, match="system structure file not found"):
        read_ssd(tmp_path / "none.ssd")
    text = ssd.read_text().replace('startElement="a" startConnector="x1"', 'startConnector="x1"')
    bad = tmp_path / "boundary.ssd"
    bad.write_text(text)
    with pytest.raises(MasterError, match="connections to the system boundary are not "
                                          "supported"):
        read_ssd(bad)
    bad.write_text(ssd.read_text().replace('source="b.ssv"', 'source="missing.ssv"'))
    with pytest.raises(MasterError, match=r"parameter file .*missing\.ssv .* not found"):
        read_ssd(bad)
    bad.write_text("<ssd:SystemStructureDescription")
    with pytest.raises(MasterError, match="cannot parse"):
        read_ssd(bad)
