#!/usr/bin/env bash
# Long fault matrix (issue 7): every row, REPEAT times with different seeds, then every in-process row ending the
# condition instead of resetting. Exit status 1 if any row failed. Usage: scripts/long_faults.sh [REPEAT] [--json F]
set -euo pipefail
cd "$(dirname "$0")/.."
repeat="${1:-10}"
shift || true
py=.venv/bin/python
"$py" - "$repeat" "$@" <<'PY'
import argparse, sys
from experiment.bench import faults
p = argparse.ArgumentParser()
faults.add_arguments(p)
rc = faults.run(p.parse_args(["--repeat", sys.argv[1], *sys.argv[2:]]))
rc |= faults.run(p.parse_args(["--end", "--seed", "1000"]))
sys.exit(rc)
PY
