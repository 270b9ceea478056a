#!/usr/bin/env bash
# All three reliability harnesses of issue 7 in their long versions: crash/kill (200 kills + signals + disk faults),
# the device-path fault matrix repeated with other seeds, and the long fuzz run.
set -euo pipefail
cd "$(dirname "$0")"
./long_crash.sh "${KILLS:-200}"
./long_faults.sh "${REPEAT:-5}"
./long_fuzz.sh "${EXAMPLES:-5000}"
