#!/usr/bin/env bash
# Runs every shipped scene (the paper-scale ones shortened, see CASES) and
# compares the SHA-256 of each run's probes.csv, coupling.csv and
# sensors.csv with the hashes recorded in deploy/identical.sha256 (LIST=FILE
# for another list): a change that is meant to
# leave the results alone (a refactor, a speed-up that claims bit-identity)
# must leave every hash as it was.
#
#   deploy/check-identical.sh            compare with deploy/identical.sha256
#   deploy/check-identical.sh --record   write deploy/identical.sha256 anew
#
# Binaries: target/release (BIN=DIR to override; build them first with
# `cargo build --release --workspace --bins`). Runs go to a temporary
# directory (OUT=DIR to keep them). The hashes hold for one machine kind and
# build: floating-point results can differ with another CPU's instruction
# set, so record on the machine that compares. About 10 minutes on 2 cores.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${BIN:-$here/target/release}
list=${LIST:-$here/deploy/identical.sha256}
record=false
[[ ${1:-} == --record ]] && record=true
out=${OUT:-$(mktemp -d)}
mkdir -p "$out"
s=$here/deploy/scenes
adaptive=(--set fluid.courant=0.1 --set fluid.dt=1e-3)
# name | scene ("" = the embedded default) | extra coupler arguments
CASES=(
  "default||"
  "hydrostatic-2d|$s/hydrostatic-2d.toml|"
  "hydrostatic-3d|$s/hydrostatic-3d.toml|--set run.end_time=0.1"
  "hydrostatic-2d-elastic-wall|$s/hydrostatic-2d-elastic-wall.toml|--set run.end_time=0.3"
  "dam-break-2d|$s/dam-break-2d.toml|"
  "lobovsky-h300-2d|$s/lobovsky-h300-2d.toml|--set run.end_time=0.5"
  "lobovsky-h600-2d|$s/lobovsky-h600-2d.toml|--set run.end_time=0.45"
  "dam-break-3d-rigid|$s/dam-break-3d-rigid.toml|--set run.end_time=0.7 ${adaptive[*]}"
  "dam-break-3d-elastic|$s/dam-break-3d-elastic.toml|--set run.end_time=0.62 ${adaptive[*]}"
  "dam-break-3d-elastic-explicit|$s/dam-break-3d-elastic.toml|--set run.end_time=0.6 --set coupling.scheme=explicit ${adaptive[*]}"
  "beam-cantilever|$s/beam-cantilever.toml|"
  "plate-center-load|$s/plate-center-load.toml|"
  "elastic-plate-dam-break-2d|$s/elastic-plate-dam-break-2d.toml|--set fluid.spacing=0.004 --set run.end_time=0.25"
  "elastic-gate-2d|$s/elastic-gate-2d.toml|--set fluid.spacing=0.00125 --set run.end_time=0.05"
  "elastic-plate-in-flow-3d|$s/elastic-plate-in-flow-3d.toml|--set run.end_time=0.22"
  "hydrostatic-2d-two-bodies|$s/hydrostatic-2d-two-bodies.toml|--set run.end_time=0.2"
  "two-plates-dam-break-2d|$s/two-plates-dam-break-2d.toml|--set fluid.spacing=0.004 --set run.end_time=0.25"
  "dam-break-3d-cylinder|$s/dam-break-3d-cylinder.toml|--set run.end_time=0.3"
)
lines=()
for c in "${CASES[@]}"; do
  IFS='|' read -r name scene extra <<<"$c"
  dir=$out/$name
  # shellcheck disable=SC2086
  if ! "$bin/coupler" run $scene --out "$dir" --set run.vtk=false $extra >"$out/$name.log" 2>&1; then
    echo "check-identical: $name failed, see $out/$name.log" >&2
    exit 1
  fi
  for f in probes.csv coupling.csv sensors.csv; do
    [[ -f $dir/$f ]] || continue
    lines+=("$(sha256sum <"$dir/$f" | cut -d' ' -f1)  $name/$f")
  done
  echo "ran $name"
done
if $record; then
  printf '%s\n' "${lines[@]}" >"$list"
  echo "recorded ${#lines[@]} hashes in $list"
  exit 0
fi
if diff <(cat "$list") <(printf '%s\n' "${lines[@]}"); then
  echo "identical: all ${#lines[@]} files match $list"
else
  echo "check-identical: outputs differ from $list (runs in $out)" >&2
  exit 1
fi
