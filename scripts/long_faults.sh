#!/usr/bin/env bash
# Long fault matrix (issue 7): every row REPEAT times with different seeds, then every row again ending the
# condition instead of resetting. Exit status 1 if any row failed. Usage: scripts/long_faults.sh [REPEAT] [ARGS...]
# (ARGS go to both runs, e.g. --rows lost-30 bus-off --json out.json).
set -euo pipefail
cd "$(dirname "$0")/.."
repeat="${1:-10}"
shift || true
exec .venv/bin/python -c '
import argparse, sys
from harness import faults
p = argparse.ArgumentParser()
faults.add_arguments(p)
rc = faults.run(p.parse_args(["--repeat", sys.argv[1], *sys.argv[2:]]))
rc |= faults.run(p.parse_args(["--end", "--seed", "1000", *sys.argv[2:]]))
sys.exit(rc)
' "$repeat" "$@"
