"""Compiled kernels inside the FMUs: one numba compilation per machine, not per run.

The model packages' numba kernels (``fmu_track_bridge.kernels``,
``fmu_vehicle.contact_kernel``) are compiled on first use and cached by numba next to
their source file. Inside an FMU that file lives wherever the host unzipped the FMU — a new
temporary folder on every run for most hosts — so the cache would never be found again and
every run would pay the compilation (seconds). :func:`preload_kernels`, called by a slave
module before it imports its model, loads each kernel module from a copy at a stable
per-user path keyed by the source's hash (``$TTBI_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/ttbi-cosim/kernels``, else ``~/.cache/ttbi-cosim/kernels``). The copy is
loaded under a module name made of the kernel's name and that hash (numba's cache refers to
the module by its name), and registered under the bundle's own module name too, before the
model package is imported: every FMU whose kernel source is the same — every run of a build,
and every build of any scenario with this version of the code — reuses numba's cache next
to that copy, so the kernels are compiled once per machine and version. The FMU's entry
module calls it (:data:`orchestrator.fmu_build.bundle.ENTRY`); in the source tree (not a
bundle) it does nothing.
When the cache folder cannot be written, the modules load from the bundle as usual.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path


def kernel_cache() -> Path:
    """The folder of the kernels' stable copies."""
    env = os.environ.get("TTBI_KERNEL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ttbi-cosim" / "kernels"


def preload_kernels(package: str, modules: Sequence[str]) -> list[str]:
    """Load ``package.<name>`` for each name from its stable copy when ``package`` is part
    of an FMU bundle (its root package name starts with ``ttbi_``), without importing
    ``package`` itself; returns the names loaded that way. The kernel modules import no
    module of the project."""
    if not package.startswith("ttbi_"):
        return []
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return []
    here = Path(next(iter(spec.submodule_search_locations)))
    done = []
    for name in modules:
        full = f"{package}.{name}"
        src = here / f"{name}.py"
        if full in sys.modules or not src.is_file():
            continue
        text = src.read_bytes()
        digest = hashlib.sha256(text).hexdigest()[:20]
        shared = f"ttbi_kernels_{name}_{digest}"      # the same for every build of this code
        target = kernel_cache() / shared / f"{name}.py"
        try:
            if not target.is_file() or target.read_bytes() != text:
                target.parent.mkdir(parents=True, exist_ok=True)
                tmp = target.with_name(f"{name}.{os.getpid()}.tmp")
                tmp.write_bytes(text)
                os.replace(tmp, target)
        except OSError:
            continue                     # not writable: numba caches in the bundle, if at all
        module = sys.modules.get(shared)          # another FMU of this process loaded it
        if module is None:
            mspec = importlib.util.spec_from_file_location(shared, target)
            if mspec is None or mspec.loader is None:
                continue
            module = importlib.util.module_from_spec(mspec)
            sys.modules[shared] = module
            try:
                mspec.loader.exec_module(module)
            except BaseException:
                del sys.modules[shared]
                raise
        sys.modules[full] = module          # `from . import name` in the package finds it
        done.append(name)
    return done
