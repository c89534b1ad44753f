#!/usr/bin/env bash
# Paired rounds of Crocoddyl FDDP and ddpkit on panda-reach, for machines whose speed changes
# while a benchmark runs (a shared VM whose host load comes and goes).
#
#   bash benches/paired_crocoddyl.sh [ROUNDS] [TRIALS]     (defaults 25 and 100)
#
# Each round runs, back to back, Crocoddyl FDDP's one-iteration benchmark (croc_reach.py,
# OMP_NUM_THREADS=1), `ddpkit bench panda-reach --solver ilqr` and `--solver ddp-exact`, each
# with TRIALS trials, and prints one table row with the three medians and the round's ratios
# (ddp-exact / FDDP: one exact second-order iteration against one of Crocoddyl's Gauss-Newton
# ones, both from the initial guess).
# The summary line gives the median over rounds of each ratio: a round lasts a few seconds, so
# its three medians usually see the same machine state, and the median of the rounds' ratios
# discards the rounds in which the state changed between them. compare_crocoddyl.sh gives the
# full table of one long run; this script is the ratio on a noisy machine.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-25}
trials=${2:-100}
bash benches/crocoddyl/setup.sh >/dev/null
cargo build --release --quiet
export OMP_NUM_THREADS=1
py="${PEERS_VENV:-/tmp/ddpkit-peers}/bin/python"
out=$(mktemp)
trap 'rm -f "$out"' EXIT
echo "| round | UTC | Crocoddyl FDDP (ms) | ddpkit ilqr (ms) | ddp-exact (ms) | exact one-pass (ms) | ilqr / FDDP | ddp-exact / ilqr | one-pass / ilqr | ddp-exact / FDDP |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for r in $(seq 1 "$rounds"); do
  croc=$("$py" benches/crocoddyl/croc_reach.py --solvers fddp --trials "$trials" | tail -n 1)
  # Exit code 1 (a full solve that did not converge) still prints the timings.
  ilqr=$(./target/release/ddpkit bench panda-reach --solver ilqr --threads 1 --trials "$trials" --solve-trials 1 --json || [ $? -eq 1 ])
  exact=$(./target/release/ddpkit bench panda-reach --solver ddp-exact --threads 1 --trials "$trials" --solve-trials 1 --json || [ $? -eq 1 ])
  python3 - "$r" "$croc" "$ilqr" "$exact" "$out" <<'EOF'
import json, sys, time
r, croc, ilqr, exact, out = sys.argv[1], *map(json.loads, sys.argv[2:5]), sys.argv[5]
f, i, e = croc["iter_ms_median"], ilqr["iter_ms_median"], exact["iter_ms_median"]
# null when no iteration of the full solve ran a single backward pass: NaN, not a crash.
o = exact["one_pass_iter_ms_median"]
o = float("nan") if o is None else o
print(f"| {r} | {time.strftime('%H:%M:%S', time.gmtime())} | {f:.3f} | {i:.3f} | {e:.3f} | {o:.3f} "
      f"| {i / f:.3f} | {e / i:.2f} | {o / i:.2f} | {e / f:.2f} |")
with open(out, "a") as fh:
    fh.write(f"{i / f} {e / i} {o / i} {e / f}\n")
EOF
done
python3 - "$out" <<'EOF'
import statistics, sys
rows = [list(map(float, l.split())) for l in open(sys.argv[1])]
med = [statistics.median(c) for c in zip(*rows)]
print(f"\nmedian over {len(rows)} rounds: ilqr / FDDP {med[0]:.3f}, ddp-exact / ilqr {med[1]:.2f}, "
      f"one-pass / ilqr {med[2]:.2f}, ddp-exact / FDDP {med[3]:.2f}")
EOF
