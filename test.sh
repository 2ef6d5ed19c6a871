#!/usr/bin/env bash
# The whole test suite: set up .venv if needed (and chromium for the report test), lint,
# type-check, then pytest on every core (pytest-xdist; extra args go to pytest, e.g.
# -n 0 for one process).
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup-venv test
scripts/setup-browser
.venv/bin/ruff check .
.venv/bin/mypy
exec .venv/bin/python -m pytest -q -n auto --dist loadgroup "$@"
