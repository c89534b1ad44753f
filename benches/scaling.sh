#!/usr/bin/env bash
# Time per iteration against the horizon N on panda-reach (one thread): prints a Markdown table.
# The horizon's duration is kept at 1 s (dt = 1/N): with dt = 0.01 the gravity-torque initial
# guess, held for 8 s or more, lets the arm fall and the rollout diverge (N ≥ 800).
#   bash benches/scaling.sh [SOLVER] [TRIALS]
set -euo pipefail
cd "$(dirname "$0")/.."
solver=${1:-ilqr}
trials=${2:-20}
cargo build --release --quiet
echo "| N | dt | iteration median (ms) | per knot (µs) | derivatives (ms) | backward (ms) | forward (ms) |"
echo "|---|---|---|---|---|---|---|"
for n in 25 50 100 200 400 800 1600; do
  dt=$(python3 -c "print(1.0/$n)")
  # Exit code 1 (the full solve did not converge) still prints the timings.
  { ./target/release/ddpkit bench panda-reach --solver "$solver" --horizon "$n" --dt "$dt" --trials "$trials" --solve-trials 1 --json || [ $? -eq 1 ]; } |
    python3 -c "import json,sys; d=json.load(sys.stdin); n=d['N']; print(f\"| {n} | 1/{n} | {d['iter_ms_median']:.3f} | {1e3*d['iter_ms_median']/n:.1f} | {d['derivatives_ms_median']:.3f} | {d['backward_ms_median']:.3f} | {d['forward_ms_median']:.3f} |\")"
done
