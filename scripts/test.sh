#!/usr/bin/env bash
# The test command: set the workspace up, then run the whole pytest suite.
#
#   scripts/test.sh [PYTEST ARGS...]      e.g. scripts/test.sh -m "not slow" -x
#
# Exits non-zero on any failure, and also when no test ran (pytest exit code 5). Skipped
# tests are listed with their reasons (-rs), e.g. the multi-host tests without root.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# shellcheck source=env.sh
. "$root/scripts/env.sh"
cd "$root"

rc=0
python -m pytest --strict-markers -rs "$@" || rc=$?
if ((rc == 5)); then
    echo "test.sh: pytest ran no test (exit code 5): failing" >&2
    exit 1
fi
exit "$rc"
