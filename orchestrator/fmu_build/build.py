"""Build, or reuse, the project's FMI 2.0 co-simulation FMUs for a scenario.

    paths = ensure_fmus("scenarios/quick.toml")   # {"Vehicle": …, "TrackBridge": …}
    build("scenarios/quick.toml", "build/fmus", ssp_scenario="scenarios/paper.toml")

FMI 2.0 variables are fixed at build, so each build is for one scenario: its train sets the
number of wheelsets, its model the monitor channels, its text becomes the default of the
``scenario`` parameter. ``ensure_fmus`` caches builds by a SHA-256 of the scenario text, of
every source file bundled (:mod:`.bundle`), of this builder and of the pythonfmu version, in
``<cache>/<key[:16]>/``; a cached pair is reused as long as none of these changed.

Which FMUs a scenario gets: ``Vehicle.fmu`` when its train has a vehicle model
(``multibody``, ``sprung_mass``, ``moving_mass``), ``TrackBridge.fmu`` when it has a
track–bridge model (``track.type`` = ``slab`` or ``none``; with a ``moving_force`` train the
track–bridge FMU has one contact pair per axle).

After pythonfmu has written the archive it is rewritten for reproducibility and correctness:
modelDescription.xml is serialized again with ElementTree (pythonfmu's minidom pretty-printer
writes newlines in attribute values literally, which XML parsers turn into spaces: the TOML
text of the ``scenario`` start value would be destroyed), ``guid`` is a UUID-5 of the build
key, ``generationDateAndTime`` is left out, and the zip entries are sorted with a fixed
timestamp. The same inputs give a byte-identical FMU.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from filelock import FileLock

from ..errors import RunError, ScenarioError
from ..fmu_runtime import LOADER_INI
from ..scenario import loads
from ..scenario.layout import bridge_end, run_duration, step_count
from ..scenario.trains import axle_arrays, contact_count
from .bundle import BUILD_INFO, KINDS, FmuBuildError, sources, stage
from .documentation import index_html, requirements_txt
from .loader import build_loader, ini_text, loader_key, python_config

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
VEHICLE_TRAINS = ("multibody", "sprung_mass", "moving_mass")
TRACK_TYPES = ("slab", "none")
DEFAULT_SCENARIOS = ("scenarios/quick.toml",)
SSP_SCENARIO = "scenarios/paper.toml"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


# ---------------------------------------------------------------------------- inputs
def scenario_text(scenario: str | os.PathLike) -> tuple[str, str]:
    """(TOML text, label) of a scenario given as a file path or as TOML text."""
    if isinstance(scenario, os.PathLike) or (
            isinstance(scenario, str) and "\n" not in scenario and "=" not in scenario):
        p = Path(scenario)
        if not p.is_file():
            raise ScenarioError(f"scenario file not found: {p}")
        return p.read_text(encoding="utf-8"), str(p)
    return str(scenario), "<scenario text>"


def default_scenario() -> Path:
    """The scenario the FMUs are built for by default: ``scenarios/quick.toml`` (its train
    must be a vehicle)."""
    for name in DEFAULT_SCENARIOS:
        p = ROOT / name
        if p.is_file():
            try:
                if loads(p.read_text(encoding='utf-8'))["train"]["model"] in VEHICLE_TRAINS:
                    return p
            except ScenarioError:
                continue
    raise FmuBuildError("no default scenario for the FMUs: none of "
                        + ", ".join(DEFAULT_SCENARIOS) + " has a vehicle train "
                        "(train.model = 'multibody'); give one with --scenario FILE")


def _pythonfmu_version() -> str:
    if importlib.util.find_spec("pythonfmu") is None:
        raise FmuBuildError("pythonfmu is not installed; `pip install -e .` (or "
                            "`pip install pythonfmu==0.7.0`) installs it")
    return importlib.metadata.version("pythonfmu")


def build_key(text: str, partials: bool = False, affine: bool = False) -> str:
    """SHA-256 over what the FMUs of a scenario are built from: the scenario text, whether
    they declare partial derivatives and the affine interface, the sources of both model
    packages and of the runtime, this builder, the loader (source, compiler, recorded
    Python) and the pythonfmu version (the build info of either FMU depends on both model
    packages)."""
    h = hashlib.sha256()
    for part in (_pythonfmu_version(), text, f"partials={bool(partials)}",
                 f"affine={bool(affine)}", loader_key()):
        h.update(part.encode())
        h.update(b"\0")
    files = [(f"{pkg}/{name}", f) for _, pkg, _ in KINDS.values() for name, f in sources(pkg)]
    builder = [(f"_builder/{f.name}", f) for f in sorted(HERE.glob("*.py"))]
    for name, f in files + builder:
        h.update(name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


# ---------------------------------------------------------------------------- build info
def stop_time(sections: dict[str, dict[str, Any]], x0: Any) -> float:
    """DefaultExperiment stopTime (s) of a train whose contacts are at ``x0`` at t = 0: the
    run length of :func:`orchestrator.scenario.layout.run_duration` until the last contact
    has passed the end of the bridge, a multiple of dt."""
    import numpy as np

    dt = float(sections["simulation"]["dt"])
    duration = run_duration(sections, float(np.min(x0)), bridge_end(sections))
    return step_count(duration, dt) * dt


def build_infos(text: str, label: str = "", partials: bool = False, affine: bool = False
                ) -> dict[str, dict[str, Any]]:
    """What each FMU of a scenario is built for (the ``build.json`` contents, without key).

    ``label`` names the scenario (only its file name is recorded: no build paths);
    ``partials`` declares the partial-derivative outputs (for ttbi's own master); ``affine``
    the affine coupling interface (both FMUs; see :func:`affine_info`). The input
    start values are the coupled static equilibrium of train and track–bridge at t = 0 (the
    monolithic solver's start), so a master that starts from them starts without a jolt.
    Raises :class:`~orchestrator.errors.ScenarioError` for an invalid scenario and
    :class:`FmuBuildError` when it gives no FMU at all.
    """
    import numpy as np

    sections = loads(text)
    tr, track = sections["train"], sections["track"]
    name = Path(label).name if label and not label.startswith("<") else "<scenario text>"
    common = {"scenario": text, "source": name, "dt": float(sections["simulation"]["dt"]),
              "version": _package_version(), "partials": bool(partials)}
    infos: dict[str, dict[str, Any]] = {}
    rail0 = None
    if tr["model"] in VEHICLE_TRAINS:
        from fmu_vehicle import make_vehicle

        vehicle = make_vehicle(sections)
        x0 = np.asarray(vehicle.contact_x(0.0), float)
        Fz0, Fy0 = vehicle.wheel_forces()
        if track["type"] in TRACK_TYPES and sections["irregularity"]["spectrum"] != "file":
            from ..solvers.monolithic import MonolithicSolver

            solver = MonolithicSolver.from_params(sections)
            try:
                solver.initialize()
                F = solver.forces()
                Fz0, Fy0 = F[..., 0], F[..., 1]
                rail0 = solver.track.rail_outputs()
            except RunError as exc:        # e.g. wheelsets off the track at t = 0
                warnings.warn(f"{name}: no coupled static equilibrium at t = 0 ({exc}); the "
                              "input start values are the train's own static state on an "
                              "undisplaced rail", RuntimeWarning, stacklevel=2)
        n_cars = int(tr["n_cars"]) if tr["model"] == "multibody" else 1
        train = (f"{n_cars} multibody car{'s' if n_cars > 1 else ''}"
                 if tr["model"] == "multibody" else f"one {tr['model'].replace('_', ' ')}")
        infos["Vehicle"] = {
            **common, "kind": "vehicle", "n_wheelsets": int(vehicle.n_wheelsets),
            "train": train, "monitors": [list(c) for c in vehicle.channels()],
            "input_start": {} if rail0 is None else {k: v.tolist() for k, v in rail0.items()},
            "description": f"ttbi-cosim vehicle: {train} ({vehicle.n_wheelsets} wheelsets) "
                           f"at {sections['simulation']['speed']:g} m/s; built for {name}",
        }
    else:
        offsets, axle_loads = axle_arrays(tr)
        x0 = tr["start_position"] - offsets
        Fz0 = np.repeat(0.5 * axle_loads[:, None], 2, axis=1)
        Fy0 = np.zeros_like(Fz0)
        train = f"{offsets.size} moving axle{'s' if offsets.size > 1 else ''}"
    if track["type"] in TRACK_TYPES:
        from fmu_track_bridge.stepping import TrackBridgeStepper

        nw = contact_count(sections)
        stepper = TrackBridgeStepper.from_params(sections, nw)
        infos["TrackBridge"] = {
            **common, "kind": "track_bridge", "n_wheelsets": nw, "train": train,
            "monitors": [list(c) for c in stepper.channels()],
            "input_start": {"x": x0.tolist(), "Fz": np.asarray(Fz0).tolist(),
                            "Fy": np.asarray(Fy0).tolist()},
            "description": f"ttbi-cosim track-bridge ({track['type']} track, "
                           f"{stepper.n} DOFs) under the contact forces of {train} "
                           f"({nw} wheelsets); built for {name}",
        }
    if not infos:
        raise FmuBuildError(f"{label}: train.model = {tr['model']!r} on track.type = "
                            f"{track['type']!r} gives no FMU (Vehicle needs a vehicle train, "
                            "TrackBridge needs track.type 'slab' or 'none')")
    stop = stop_time(sections, x0)
    for info in infos.values():
        info["stop_time"] = stop
    if affine and len(infos) == 2:
        layout, start = affine_info(stepper, tr["model"], x0, np.stack([Fz0, Fy0], -1))
        for info in infos.values():
            info["affine"] = layout
        infos["Vehicle"]["input_start"]["affine_model"] = start
        infos["TrackBridge"]["input_start"]["affine_force"] = [0.0]
    return infos


def affine_info(stepper: Any, train_model: str, x0: Any, F0: Any
                ) -> tuple[dict[str, Any], list[float]]:
    """The affine interface of a build: the rail keys the vehicle's forces depend on
    (multibody: z, y, vy; vertical units: z, vz) and the wheelset pairs whose entries are
    exchanged (fmu_runtime.affine.kept_pairs on the S and D of the first dynamic step,
    relative per rail key to the largest diagonal entry), and the vehicle's start value of
    the model (the track's first model, with its sensitivity)."""
    import numpy as np

    from fmu_track_bridge.affine import AffineTrack

    from ..fmu_runtime.affine import AffineLayout, kept_pairs

    keys = ("z", "y", "vy") if train_model == "multibody" else ("z", "vz")
    nw = stepper.n_wheelsets
    x0 = np.asarray(x0, float)
    F0 = np.asarray(F0, float)
    at = AffineTrack(stepper)
    at.start(x0, F0, sensitivity=True)
    m0 = at.model
    assert m0 is not None
    m1 = at.step(F0, stepper.dt, x0 + stepper.speed * stepper.dt)    # fresh forces
    mag = np.zeros((nw, nw))
    for A in (m1.S, m1.D):
        B = np.abs(A).reshape(5, nw, 2, nw, 2, 2)
        for k in keys:
            blk = B[("z", "vz", "y", "vy", "phi").index(k)].max(axis=(1, 3, 4))   # (nw, nw)
            diag = float(np.diag(blk).max())
            if diag > 0.0:
                mag = np.maximum(mag, blk / diag)
    pairs = kept_pairs(x0, mag)
    layout = AffineLayout(nw, keys, pairs)
    start = layout.pack(m0.t, m0.r0, m0.S, m0.D, m0.F_assumed)
    return {"keys": list(keys), "pairs": pairs.tolist()}, start.tolist()


def _package_version() -> str:
    try:
        return importlib.metadata.version("ttbi-cosim")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - source tree only
        return "0"


# ---------------------------------------------------------------------------- building
def finish_archive(fmu: Path, info: dict[str, Any], loader: Path | None) -> None:
    """Rewrite an archive made by pythonfmu: exact modelDescription.xml (fixed guid, a
    communication step that must be a multiple of dt), the loader in front of pythonfmu's
    binary with the record of the building Python, requirements.txt, documentation; sorted
    entries with a fixed timestamp (reproducible bytes)."""
    with zipfile.ZipFile(fmu) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()
                   if not n.endswith("/") and "__pycache__" not in n}
    root = ET.fromstring(entries["modelDescription.xml"])
    root.set("guid", "{" + str(uuid.uuid5(uuid.NAMESPACE_URL,
                                          f"ttbi-cosim:{info['kind']}:{info['key']}")) + "}")
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    if cs is not None:         # H must be k·dt: not any step size
        cs.set("canHandleVariableCommunicationStepSize", "false")
    for sv in root.iter("ScalarVariable"):
        string = sv.find("String")
        if sv.get("name") == "scenario" and string is not None:
            string.set("start", info["scenario"])
    ET.indent(root)
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    python = None
    if loader is not None:
        ident = cs.get("modelIdentifier") if cs is not None else fmu.stem
        so = f"binaries/linux64/{ident}.so"
        entries[f"binaries/linux64/{ident}.pythonfmu.so"] = entries.pop(so)
        entries[so] = loader.read_bytes()
        entries[f"resources/{LOADER_INI}"] = ini_text().encode()
        python = python_config()
    entries["resources/requirements.txt"] = requirements_txt().encode()
    entries["documentation/index.html"] = index_html(root, info, python).encode()
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(entries):
            zi = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            zf.writestr(zi, entries[name])
    os.replace(tmp, fmu)


def build_fmu(ident: str, info: dict[str, Any], dest: Path, loader: Path | None) -> Path:
    """Build one FMU (``ident`` ∈ KINDS) from its build info (with ``key``) to ``dest``,
    with the compiled ``loader`` as its binary (None: pythonfmu's own)."""
    _pythonfmu_version()
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ttbi_fmu_") as tmp:
        staged = Path(tmp) / "stage"
        out = Path(tmp) / "out"
        staged.mkdir()
        entry, root, build_json = stage(staged, ident, info)
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(entry), "-d", str(out),
               str(root), str(build_json), "--handle-state", "--serialize-state"]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=staged)
        built = out / f"{ident}.fmu"
        if res.returncode != 0 or not built.is_file():
            tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-25:])
            raise FmuBuildError(f"building {ident}.fmu failed (pythonfmu build, exit code "
                                f"{res.returncode}):\n{tail}")
        finish_archive(built, info, loader)
        tmp_dest = dest.with_name(dest.name + f".{os.getpid()}.part")
        shutil.copyfile(built, tmp_dest)
        os.replace(tmp_dest, dest)
    return dest


def default_cache() -> Path:
    """Where ``ensure_fmus`` keeps builds: ``build/fmus/cache`` of the source tree, else
    ``$XDG_CACHE_HOME/ttbi-cosim/fmus`` (``~/.cache``); ``TTBI_FMU_CACHE`` overrides."""
    env = os.environ.get("TTBI_FMU_CACHE")
    if env:
        return Path(env)
    if (ROOT / "pyproject.toml").is_file():
        return ROOT / "build" / "fmus" / "cache"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ttbi-cosim" / "fmus"


def ensure_fmus(scenario: str | os.PathLike, out_dir: str | os.PathLike | None = None,
                *, partials: bool = False, affine: bool = False, force: bool = False,
                log: Any = None) -> dict[str, Path]:
    """The FMUs of a scenario (file path or TOML text), built or reused from the cache.

    Returns ``{"Vehicle": path, "TrackBridge": path}`` (only the FMUs the scenario has, see
    the module docstring). ``out_dir`` is the cache folder (default :func:`default_cache`);
    each build lives in ``out_dir/<key[:16]>/``. ``partials`` declares the
    partial-derivative outputs (ttbi's ``iterative:jacobian`` reads them; they make up most
    of the variables, so FMUs for other tools go without). ``force`` rebuilds. ``log`` (a
    callable taking a str) reports what is built or reused.
    """
    text, label = scenario_text(scenario)
    cache = Path(out_dir) if out_dir is not None else default_cache()
    key = build_key(text, partials, affine)
    folder = cache / key[:16]
    cache.mkdir(parents=True, exist_ok=True)
    # processes asking for the same build at once (ttbi compare --jobs, sweep workers,
    # parallel tests) wait for the first one and reuse its FMUs
    with FileLock(str(folder) + ".lock"):
        return _ensure_locked(text, label, key, folder, partials, affine, force, log)


def _ensure_locked(text: str, label: str, key: str, folder: Path, partials: bool,
                   affine: bool, force: bool, log: Any) -> dict[str, Path]:
    cache = folder.parent
    stamp = folder / "build.json"
    if not force and stamp.is_file():
        built = json.loads(stamp.read_text(encoding="utf-8"))
        paths = {ident: folder / f"{ident}.fmu" for ident in built.get("fmus", [])}
        if built.get("key") == key and paths and all(p.is_file() for p in paths.values()):
            if log:
                log(f"reused {', '.join(str(p) for p in paths.values())}")
            return paths
    infos = build_infos(text, label, partials, affine)
    loader = build_loader(cache / "loader")
    out: dict[str, Path] = {}
    for ident, info in infos.items():
        info["key"] = key
        out[ident] = build_fmu(ident, info, folder / f"{ident}.fmu", loader)
        if log:
            log(f"built {out[ident]}")
    tmp = stamp.with_name(f"build.json.{os.getpid()}.part")
    tmp.write_text(json.dumps({"key": key, "source": label, "fmus": list(out)}, indent=1),
                   encoding="utf-8")
    os.replace(tmp, stamp)
    return out


def build(scenario: str | os.PathLike, out: str | os.PathLike, *,
          ssp_scenario: str | os.PathLike | None = None, cache: str | os.PathLike | None = None,
          partials: bool = False, affine: bool = True, force: bool = False,
          log: Any = print) -> dict[str, Path]:
    """``ttbi build-fmus``: the FMUs of ``scenario`` as ``out/<Name>.fmu`` (with the
    partial-derivative outputs if ``partials``) and, unless ``ssp_scenario`` is None,
    ``out/TrainTrackBridge.ssp`` for that scenario (its own pair of FMUs inside, without
    partial derivatives: a lean variable set for other tools). Returns the written paths by
    name (``Vehicle``, ``TrackBridge``, ``ssp``, ``ecos_csv``: a ``--csvConfig`` for the
    ``ecos`` program logging the Real outputs)."""
    from .ssp import write_ecos_csv_config, write_ssp

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for ident, path in ensure_fmus(scenario, cache, partials=partials, affine=affine,
                                   force=force,
                                   log=log).items():
        dest = out / f"{ident}.fmu"
        shutil.copyfile(path, dest)
        written[ident] = dest
        if log:
            log(f"{ident}: {dest}")
    if ssp_scenario is not None:
        pair = ensure_fmus(ssp_scenario, cache, affine=True, force=force, log=log)
        if set(pair) != {"Vehicle", "TrackBridge"}:
            raise FmuBuildError(f"{ssp_scenario}: an SSP of the coupled system needs both "
                                f"FMUs; this scenario gives only {', '.join(pair)}")
        written["ssp"] = write_ssp(out / "TrainTrackBridge.ssp", pair["Vehicle"],
                                   pair["TrackBridge"])
        written["ecos_csv"] = write_ecos_csv_config(out / "TrainTrackBridge.ecos-csv.xml",
                                                    pair["Vehicle"], pair["TrackBridge"])
        if log:
            log(f"SSP ({Path(ssp_scenario).name}): {written['ssp']} (CSV configuration for "
                f"the ecos program: {written['ecos_csv']})")
    return written


def read_fmu_build_info(fmu: str | os.PathLike) -> dict[str, Any] | None:
    """``resources/build.json`` of one of the project's FMUs (what it was built for), or
    None for another FMU or an unreadable file."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(f"resources/{BUILD_INFO}"))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError):
        return None
