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

# Node tools of the tests (tests/tools: the Khronos glTF validator). npm ships with NodeSource's
# nodejs but is a separate Debian package; `npm ci` only runs when node_modules is missing or older
# than the lock file.
tools="$here/../tests/tools"
if [ -f "$tools/package-lock.json" ]; then
  if ! command -v npm >/dev/null 2>&1; then
    echo "setup: installing npm"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends npm
  fi
  if [ ! -f "$tools/node_modules/.package-lock.json" ] || [ "$tools/package-lock.json" -nt "$tools/node_modules/.package-lock.json" ]; then
    echo "setup: npm ci in tests/tools"
    (cd "$tools" && npm ci --no-audit --no-fund --loglevel=error)
  fi
fi
