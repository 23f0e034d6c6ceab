#!/usr/bin/env bash
# The whole test suite under AddressSanitizer + UndefinedBehaviorSanitizer (SUPERPOSE_SANITIZE=ON),
# in build-asan/ (RelWithDebInfo). Not part of scripts/test.sh: the sanitised fits take several
# times longer. Usage: scripts/sanitize.sh [ctest arguments, e.g. -R FitRig]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
build="${SUPERPOSE_ASAN_BUILD_DIR:-$root/build-asan}"
gen=()
command -v ninja >/dev/null && gen=(-G Ninja)
if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S "$root" -B "$build" "${gen[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSUPERPOSE_SANITIZE=address
fi
cmake --build "$build" -j "$(nproc)"
cd "$build"
# Leaks are reported too; any report fails the test that produced it.
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
ctest --output-on-failure -j "$(nproc)" --timeout 3600 "$@"
