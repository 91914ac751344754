#!/usr/bin/env bash
# The main job: BSTC vs BSMC vs PID on the paper's scenarios, recorded and analysed.
# Lands with the analysis issue (#5); until then it says so and fails.
set -euo pipefail
echo "run_comparison.sh: not implemented yet (issue #5)" >&2
exit 1
