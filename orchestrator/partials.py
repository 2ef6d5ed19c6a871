"""The naming convention for partial derivatives exposed as FMU outputs.

FMI 2.0 co-simulation has no standard way to hand out the partial derivatives of an FMU's
outputs with respect to its inputs at a communication point (``fmi2GetDirectionalDerivative``
is optional, and pythonfmu 0.7.0 does not implement it). An FMU of this project (or any FMU
that follows the convention) declares them as Real outputs named

    'd(<output>)/d(<input>)'

a Q-name of the FMI 2.0 structured naming convention (quotes included): the derivative of its
output ``<output>`` after the last ``doStep`` with respect to its input ``<input>`` of that
step (inputs are end-of-step values, DESIGN.md §3). Undeclared pairs are zero. The master's
``iterative:jacobian`` scheme reads them. This module is bundled into the FMUs (see
:mod:`orchestrator.fmus`), so the FMUs and the master share one definition.
"""

from __future__ import annotations

import re

_PARTIAL = re.compile(r"^'d\((?P<out>[^']+)\)/d\((?P<inp>[^']+)\)'$")


def partial_name(output: str, input_: str) -> str:
    """The output name that carries d(output)/d(input)."""
    return f"'d({output})/d({input_})'"


def parse_partial(name: str) -> tuple[str, str] | None:
    """(output, input) of a partial-derivative output name, else None."""
    m = _PARTIAL.match(name)
    return (m["out"], m["inp"]) if m else None
