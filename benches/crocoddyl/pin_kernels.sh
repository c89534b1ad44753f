#!/usr/bin/env bash
# Pinocchio's closed-form dynamics kernels against ddpkit's dual-number kernels, one machine, one
# run (docs/benchmarks.md, "Closed-form derivatives"). Compiles pin_kernels.cpp twice against the
# pinned venv's Pinocchio 3.9 headers and libraries (setup.sh):
#   native: header-only, -O3 -march=native (every kernel compiled for this CPU);
#   wheel:  -O3 with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION, so RNEA, ABA, CRBA and the
#           first-order derivatives run the wheel's precompiled code, as in Crocoddyl; the
#           second-order partials are header-only in either build.
# Needs g++ and the Eigen 3 headers (Debian: libeigen3-dev), which the wheels do not ship.
#   bash benches/crocoddyl/pin_kernels.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
bash benches/crocoddyl/setup.sh
V=${PEERS_VENV:-/tmp/ddpkit-peers}
P=$(ls -d "$V"/lib/python3*/site-packages/cmeel.prefix)
EIGEN=${EIGEN_INCLUDE:-/usr/include/eigen3}
if [ ! -f "$EIGEN/Eigen/Core" ]; then
  echo "pin_kernels.sh: no Eigen 3 headers at $EIGEN (Debian: apt-get install libeigen3-dev, or set EIGEN_INCLUDE)" >&2
  exit 1
fi
out=target/pin_kernels
mkdir -p "$out"
common=(-std=c++17 -O3 -DNDEBUG -DPINOCCHIO_WITH_URDFDOM -I"$P/include" -I"$EIGEN"
  -L"$P/lib" -Wl,-rpath,"$P/lib")
libs=(-lpinocchio_parsers -lpinocchio_default -lurdfdom_model)
src=benches/crocoddyl/pin_kernels.cpp
[ "$out/native" -nt "$src" ] || g++ "${common[@]}" -march=native "$src" -o "$out/native" "${libs[@]}"
[ "$out/wheel" -nt "$src" ] || g++ "${common[@]}" -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION "$src" -o "$out/wheel" "${libs[@]}"
urdf=crates/ddpkit-rbd/models/panda_arm.urdf
for i in 1 2 3; do
  echo "{\"build\": \"native\", \"run\": $i, \"pinocchio\": $("$out/native" "$urdf")}"
  echo "{\"build\": \"wheel\", \"run\": $i, \"pinocchio\": $("$out/wheel" "$urdf")}"
done
cargo bench --quiet --bench dynamics -- --warm-up-time 1 --measurement-time 3 2>/dev/null \
  | grep -E '^(panda|knot)/|time:'
