#!/usr/bin/env bash
# Python venv with the pinned Crocoddyl 3.2.0 + Pinocchio 3.9.0 (+ CasADi) at
# ${PEERS_VENV:-/tmp/ddpkit-peers}. The pins in requirements.txt are a combination that works:
# newer pin/urdfdom/tinyxml2 wheels break crocoddyl's ABI.
set -euo pipefail
V=${PEERS_VENV:-/tmp/ddpkit-peers}
here=$(cd "$(dirname "$0")" && pwd)
# An existing venv is used only with the pinned versions; one with others is an error (it is
# not this script's to delete).
if [ -x "$V/bin/python" ]; then
  if found=$("$V/bin/python" -c 'import crocoddyl, pinocchio; print(crocoddyl.__version__, pinocchio.__version__)' 2>/dev/null); then
    if [ "$found" = "3.2.0 3.9.0" ]; then exit 0; fi
    echo "error: $V has crocoddyl/pinocchio $found, not the pinned 3.2.0/3.9.0: remove it or set PEERS_VENV to another folder" >&2
    exit 1
  fi
fi
# The pinned wheels (numpy 2.3.5 among them) need CPython 3.11 or newer (cp311+ wheels), and
# the venv module (Debian/Ubuntu: the python3-venv package).
PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
  ver=$("$PY" -c 'import platform; print(platform.python_version())' 2>/dev/null || echo 'not a Python found on the PATH')
  echo "error: $PY is $ver: the pinned wheels need Python >= 3.11 (set PYTHON to one)" >&2
  exit 1
fi
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
  echo "error: $PY has no venv/ensurepip module (Debian/Ubuntu: apt install python3-venv)" >&2
  exit 1
fi
"$PY" -m venv "$V"
"$V/bin/pip" install -q --no-deps -r "$here/requirements.txt"
"$V/bin/python" -c 'import crocoddyl, pinocchio; print("peers ready:", crocoddyl.__version__, pinocchio.__version__)'
