#!/usr/bin/env bash
# Start the three processes of a coupled run by hand on this machine, the way
# they would run on three machines: the coupler listens, the nodes connect.
#   deploy/run-local.sh SCENE [OUT] [extra coupler args...]
# Binaries: target/release (override with BIN=...). Logs: OUT/*.log.
set -euo pipefail
scene=${1:?usage: deploy/run-local.sh SCENE [OUT] [coupler args...]}
out=${2:-out}
shift $(( $# >= 2 ? 2 : 1 ))
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${BIN:-$here/target/release}
port=${PORT:-7447}
run=${RUN_ID:-local-$$}
ep=tcp/127.0.0.1:$port
mkdir -p "$out"
"$bin/coupler" run "$scene" --out "$out" --attach --listen "$ep" --run-id "$run" "$@" &
coupler=$!
"$bin/fluid-node" serve --run-id "$run" --connect "$ep" >"$out/fluid-node.log" 2>&1 &
fluid=$!
"$bin/structure-node" serve --run-id "$run" --connect "$ep" >"$out/structure-node.log" 2>&1 &
structure=$!
trap 'kill $fluid $structure 2>/dev/null || true' EXIT
wait $coupler
