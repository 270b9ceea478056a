#!/usr/bin/env bash
# The long crash-and-kill harness (issue 7): 200 seeded SIGKILLs of headless `phri run` sessions, each checked,
# every session resumed to the end; then the signal and disk-fault tests. Figures go to $OUT/crash.json.
# Usage: scripts/long_crash.sh [KILLS] [SEED]    (about 15 min for 200 kills on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
KILLS="${1:-200}"
SEED="${2:-1}"
OUT="${OUT:-$(mktemp -d /tmp/phri-long-crash.XXXXXX)}"
PY=.venv/bin/python
[ -x "$PY" ] || PY=python3
echo "work folder: $OUT/work (kept), report: $OUT/crash.json"
"$PY" -c '
import argparse, sys
from harness import crash
p = argparse.ArgumentParser(prog="phri bench crash")
crash.add_arguments(p)
sys.exit(crash.run(p.parse_args(sys.argv[1:])))
' --kills "$KILLS" --seed "$SEED" --workdir "$OUT/work" --report "$OUT/crash.json"
"$PY" -m pytest -q -rxs tests/harness/test_crash_signals.py tests/harness/test_disk_faults.py
