#!/usr/bin/env bash
# Step time of one stage alone and with two runs side by side, under the OpenMP wait policy given
# (docs/benchmarks.md, "Two runs side by side"):
#   OMP_WAIT_POLICY=PASSIVE bash scripts/side_by_side_step.sh   # the package's default
#   OMP_WAIT_POLICY=        bash scripts/side_by_side_step.sh   # an empty value: libgomp's own default
# An empty OMP_WAIT_POLICY reaches python as set, so the package leaves it (libgomp warns and uses
# its default). Extra arguments go to scripts/steady_step.py (default: the demo bag's stage 3).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
ARGS=("$@")
[ ${#ARGS[@]} -gt 0 ] || ARGS=(bags/ddad6_sample config/ddad6.yaml extrinsics --warm 10 --steps 15)
echo "OMP_WAIT_POLICY=${OMP_WAIT_POLICY-<unset: the package sets PASSIVE>}"
echo "alone:"
$PY scripts/steady_step.py "${ARGS[@]}"
echo "two side by side:"
$PY scripts/steady_step.py "${ARGS[@]}" &
$PY scripts/steady_step.py "${ARGS[@]}"
wait
