#!/usr/bin/env bash
# Installs what teleop_drake needs on a fresh Debian/Ubuntu machine with Python 3.11:
#   system packages (libhidapi-hidraw0 for the SpaceMouse; chromium for the browser test when
#   called with --test), then a virtual environment in .venv with the package and its extras.
# Safe to run again: pip only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[[ "${1:-}" == "--test" ]] && want_test=1

packages=(libhidapi-hidraw0)
((want_test)) && packages+=(chromium)
missing=()
for p in "${packages[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo=""
  [[ $(id -u) -ne 0 ]] && sudo="sudo"
  echo "setup: installing system packages: ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

python=${PYTHON:-python3.11}
command -v "$python" >/dev/null || python=python3
if [[ ! -x .venv/bin/python ]]; then
  echo "setup: creating .venv with $($python --version)"
  "$python" -m venv .venv
fi
extras=""
((want_test)) && extras="[dev,ray]"  # the tests run the Ray runner on a local instance
# Reinstall only when pyproject.toml changed since the last successful install.
hash=$(sha1sum pyproject.toml | cut -c1-12)
stamp=".venv/.installed-${hash}${extras:+-dev}"
if [[ ! -e "$stamp" && ! -e ".venv/.installed-${hash}-dev" ]]; then
  echo "setup: installing teleop_drake${extras} into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".${extras}"
  rm -f .venv/.installed-*
  touch "$stamp"
fi
