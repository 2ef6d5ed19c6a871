"""The slave classes run as plain Python objects, from the source tree and from a staged
bundle, without zipping an FMU: the same calls pythonfmu makes (setupExperiment, enter/exit
initialization, doStep, get/set by value reference) give the same values in both, and the
staged copy imports nothing of the host's packages.

Reference: the train of tests/fmu/small.toml (50 m/s, front wheelset at 25 m, dt = 0.5 ms):
after step n the first wheelset is at 25 + 50·n·dt m; it starts in static equilibrium, so a
wheel carries an eighth of the car's weight (paper Table A2: car body 45 280 kg, bogies
2 × 3 300 kg, wheelsets 4 × 1 780 kg: 59 000 kg · 9.81 m/s² / 8 = 72 348.75 N), to the
1e-3 the irregularity faded in over the first 20 m allows.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.fmu_build import build_infos, stage

from .conftest import SMALL

KEY = "f" * 64


@pytest.fixture(scope="module")
def infos(small_text: str) -> dict:
    out = build_infos(small_text, str(SMALL))
    for info in out.values():
        info["key"] = KEY
    return out


def _resources(folder: Path, info: dict) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "build.json").write_text(json.dumps(info), encoding="utf-8")
    return str(folder)


def _drive(slave, steps: int, names: list[str]) -> np.ndarray:
    """setupExperiment, initialization, ``steps`` doSteps of dt; the named outputs after
    each step, read in one block by value reference (the fast path)."""
    vr = {v.name: ref for ref, v in slave.vars.items()}
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    rows = []
    for n in range(steps):
        assert slave.do_step(n * 5e-4, 5e-4)
        rows.append(slave.get_real([vr[x] for x in names]))
    return np.array(rows)


VEHICLE_OUT = ["wheelset[1].x", "wheelset[1].left.Fz", "wheelset[4].right.Fy",
               "car[1].body.az"]
TRACK_OUT = ["wheelset[1].left.rail_z", "wheelset[2].right.rail_vz", "bridge.span[1].mid.uz"]


def test_vehicle_slave_from_the_source_tree(tmp_path: Path, infos: dict) -> None:
    from fmu_vehicle.slave import Vehicle

    s = Vehicle(instance_name="v", resources=_resources(tmp_path, infos["Vehicle"]))
    rows = _drive(s, 3, VEHICLE_OUT)
    assert rows[:, 0] == pytest.approx(25.0 + 50.0 * 5e-4 * np.arange(1, 4), abs=1e-12)
    assert rows[0, 1] == pytest.approx(59000.0 * 9.81 / 8, rel=1e-3)


def test_staged_bundle_runs_like_the_source_tree(tmp_path: Path, infos: dict) -> None:
    """TrackBridge from a staged bundle (the FMU's resources/ before zipping) against the
    class of the source tree: bit-identical outputs; the staged modules live in the bundle
    and import its own copy of the runtime."""
    from fmu_track_bridge.slave import TrackBridge

    tree = _drive(TrackBridge(instance_name="t", resources=_resources(tmp_path / "tree",
                                                                      infos["TrackBridge"])),
                  4, TRACK_OUT)
    folder = tmp_path / "bundle"
    folder.mkdir()
    entry, root, _ = stage(folder, "TrackBridge", infos["TrackBridge"])
    sys.path.insert(0, str(folder))
    try:
        mod = importlib.import_module(f"{root.name}.fmu_track_bridge.slave")
        runtime = importlib.import_module(f"{root.name}.orchestrator.fmu_runtime.slave")
    finally:
        sys.path.remove(str(folder))
    assert Path(mod.__file__).is_relative_to(folder)
    assert mod.TrackBridge.__mro__[1] is runtime.CoSimSlave       # the bundled runtime
    assert runtime.CoSimSlave is not sys.modules["orchestrator.fmu_runtime.slave"].CoSimSlave
    staged = _drive(mod.TrackBridge(instance_name="t2", resources=str(folder)), 4, TRACK_OUT)
    np.testing.assert_array_equal(staged, tree)
    assert np.abs(tree).max() > 0
    assert "from orchestrator" not in (root / "fmu_track_bridge" / "slave.py").read_text()
    assert entry.read_text().count(f"from {root.name}.fmu_track_bridge.slave import") == 1


def test_a_non_finite_output_fails_the_step_and_keeps_the_outputs(tmp_path: Path,
                                                                   infos: dict) -> None:
    """doStep refuses a step whose model output is NaN, naming the output, and the FMU's
    outputs stay those of the step before (none of the failed step's values is kept). The
    model made that step (H = dt: no snapshot), so the FMU refuses to step again until a
    state saved before is restored (FMI 2.0 §2.1.3); from it the same step gives the same
    forces as a run without the failure (the reference: a second instance). A model that
    returns only some ports leaves the others as they were."""
    from fmu_vehicle.slave import Vehicle

    s = Vehicle(instance_name="v", resources=_resources(tmp_path, infos["Vehicle"]))
    ref = Vehicle(instance_name="r", resources=_resources(tmp_path / "r", infos["Vehicle"]))
    _drive(s, 1, VEHICLE_OUT)
    _drive(ref, 1, VEHICLE_OUT)
    outputs = [ref_ for ref_, v in s.vars.items() if v.causality.name == "output"]
    before = s.get_real(outputs)
    saved = s._get_fmu_state()
    real, reports = s.macro_step, []
    s._report = lambda message, **_: reports.append(message)

    def nan_fz(*args):
        out = dict(real(*args))
        out["Fz"] = out["Fz"].copy()
        out["Fz"][1, 0] = np.nan
        return out

    s.macro_step = nan_fz
    assert not s.do_step(5e-4, 5e-4)
    assert "output Fz is not finite" in reports[-1]
    assert "refuses further steps until a state saved at or before t = 0.0005 s is " \
        "restored" in reports[-1]
    np.testing.assert_array_equal(s.get_real(outputs), before)
    s.macro_step = real
    assert not s.do_step(5e-4, 5e-4)                   # the model is past t: refused
    assert reports[-1].startswith("doStep refused: ")
    s._set_fmu_state(saved)
    assert s.do_step(5e-4, 5e-4) and ref.do_step(5e-4, 5e-4)
    np.testing.assert_array_equal(s.get_real(outputs), ref.get_real(outputs))

    s._set_fmu_state(saved)
    s.macro_step = lambda *args: {"Fy": np.zeros_like(real(*args)["Fy"])}
    assert s.do_step(5e-4, 5e-4)
    vr = {v.name: ref for ref, v in s.vars.items()}
    fz, fy = s.get_real([vr["wheelset[2].left.Fz"], vr["wheelset[2].left.Fy"]])
    assert fz == before[outputs.index(vr["wheelset[2].left.Fz"])] and fy == 0.0


@pytest.mark.parametrize("kind", ["Vehicle", "TrackBridge"])
def test_monitor_outputs_are_the_models_channels(tmp_path: Path, infos: dict,
                                                 kind: str) -> None:
    """Every monitor output, read one by one and in one block by value reference, is the
    model's own value of that channel (its ``monitors()`` dict, by name): the runtime's
    array of the monitors keeps build.json's channel order. A model that gives the wrong
    number of monitor values is reported and reads NaN."""
    from fmu_track_bridge.slave import TrackBridge
    from fmu_vehicle.slave import Vehicle
    from orchestrator.fmu_runtime.naming import fmi_name

    cls = {"Vehicle": Vehicle, "TrackBridge": TrackBridge}[kind]
    s = cls(instance_name="m", resources=_resources(tmp_path, infos[kind]))
    _drive(s, 3, [])
    vr = {v.name: ref for ref, v in s.vars.items()}
    own = s.model.monitors()
    ports = {n for p in s.OUTPUTS for n, _ in p.names(s.n_wheelsets)}   # interface outputs
    names = [c for c, _, _ in infos[kind]["monitors"] if fmi_name(c) not in ports]
    refs = [vr[fmi_name(c)] for c in names]
    assert len(names) >= 4 and any(own[c] != 0.0 for c in names)
    block = s.get_real(refs)
    single = [s.get_real([r])[0] for r in refs]
    for c, b, one in zip(names, block, single):
        assert b == one == own[c], c

    reports: list[str] = []
    s._report = lambda message, **_: reports.append(message)
    s.model_monitor_vector = lambda: np.zeros(2)
    assert s.do_step(3 * 5e-4, 5e-4)
    assert np.isnan(s.get_real([refs[-1]])[0])
    assert f"the model gives 2 monitor values, the FMU has {len(infos[kind]['monitors'])}" \
        in reports[-1]
