#!/usr/bin/env bash
# Installs the Debian packages in scripts/packages.txt (as root). Idempotent: when everything is
# already installed it only checks, in well under a second.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
mapfile -t pkgs < <(grep -v '^\s*#' "$here/packages.txt" | grep -v '^\s*$')
missing=()
for p in "${pkgs[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then missing+=("$p"); fi
done
if ((${#missing[@]})); then
  echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}"
  if [ "$(id -u)" -ne 0 ]; then echo "setup: run as root (apt-get needs it)" >&2; exit 1; fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all ${#pkgs[@]} Debian packages present"
fi

# `npm ci` in a folder with a package-lock.json, only when node_modules is missing or older than
# the lock file. npm ships with NodeSource's nodejs but is a separate Debian package.
npm_ci() {
  local dir="$1" name="$2"
  if ! command -v npm >/dev/null 2>&1; then
    echo "setup: installing npm"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends npm
  fi
  if [ ! -f "$dir/node_modules/.package-lock.json" ] || [ "$dir/package-lock.json" -nt "$dir/node_modules/.package-lock.json" ]; then
    echo "setup: npm ci in $name"
    (cd "$dir" && npm ci --no-audit --no-fund --loglevel=error)
  fi
}

# Node tools of the tests (tests/tools: the Khronos glTF validator).
tools="$here/../tests/tools"
if [ -f "$tools/package-lock.json" ]; then npm_ci "$tools" tests/tools; fi

# The rig viewer (apps/viewer: three.js page bundled with esbuild; playwright-core drives chromium
# in tests/apps/test_viewer.mjs). The page is rebuilt only when a source is newer than
# dist/viewer.js. CMake copies apps/viewer/dist next to the superpose binary at build time.
viewer="$here/../apps/viewer"
if [ -f "$viewer/package-lock.json" ]; then
  npm_ci "$viewer" apps/viewer
  if [ ! -f "$viewer/dist/viewer.js" ] || [ -n "$(find "$viewer/src" "$viewer/build.mjs" "$viewer/package-lock.json" -newer "$viewer/dist/viewer.js" 2>/dev/null | head -1)" ]; then
    echo "setup: building the viewer (apps/viewer/dist)"
    (cd "$viewer" && npm run --silent build)
  fi
fi
