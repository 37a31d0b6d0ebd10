#!/usr/bin/env bash
# The operator's entry point: one complete calibration run.
#   scripts/run_cell.sh [--plan FILE] [--truth FILE] [--seed N] [--namespace NS] [--out DIR] [--ports FILE] ...
# Simulated rig by default; --ports FILE names real serial ports instead. --help lists every option.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh" --quiet
# shellcheck source=/dev/null
source "$repo/.install/env.sh"
export MPLBACKEND=Agg
exec python -m calib_rig.cell "$@"
