#!/usr/bin/env bash
# The whole test suite: sets itself up first (idempotent), runs the lint and type checks
# (ruff over the repo, mypy strict on core/devices/bag/sim; settings in pyproject.toml),
# then pytest. Extra arguments go to pytest, e.g. scripts/test.sh test/core -x
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$repo/scripts/setup.sh" --quiet
# shellcheck source=/dev/null
source "$repo/.install/env.sh"
cd "$repo"
export MPLBACKEND=Agg
# Both checks run (so one run shows every problem); either failing fails the suite before pytest.
checks_ok=1
"$repo/.venv/bin/ruff" check . || checks_ok=0
"$repo/.venv/bin/mypy" || checks_ok=0
if [ "$checks_ok" != 1 ]; then
  echo 'test.sh: ruff check / mypy failed (output above); pytest not run' >&2
  exit 1
fi
# pytest exits 5 when it collected no test: that is a failure here too.
exec python -m pytest "$@"
