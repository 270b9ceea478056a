#!/usr/bin/env bash
# The long fuzz run of the protocol loader and the ratings import (issue 7): random (not derandomized) hypothesis
# examples, 5000 per test by default. Usage: scripts/long_fuzz.sh [EXAMPLES]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
[ -x "$PY" ] || PY=python3
PHRI_FUZZ_EXAMPLES="${1:-5000}" PHRI_FUZZ_RANDOM=1 "$PY" -m pytest -q -p no:cacheprovider tests/unit/test_fuzz_inputs.py
