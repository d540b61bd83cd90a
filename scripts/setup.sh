#!/usr/bin/env bash
# Idempotent set-up for deto-newton on Debian (run as root or with sudo available).
# Installs, only when missing: SuiteSparse headers and OpenBLAS (apt-get), a virtual
# environment in .venv, and this package in editable mode with its test and sweep extras.
# Usage: scripts/setup.sh            (set-up only)
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DETO_VENV:-$repo/.venv}"

need_pkgs=()
for pkg in libsuitesparse-dev libopenblas0-pthread; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need_pkgs+=("$pkg")
done
if [ "${#need_pkgs[@]}" -gt 0 ]; then
    sudo_cmd=""
    [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
    echo "setup: installing system packages: ${need_pkgs[*]}"
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${need_pkgs[@]}" >/dev/null
fi

if [ ! -x "$venv/bin/python" ]; then
    echo "setup: creating virtual environment $venv"
    python3 -m venv "$venv"
fi

stamp="$venv/.deto-installed"
if [ ! -f "$stamp" ] || [ "$repo/pyproject.toml" -nt "$stamp" ]; then
    echo "setup: installing deto-newton (editable, with test and sweep extras)"
    log="$venv/pip-install.log"
    if ! { "$venv/bin/python" -m pip install --upgrade pip &&
           "$venv/bin/python" -m pip install -e "$repo[test,sweep]"; } >"$log" 2>&1; then
        tail -n 40 "$log" >&2
        echo "setup: pip install failed; full log in $log" >&2
        exit 1
    fi
    touch "$stamp"
fi
