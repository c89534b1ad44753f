#!/usr/bin/env bash
# Side-by-side per-iteration timing on panda-reach, one thread, one machine, one run:
# Crocoddyl 3.2 FDDP/DDP (analytical Pinocchio derivatives) against ddpkit's iLQR, DDP and exact
# DDP (derivatives by AD). Prints JSON lines; docs/benchmarks.md quotes their medians.
#   bash benches/compare_crocoddyl.sh [TRIALS]
set -euo pipefail
cd "$(dirname "$0")/.."
trials=${1:-200}
bash benches/crocoddyl/setup.sh
cargo build --release --quiet
export OMP_NUM_THREADS=1
"${PEERS_VENV:-/tmp/ddpkit-peers}/bin/python" benches/crocoddyl/croc_reach.py --solvers fddp,ddp --trials "$trials"
for s in ilqr ddp ddp-exact; do
  # Exit code 1 (a full solve that did not converge) still prints the timings.
  { ./target/release/ddpkit bench panda-reach --solver "$s" --threads 1 --trials "$trials" --solve-trials 3 --json || [ $? -eq 1 ]; } | tr -d '\n '; echo
done
# Control-limited problem of the torque-limit issue: Crocoddyl's BoxFDDP optimum.
"${PEERS_VENV:-/tmp/ddpkit-peers}/bin/python" benches/crocoddyl/croc_reach.py --solvers boxfddp --ulim 25,25,25,25,6,6,6 --trials 20
