#!/usr/bin/env bash
# Create (or refresh) the Python venv at <repo>/.venv with the MAVLink peers that the test
# suite uses: pymavlink (golden vectors, tlog cross-checks), MAVSDK v4, the native binding
# (tests/suite/mavsdk_interop.rs flies the SITL with it), and MAVProxy (tests/suite/replay.rs reads a
# tlog it writes). Idempotent and quiet:
# a second run with everything present does nothing but check the imports.
#   Usage: scripts/setup-venv.sh            (from anywhere)
#   Env:   PYTHON=python3.x to pick the interpreter that creates the venv.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo/.venv"
py="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
vpy="$venv/bin/python"

need=()
"$vpy" -c 'import pymavlink' 2>/dev/null || need+=("pymavlink")
# `mavsdk.asyncio` exists only since v4; an older gRPC-based mavsdk (<4) gets upgraded.
"$vpy" -c 'from mavsdk.asyncio import Mavsdk' 2>/dev/null || need+=("mavsdk>=4,<5")
"$vpy" -c 'import serial' 2>/dev/null || need+=("pyserial")
if [ "${#need[@]}" -gt 0 ]; then
    "$vpy" -m pip install --quiet --disable-pip-version-check "${need[@]}"
fi
# MAVProxy without its dependencies: headless logging needs only pymavlink and pyserial,
# while its declared ones (opencv, vtk, matplotlib, wxPython-era GUI modules) are hundreds
# of MB that the tests never load.
if ! "$vpy" -c 'import MAVProxy' 2>/dev/null; then
    "$vpy" -m pip install --quiet --disable-pip-version-check --no-deps "MAVProxy>=1.8,<2"
fi
# Fail loudly if the install did not give working modules.
MAVLINK20=1 "$vpy" -c 'from pymavlink import mavutil; from pymavlink.dialects.v20 import ardupilotmega'
"$vpy" -c 'from mavsdk.asyncio import Mavsdk'
MAVLINK20=1 "$vpy" -c 'import MAVProxy.mavproxy' >/dev/null
