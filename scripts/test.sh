#!/usr/bin/env bash
# The whole test suite: sets itself up first (idempotent), then runs pytest.
# Extra arguments go to pytest, e.g. scripts/test.sh test/core -x
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh" --quiet
# shellcheck source=/dev/null
source "$repo/.install/env.sh"
cd "$repo"
export MPLBACKEND=Agg
# pytest exits 5 when it collected no test: that is a failure here too.
exec python -m pytest "$@"
