"""The generic co-simulation master over FMI 2.0 co-simulation FMUs (imports only the FMI
layer, :mod:`orchestrator.fmi`).

Roles as in libcosim: :mod:`plan` (set-up and checks), :mod:`loop` (the time loop, recording
through observers), :mod:`schemes` (scheme strings and the registry of iteration methods),
:mod:`iterations` and :mod:`accelerators` (what happens between the sweeps of a step),
:mod:`convergence` (residual measures), :mod:`extrapolation`, :mod:`ssd` (SSP reading).
"""

from .accelerators import IQNILS, IQNIMVJ, AitkenRelaxation, ConstantRelaxation, qr_filter
from .convergence import GroupScales, group_of, group_scales
from .extrapolation import extrapolate
from .iterations import Accelerator, FiniteDifferenceNewton, InterfaceJacobianNewton, Iteration
from .loop import Diverged
from .master import Master
from .options import Option, SchemeError
from .plan import Connection, MasterError, NonConvergenceError, check_macro_step, split_name
from .result import MasterResult, StepInfo
from .schemes import ITERATIONS, SchemeSpec, resolve_order, scheme_grammar, scheme_help
from .ssd import SystemSpec, read_ssd

__all__ = ["IQNILS", "IQNIMVJ", "ITERATIONS", "Accelerator", "AitkenRelaxation", "Connection",
           "ConstantRelaxation", "Diverged", "FiniteDifferenceNewton", "GroupScales",
           "InterfaceJacobianNewton",
           "Iteration", "Master", "MasterError", "MasterResult", "NonConvergenceError",
           "Option", "SchemeError", "SchemeSpec", "StepInfo", "SystemSpec",
           "check_macro_step", "extrapolate", "group_of", "group_scales", "qr_filter",
           "read_ssd", "resolve_order", "scheme_grammar", "scheme_help", "split_name"]
