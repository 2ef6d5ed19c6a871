"""`ttbi study boundary-length` (paper §3.3) on a small slab-track bridge.

References: a boundary longer than the model leaves nothing to truncate, so its maxima equal
the untruncated run's exactly (normalized 1); a short boundary changes them (the paper's
Figs. 12–13 finding), and the study writes its table and figure.
"""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.cli import main

SCENARIO = """
[simulation]
dt = 5.0e-4
speed = 50.0
[train]
model = "sprung_mass"
mass = 20000.0
stiffness = 1.0e6
wheel_mass = 1500.0
start_position = 2.0
[track]
type = "slab"
slab_element = "double_beam"
slab_length = 5.0
slab_element_length = 0.5
pad_spacing = 0.625
approach_length = 10.0
exit_length = 12.0
[bridge]
n_spans = 3
span_length = 10.0
elements_per_span = 10
E = 3.5e10
I_vertical = 1.0
mass_per_length = 1.2e4
damping_ratio = 0.01
supports = "pinned"
[output]
plots = false
"""


def test_boundary_length_study(tmp_path: Path, capsys) -> None:
    path = tmp_path / "small.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    out = tmp_path / "study"
    rc = main(["study", "boundary-length", str(path), "--lb", "3", "1000", "--spans", "10",
               "--out", str(out)])
    assert rc == 0
    table = json.loads((out / "boundary_length.json").read_text())
    rows = table["spans"]["10"]
    assert set(rows) == {"none", "3", "1000"}
    for q, v in rows["1000"]["normalized"].items():
        assert v == 1.0, q                          # nothing truncated: identical maxima
    short = rows["3"]["normalized"]
    assert any(abs(v - 1.0) > 1e-3 for v in short.values())   # 3 m is visibly too short
    assert rows["3"]["active_dofs"] < rows["none"]["dofs"]
    assert (out / "boundary_length.png").stat().st_size > 10_000
    assert "| 10 | 3 |" in (out / "boundary_length.md").read_text()
    assert "boundary_length.md" in capsys.readouterr().out


def test_bad_boundary_length_is_refused(tmp_path: Path, capsys) -> None:
    path = tmp_path / "small.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    rc = main(["study", "boundary-length", str(path), "--lb", "-5", "--out", str(tmp_path)])
    assert rc == 2
    assert "--lb" in capsys.readouterr().err
