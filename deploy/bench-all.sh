#!/usr/bin/env bash
# Every run-time-against-error and stability study of BENCHMARKS.md in one command,
# each writing its Markdown table, CSV and PNG into OUT:
#   deploy/bench-all.sh [OUT] [--quick]
# plate convergence (5x5 .. 80x80), fluid 2D dam break (3 resolutions x 3
# time-step policies, against Martin & Moyce), fluid 3D rigid dam break at
# 0.05 / 0.04 / 0.03 m (Richardson; about 40 min on 2 cores, left out with
# --quick), coupling schemes, stability stress tests, savings (skip), the
# hydroelastic study on the paper's 3D case (3 paired members, 5 thicknesses,
# Courant 0.1 to 0.75 s; about 15 min, left out with --quick), the fluid's
# cost and memory per particle from 10 k to 1.4 M particles (about 2 min).
# About 1 h 17 min in all on this project's 2-core machine (22 min with --quick).
set -euo pipefail
out=${1:-bench}
quick=${2:-}
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
cargo build --release -p coupler -p fluid-node -p structure-node -p fsi-tools --bins
bin=target/release
mkdir -p "$out"
log() { echo "bench-all: $* ($(date -u +%H:%M:%S) UTC)"; }
log "plate convergence"
"$bin/plate-convergence" --out "$out/plate" --element both
log "fluid: 2D dam break against Martin & Moyce"
"$bin/fluid-sweep" dam-break-2d --out "$out/fluid"
if [ "$quick" != "--quick" ]; then
  log "fluid: 3D rigid dam break, Richardson on the first peak"
  "$bin/fluid-sweep" dam-break-3d --out "$out/fluid"
fi
log "fluid: cost and memory per particle, 10 k to 1.4 M particles"
"$bin/fluid-scaling" --out "$out/scaling"
log "coupling schemes"
"$bin/coupler" bench coupling --out "$out/coupling"
log "stability stress tests"
"$bin/coupler" bench stability --out "$out/stability"
log "what skipping saves"
"$bin/coupler" bench skip --repeat 3 --out "$out/skip"
if [ "$quick" != "--quick" ]; then
  log "hydroelastic: load reduction against the wall's thickness"
  "$bin/coupler" bench hydroelastic --scene deploy/scenes/dam-break-3d-elastic.toml \
    --out "$out/hydroelastic" --members 3 --set fluid.courant=0.1 --set fluid.dt=1e-3 \
    --set run.end_time=0.75 --set run.vtk=false --set run.output_interval=0.01
fi
log "done; tables in $out/*/*.md"
