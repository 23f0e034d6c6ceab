#!/usr/bin/env bash
# README command 1: install, build, and fit the bundled ict-demo session into rig-demo/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
"$root/scripts/build.sh"
out="${1:-$root/rig-demo}"
"$root/build/apps/superpose" fit "$root/datasets/ict-demo/session.json" -o "$out"
echo "demo: the rig and its report are in $out (open $out/report/report.html)"
