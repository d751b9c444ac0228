#!/usr/bin/env bash
# Lint, types and docs, as CI runs them before the tests (needs `pip install -e ".[lint,docs]"`).
# Each step prints how long it took; the first that fails stops the script.
set -euo pipefail
cd "$(dirname "$0")/.."
step() { local name=$1; shift; local start=$SECONDS; echo "== $name"; "$@"; echo "== $name: $((SECONDS - start)) s"; }
step lint ruff check sb3_pg tests scripts zoo_hyperparams docs/conf.py
step types mypy
# Warnings are errors: a broken relative link inside docs/ or a bad docstring fails the build
# -E -a: every page and docstring read afresh, as on a clean clone (a cached build hides warnings)
step docs sphinx-build -E -a -W --keep-going -q -b html docs docs/_build/html
