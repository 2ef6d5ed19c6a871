"""Building the FMUs: validity (fmpy validate), the model description, reproducibility,
caching, bundling (the FMUs run without the host's packages) and build errors."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from orchestrator import scenario as scn
from orchestrator.cli import build_fmus_main
from orchestrator.fmu_build import FmuBuildError, ensure_fmus

from ._support import run_script
from .conftest import SMALL


@pytest.mark.parametrize("name", ["Vehicle", "TrackBridge"])
def test_fmpy_validate_reports_no_problems(fmus, name):
    """`fmpy validate` (schema, names, ModelStructure, start values, units) is clean."""
    res = subprocess.run([str(Path(sys.executable).with_name("fmpy")), "validate",
                          str(fmus[name])], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "No problems found" in res.stdout
    assert validate_fmu(str(fmus[name])) == []


def test_model_description(fmus, small_text):
    md = {k: read_model_description(str(p)) for k, p in fmus.items()}
    v = {x.name: x for x in md["Vehicle"].modelVariables}
    t = {x.name: x for x in md["TrackBridge"].modelVariables}
    # interface of docs/architecture.md, 4 wheelsets x 2 sides
    for i in range(1, 5):
        assert v[f"wheelset[{i}].x"].causality == "output" and v[f"wheelset[{i}].x"].unit == "m"
        assert t[f"wheelset[{i}].x"].causality == "input"
        for s in ("left", "right"):
            for f in ("Fz", "Fy"):
                assert v[f"wheelset[{i}].{s}.{f}"].causality == "output"
                assert t[f"wheelset[{i}].{s}.{f}"].causality == "input"
                assert v[f"wheelset[{i}].{s}.{f}"].unit == "N"
            for k, unit in (("z", "m"), ("vz", "m/s"), ("y", "m"), ("vy", "m/s"),
                            ("phi", "rad")):
                assert v[f"wheelset[{i}].{s}.rail_{k}"].causality == "input"
                assert t[f"wheelset[{i}].{s}.rail_{k}"].causality == "output"
                assert t[f"wheelset[{i}].{s}.rail_{k}"].unit == unit
    assert len([x for x in v.values() if x.causality == "input"]) == 40
    assert len([x for x in t.values() if x.causality == "input"]) == 20
    # monitors
    for name in ("car[1].body.az", "car[1].bogie[2].ay", "wheelset[3].QP", "wheelset[4].dPP"):
        assert v[name].causality == "output"
    assert v["car[1].body.az"].unit == "m/s2"
    for name, unit in (("bridge.span[1].mid.uz", "m"), ("bridge.span[1].mid.az", "m/s2"),
                       ("slab.span[1].mid.uz", "m")):
        assert t[name].causality == "output" and t[name].unit == unit
    # outputs are calculated (lazy static state in initialization), not exact
    assert all(x.initial == "calculated" for x in [*v.values(), *t.values()]
               if x.causality == "output")
    # parameters and their built defaults; the TOML text survives exactly (newlines)
    assert v["scenario"].start == small_text == t["scenario"].start
    assert float(v["speed"].start) == 50.0 and float(v["dt"].start) == 5e-4
    assert int(t["n_cars"].start) == 1 and t["truncation"].start in ("false", False)
    assert t["slab_element"].start == "double_beam"
    assert float(t["slab_spacing"].start) == 0.1 and float(t["boundary_length"].start) == 40.0
    for m in md.values():
        assert float(m.defaultExperiment.stepSize) == 5e-4
        assert float(m.defaultExperiment.stopTime) == pytest.approx(0.04)
        assert m.coSimulation.canGetAndSetFMUstate and m.coSimulation.canSerializeFMUstate


def test_build_is_reproducible_and_cached(fmus, tmp_path):
    """Same sources and scenario → byte-identical FMUs; a second call reuses the cache."""
    again = ensure_fmus(SMALL, tmp_path, partials=True)
    for name in fmus:
        assert again[name].read_bytes() == fmus[name].read_bytes()
    mtimes = {n: p.stat().st_mtime_ns for n, p in again.items()}
    said = []
    third = ensure_fmus(SMALL, tmp_path, partials=True, log=said.append)
    assert third == again and "reused" in said[0]
    assert {n: p.stat().st_mtime_ns for n, p in third.items()} == mtimes
    other = ensure_fmus(SMALL.read_text().replace("speed = 50.0", "speed = 40.0"), tmp_path)
    assert other["Vehicle"].parent != again["Vehicle"].parent


def test_bundle_layout(fmus):
    """Each FMU carries its own, uniquely named root package mirroring the source tree (its
    model package, the scenario validator, the FMU runtime) and build.json; no top-level
    module named like the host's packages."""
    for name, pkg, model in (("Vehicle", "ttbi_vehicle_", "fmu_vehicle"),
                             ("TrackBridge", "ttbi_track_bridge_", "fmu_track_bridge")):
        with zipfile.ZipFile(fmus[name]) as zf:
            names = zf.namelist()
        tops = {n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") > 1}
        root = next(t for t in tops if t.startswith(pkg))
        assert tops == {"pythonfmu", root}
        for part in (f"{model}/slave.py", "orchestrator/scenario/schema.py",
                     "orchestrator/fmu_runtime/slave.py", "orchestrator/errors.py"):
            assert f"resources/{root}/{part}" in names, part
        assert "resources/build.json" in names
        other = "fmu_track_bridge" if model == "fmu_vehicle" else "fmu_vehicle"
        assert not any(f"/{other}/" in n or n.startswith(("resources/orchestrator/",
                                                           f"resources/{model}/"))
                       for n in names)
        assert not any("/orchestrator/master/" in n or "/orchestrator/fmi/" in n
                       for n in names)


def test_fmus_run_without_the_host_packages(fmus):
    """In a process where orchestrator, fmu_vehicle and fmu_track_bridge cannot be imported,
    both FMUs instantiate, initialize and step (they use what they bundle)."""
    code = textwrap.dedent(f"""
        import sys
        for m in ("orchestrator", "fmu_vehicle", "fmu_track_bridge"):
            sys.modules[m] = None          # any import of them fails
        from fmpy import simulate_fmu
        for p in ({str(fmus['Vehicle'])!r}, {str(fmus['TrackBridge'])!r}):
            r = simulate_fmu(p, stop_time=0.005)
            print(len(r), r.dtype.names[1])
        """)
    res = run_script(code)
    assert res.returncode == 0, res.stderr
    printed = [ln for ln in res.stdout.splitlines() if not ln.startswith("[")]   # not logs
    assert " ".join(printed).split() == ["11", "wheelset[1].x", "11", "wheelset[1].left.rail_z"]


def test_build_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\nspeed = -1\n")
    with pytest.raises(scn.ScenarioError, match="simulation.speed"):
        ensure_fmus(bad, tmp_path)
    rigid_forces = SMALL.read_text().replace('type = "slab"', 'type = "rigid"').replace(
        'model = "multibody"\nn_cars = 1', 'model = "moving_force"\naxle_positions = [0.0]\n'
        'axle_loads = [1e5]').replace('slab_element = "double_beam"\nslab_element_length = 1.4'
                                      '\nslab_lateral_divisions = 1\napproach_length = 10.0\n'
                                      'exit_length = 10.0\n', '')
    with pytest.raises(FmuBuildError, match="gives no FMU"):
        ensure_fmus(rigid_forces, tmp_path)
    assert build_fmus_main(["--scenario", str(bad), "--out", str(tmp_path), "--no-ssp"]) == 2
    assert build_fmus_main(["--scenario", str(tmp_path / "missing.toml"), "--no-ssp",
                            "--out", str(tmp_path)]) == 2


def test_command_line_builds_both_fmus(fmus, fmu_cache, tmp_path, capsys):
    out = tmp_path / "out"
    rc = build_fmus_main(["--scenario", str(SMALL), "--out", str(out), "--no-ssp",
                          "--cache", str(fmu_cache), "--partials", "--no-affine"])
    assert rc == 0
    for name in ("Vehicle", "TrackBridge"):
        assert (out / f"{name}.fmu").read_bytes() == fmus[name].read_bytes()
    assert "reused" in capsys.readouterr().out


def test_two_builds_of_the_vehicle_fmu_in_one_process(fmus, small_text, tmp_path):
    """A 1-car and a 2-car Vehicle.fmu (different builds, hence different package names)
    instantiated side by side: each has its own variables and defaults (pythonfmu runs both
    in one interpreter)."""
    from ._support import opened

    two = ensure_fmus(small_text.replace("n_cars = 1", "n_cars = 2").replace(
        "exit_length = 10.0", "exit_length = 40.0").replace(
        "start_position = 25.0", "start_position = 46.0"), tmp_path)["Vehicle"]
    with opened(fmus["Vehicle"], "one") as a, opened(two, "two") as b:
        assert len(a.names("input")) == 40 and len(b.names("input")) == 80
        for s in (a, b):
            s.do_step(0.0, 5e-4)
        xa = a.get_real([f"wheelset[{i}].x" for i in range(1, 5)])
        xb = b.get_real([f"wheelset[{i}].x" for i in range(1, 9)])
        assert b.get_integer(["n_cars"]) == [2] and a.get_integer(["n_cars"]) == [1]
    assert xa.tolist() == pytest.approx([25.025, 22.525, 7.525, 5.025])
    assert xb[:4].tolist() == pytest.approx((xa + 21.0).tolist())
    assert xb[4:].tolist() == pytest.approx((xa - 4.0).tolist())       # car length 25 m


def test_builds_share_one_compilation_of_the_kernels(fmus, fmu_cache, tmp_path):
    """Two builds (with partials, and lean) of the same code run in fresh processes with an
    empty kernel cache: the first compiles the numba kernels into one folder per kernel
    module (named by the module and its source's hash, not by the build), the second
    adds no folder and no compiled file: it loaded the first one's."""
    lean = ensure_fmus(SMALL, fmu_cache)
    cache = tmp_path / "kernels"
    env = {**os.environ, "TTBI_KERNEL_CACHE": str(cache)}
    code = textwrap.dedent("""
        from pathlib import Path
        from orchestrator.apps.cosim import warm_kernels
        warm_kernels({{"v": Path({v!r}), "t": Path({t!r})}}, 5e-4)
    """)

    def files() -> set[str]:
        return {str(f.relative_to(cache)) for f in cache.rglob("*") if f.is_file()}

    seen = []
    for pair in (fmus, lean):
        res = run_script(code.format(v=str(pair["Vehicle"]), t=str(pair["TrackBridge"])), env)
        assert res.returncode == 0, res.stderr[-2000:]
        seen.append(files())
    folders = {f.split("/")[0] for f in seen[0]}
    assert len(folders) == 2 and all(f.startswith("ttbi_kernels_") for f in folders), folders
    assert any(f.endswith(".nbc") for f in seen[0])          # compiled code was cached
    assert seen[1] == seen[0]


@pytest.fixture(scope="module")
def lean(fmu_cache):
    """The FMUs other tools get (``ttbi build-fmus`` without ``--partials``)."""
    return ensure_fmus(SMALL, fmu_cache)


def _variants(fmus, lean):
    return [(f"{name} {kind}", path) for kind, pair in (("partials", fmus), ("lean", lean))
            for name, path in pair.items()]


def test_model_descriptions_validate_against_the_fmi2_schema(fmus, lean):
    """modelDescription.xml of both FMUs, with and without partials, is valid against the
    FMI 2.0 XSD (fmpy/schema/fmi2, as published with the standard)."""
    import fmpy
    from lxml import etree

    xsd = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    for label, path in _variants(fmus, lean):
        with zipfile.ZipFile(path) as zf:
            doc = etree.fromstring(zf.read("modelDescription.xml"))
        assert schema.validate(doc), f"{label}: {schema.error_log}"
        cs = doc.find("CoSimulation")
        # H must be a multiple of the FMU's internal step: not any step size
        assert cs.get("canHandleVariableCommunicationStepSize") == "false", label


def test_partial_derivative_outputs_only_when_asked(fmus, lean):
    """Without ``--partials`` no ∂output/∂input variable; with them each one names an
    output and an input of its FMU and carries the quotient of their units, declared in
    UnitDefinitions. The declared dependencies follow the physics: a wheelset's position
    depends on no input (the vehicle runs at constant speed), its contact forces on the rail
    state (the multibody car uses rail z, y, vy); the rail state on the positions and the
    forces, the partials on the positions."""
    from orchestrator.fmu_runtime.naming import parse_partial

    for name in ("Vehicle", "TrackBridge"):
        lean_md = read_model_description(str(lean[name]))
        full_md = read_model_description(str(fmus[name]))
        assert not [v for v in lean_md.modelVariables if parse_partial(v.name)]
        plain = {v.name: v for v in lean_md.modelVariables}
        partials = [v for v in full_md.modelVariables if parse_partial(v.name)]
        assert len(partials) > 0
        declared = {u.name for u in full_md.unitDefinitions}
        for v in partials:
            out, inp = parse_partial(v.name)
            assert plain[out].causality == "output" and plain[inp].causality == "input"
            want = plain[out].unit if plain[inp].unit is None else None
            assert v.unit in declared and v.unit is not None and want is None
        units = {parse_partial(v.name): v.unit for v in partials}
        deps = {o.variable.name: {d.name for d in o.dependencies or []}
                for o in full_md.outputs}
        if name == "Vehicle":
            assert units[("wheelset[1].left.Fz", "wheelset[1].left.rail_z")] == "N/m"
            assert units[("wheelset[1].left.Fy", "wheelset[1].left.rail_vy")] == "N/(m/s)"
            assert deps["wheelset[1].x"] == set()
            # Hertz on the vertical gap, creep on the lateral displacement and velocity
            assert deps["wheelset[2].right.Fz"] >= {"wheelset[2].right.rail_z",
                                                     "wheelset[2].right.rail_y",
                                                     "wheelset[2].right.rail_vy"}
            assert not any(d.endswith((".Fz", ".Fy", ".x")) for d in deps["wheelset[2].right.Fz"])
        else:
            assert units[("wheelset[1].left.rail_z", "wheelset[1].left.Fz")] == "m/N"
            assert units[("wheelset[1].left.rail_vz", "wheelset[1].left.Fz")] == "(m/s)/N"
            assert deps["wheelset[1].left.rail_z"] >= {"wheelset[1].x", "wheelset[1].left.Fz",
                                                       "wheelset[4].right.Fz"}
            first = next(v.name for v in partials)
            assert deps[first] == {f"wheelset[{i}].x" for i in range(1, 5)}


def test_archive_carries_loader_documentation_and_requirements(fmus, lean):
    """Each FMU: the loader as binaries/linux64/<id>.so with pythonfmu's binary beside it,
    the record of its Python (the building interpreter), resources/requirements.txt equal to
    the runtime dependencies declared in pyproject.toml, documentation/index.html; and no
    path of the build machine in build.json or the model description."""
    from packaging.requirements import Requirement

    try:
        import tomllib
    except ModuleNotFoundError:         # Python 3.10
        import tomli as tomllib

    root = Path(__file__).resolve().parents[2]
    declared = {Requirement(r).name: Requirement(r) for r in tomllib.loads(
        (root / "pyproject.toml").read_text())["project"]["dependencies"]}
    for label, path in _variants(fmus, lean):
        ident = read_model_description(str(path)).coSimulation.modelIdentifier
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            loader = zf.read(f"binaries/linux64/{ident}.so")
            ini = zf.read("resources/ttbi_fmu_python.ini").decode()
            reqs = zf.read("resources/requirements.txt").decode().split("\n")
            doc = zf.read("documentation/index.html").decode()
            private = zf.read("resources/build.json") + zf.read("modelDescription.xml")
        assert f"binaries/linux64/{ident}.pythonfmu.so" in names, label
        assert b"ttbi-fmu-loader" in loader
        cfg = dict(ln.split("=", 1) for ln in ini.splitlines() if "=" in ln and ln[0] != "#")
        assert cfg["version"] == "{}.{}".format(*sys.version_info[:2])
        assert cfg["executable"] == sys.executable
        for r in filter(None, reqs):
            req = Requirement(r)
            assert req.name in declared and req.specifier == declared[req.name].specifier, r
            assert req.marker == declared[req.name].marker, r
        assert {Requirement(r).name for r in filter(None, reqs)} == (
            set(declared) - {"matplotlib", "tqdm", "fmpy", "pythonfmu", "h5py", "pandas",
                             "dask", "filelock"})
        assert "TTBI_FMU_PYTHON" in doc and "wheelset[1]" in doc
        assert str(root).encode() not in private and b"/tmp/" not in private, label
