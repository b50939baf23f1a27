#!/usr/bin/env bash
# The whole test suite, on a fresh machine: installs the Debian tools the tests use (when
# missing), creates the venv of third-party peers, then runs every test of the workspace.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

# Debian packages the tests need (ign sdf, socat, rtklib, ...), one per line.
if [ -f .ci/apt-packages.txt ]; then
  mapfile -t pkgs < <(grep -vE '^\s*(#|$)' .ci/apt-packages.txt)
  missing=()
  for p in "${pkgs[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "installing Debian packages: ${missing[*]}"
    sudo_cmd=""
    [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
fi

bash tests/python/setup.sh
# Every library, binary, integration and doc test; benchmarks are compiled (not run: they are
# run by hand, see README "Benchmarks").
cargo test --workspace --locked "$@"
cargo test --workspace --benches --no-run --locked
