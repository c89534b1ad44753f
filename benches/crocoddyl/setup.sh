#!/usr/bin/env bash
# Python venv with the pinned Crocoddyl 3.2.0 + Pinocchio 3.9.0 (+ CasADi) at
# ${PEERS_VENV:-/tmp/ddpkit-peers}. The pins in requirements.txt are a combination that works:
# newer pin/urdfdom/tinyxml2 wheels break crocoddyl's ABI.
set -euo pipefail
V=${PEERS_VENV:-/tmp/ddpkit-peers}
here=$(cd "$(dirname "$0")" && pwd)
if [ -x "$V/bin/python" ] && "$V/bin/python" -c 'import crocoddyl, pinocchio' 2>/dev/null; then exit 0; fi
python3 -m venv "$V"
"$V/bin/pip" install -q --no-deps -r "$here/requirements.txt"
"$V/bin/python" -c 'import crocoddyl, pinocchio; print("peers ready:", crocoddyl.__version__, pinocchio.__version__)'
