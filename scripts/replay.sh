#!/usr/bin/env bash
# Offline re-estimation of a run from its bag: same calibration.yaml, report and plots, no DDS.
#   scripts/replay.sh BAG --out DIR [--noise-model static|appendix_c] [--legs 0,1] [--sensor-spec FILE]
#                     [--plan FILE] [--truth FILE] [--pair-timeout-s S] [--as-live] [--no-report]
# --help lists every option; docs/replay.md says what "the same result" means.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh" --quiet
# shellcheck source=/dev/null
source "$repo/.install/env.sh"
export MPLBACKEND=Agg
exec python -m calib_rig.replay "$@"
