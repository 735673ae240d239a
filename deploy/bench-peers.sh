#!/usr/bin/env bash
# Our fluid solver against a peer on our 3D rigid dam break, runs back to back.
#   deploy/bench-peers.sh [--end T] [--repeats N] [--out DIR] [--venv DIR]
#                         [--peer splash|pysph] [--scene TOML] [--no-polygons]
#                         [--steps C:DT,C:DT,...]
# Installs the peer from PyPI into a virtual environment (--venv, default
# .venv-peers), writes the peer's scene from our scene's TOML
# (deploy/peers/splash_scene.py), then runs, alternating, N times each
# (default 3): fluid-node with wall particles and with polygon walls
# (fluid.walls = "polygons"), each at every step policy of --steps (Courant
# number C, largest step DT s; default 0.1:1e-3,0.5:5e-3: the step of the
# paper-case runs, and Courant 0.5 under the peer's own largest step), then
# the peer. Prints and writes OUT/peers.md and
# OUT/peers.csv: medians of wall seconds per simulated second, steps,
# particles, µs per particle per step, the wall ratio to SPlisHSPlasH, and the time
# the surge front first reaches 2.9 m (ours: probes.csv `front`; SPlisHSPlasH:
# its VTK particle files, deploy/peers/splash_front.py).
# Uses target/release/fluid-node as built (cargo build --release -p fluid-node).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
end=2.0 repeats=3 out=out/peers venv=.venv-peers peer=splash polygons=1
scene=deploy/scenes/dam-break-3d-rigid.toml
at=2.9 fps=100 steps=0.1:1e-3,0.5:5e-3
die() { echo "bench-peers: $*" >&2; exit 1; }
while [ $# -gt 0 ]; do
  case $1 in
    --end) end=${2:?}; shift 2 ;;
    --repeats) repeats=${2:?}; shift 2 ;;
    --out) out=${2:?}; shift 2 ;;
    --venv) venv=${2:?}; shift 2 ;;
    --peer) peer=${2:?}; shift 2 ;;
    --scene) scene=${2:?}; shift 2 ;;
    --no-polygons) polygons=0; shift ;;
    --steps) steps=${2:?}; shift 2 ;;
    -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
    *) die "unknown argument $1 (see --help)" ;;
  esac
done
cd "$here"
case $peer in splash|pysph) ;; *) die "--peer must be splash or pysph, not $peer" ;; esac
IFS=, read -r -a policies <<< "$steps"
for pol in "${policies[@]}"; do
  [[ $pol =~ ^[0-9.]+:[0-9.eE+-]+$ ]] || die "--steps: \`$pol' is not C:DT (e.g. 0.5:5e-3, no spaces)"
done
fluid=target/release/fluid-node
[ -x "$fluid" ] || die "$fluid missing: cargo build --release -p fluid-node"
[ -f "$scene" ] || die "scene $scene not found"
command -v python3 >/dev/null || die "python3 not found"
log() { echo "bench-peers: $* ($(date -u +%H:%M:%S) UTC)"; }

# --- the peer's environment -------------------------------------------------
if [ ! -x "$venv/bin/python" ]; then
  log "creating virtual environment $venv"
  python3 -m venv "$venv" || die "python3 -m venv $venv failed (on Debian/Ubuntu: apt-get install python3-venv)"
fi
py=$venv/bin/python
# The pysplishsplash wheel on this image segfaults at import unless the GL
# dispatch library is loaded first; harmless where it is not needed.
preload=
[ -e /lib/x86_64-linux-gnu/libGLdispatch.so.0 ] && preload=/lib/x86_64-linux-gnu/libGLdispatch.so.0
if [ "$peer" = splash ]; then
  if [ ! -x "$venv/bin/splash" ]; then
    log "pip install pysplishsplash"
    "$py" -m pip install pysplishsplash || die "pip install pysplishsplash failed (see pip's output above)"
  fi
  LD_PRELOAD=$preload "$py" -c "import pysplishsplash" \
    || die "pysplishsplash installed but its import failed (LD_PRELOAD=$preload)"
  models=$(cd "$venv/bin/data/models" 2>/dev/null && pwd) \
    || die "$venv/bin/data/models not found: the pysplishsplash wheel's layout changed"
else
  if ! "$py" -c "import pysph" 2>/dev/null; then
    log "pip install pysph (builds Cython extensions: needs a C++ compiler)"
    if ! "$py" -m pip install pysph; then
      die "pip install pysph failed here (see pip's output above); PySPH is not benchmarked. The SPlisHSPlasH comparison is the default: --peer splash"
    fi
  fi
  command -v "$venv/bin/pysph" >/dev/null || die "pysph installed but $venv/bin/pysph is missing"
fi

mkdir -p "$out"
# the runs of an earlier benchmark in OUT (other --steps, --repeats, --end)
# would be read into this one's table
rm -rf "$out"/ours-* "$out/$peer"/run*
spacing=$(python3 -c "import tomllib,sys; print(tomllib.load(open(sys.argv[1],'rb'))['fluid']['spacing'])" "$scene")
now() { date +%s.%N; }
ours() { # CONFIG RUNDIR COURANT DT [--set ...]
  local cfg=$1 dir=$2 c=$3 dt=$4; shift 4
  rm -rf "$dir"
  "$fluid" run "$scene" --out "$dir" --set fluid.courant="$c" --set fluid.dt="$dt" \
    --set run.end_time="$end" --set run.vtk=false "$@" > "$dir.log" 2>&1 \
    || die "fluid-node ($cfg) failed; its output: $dir.log"
}
if [ "$peer" = splash ]; then
  # SPlisHSPlasH resolves a relative scene path against its own install
  # directory: every path handed to it is absolute
  mkdir -p "$out/splash"
  sdir=$(cd "$out/splash" && pwd)
  # the scene and the density-map cache (SPlisHSPlasH writes Cache/ beside the
  # scene) are shared by the repeats; a warm-up run builds the map untimed
  python3 deploy/peers/splash_scene.py "$scene" "$sdir/scene.json" --models "$models" \
    --fps "$fps" || die "writing the SPlisHSPlasH scene failed"
  log "SPlisHSPlasH warm-up (density map into $sdir/Cache)"
  LD_PRELOAD=$preload "$venv/bin/splash" --no-gui --no-initial-pause --stopAt 0.001 \
    --output-dir "$sdir/warmup" "$sdir/scene.json" > "$sdir/warmup.log" 2>&1 \
    || die "SPlisHSPlasH failed on its scene; its output: $sdir/warmup.log"
fi
if [ "$peer" = pysph ]; then
  # PySPH compiles its kernels on the first run (cached in ~/.pysph): untimed
  log "PySPH warm-up (compiles its kernels)"
  mkdir -p "$out/pysph"
  (cd "$out/pysph" && "$here/$venv/bin/pysph" run dam_break_3d --openmp --tf 1e-4 -d warmup \
    --disable-output) > "$out/pysph/warmup.log" 2>&1 || die "PySPH failed; its output: $out/pysph/warmup.log"
fi
peer_run() { # RUNDIR
  local dir=$1 t0 t1
  rm -rf "$dir"; mkdir -p "$dir"
  t0=$(now)
  if [ "$peer" = splash ]; then
    LD_PRELOAD=$preload "$venv/bin/splash" --no-gui --no-initial-pause --stopAt "$end" \
      --output-dir "$(cd "$dir" && pwd)" "$sdir/scene.json" > "$dir.log" 2>&1 \
      || die "SPlisHSPlasH failed; its output: $dir.log"
  else
    # PySPH's own dam_break_3d (its geometry and resolution, not ours)
    # on both cores (--openmp), as ours and SPlisHSPlasH run
    (cd "$dir" && "$here/$venv/bin/pysph" run dam_break_3d --openmp --tf "$end" -d out \
      --disable-output) > "$dir.log" 2>&1 || die "PySPH failed; its output: $dir.log"
  fi
  t1=$(now)
  python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$t0" "$t1" > "$dir/wall.txt"
  if [ "$peer" = splash ]; then
    "$py" deploy/peers/splash_front.py "$dir" --spacing "$spacing" --fps "$fps" --at "$at" \
      > "$dir/front.json" || echo "bench-peers: reading the peer's particles failed; times only" >&2
  fi
}

for k in $(seq 1 "$repeats"); do
  for pol in "${policies[@]}"; do
    c=${pol%%:*} dt=${pol#*:}
    cfg=ours-particles-c$c-dt$dt
    log "round $k/$repeats: fluid-node, wall particles, Courant $c, dt <= $dt"
    mkdir -p "$out/$cfg"; ours "$cfg" "$out/$cfg/run$k" "$c" "$dt"
    if [ "$polygons" = 1 ]; then
      cfg=ours-polygons-c$c-dt$dt
      log "round $k/$repeats: fluid-node, polygon walls, Courant $c, dt <= $dt"
      mkdir -p "$out/$cfg"; ours "$cfg" "$out/$cfg/run$k" "$c" "$dt" --set 'fluid.walls="polygons"'
    fi
  done
  log "round $k/$repeats: $peer"
  mkdir -p "$out/$peer"; peer_run "$out/$peer/run$k"
done
python3 deploy/peers/table.py "$out" "$end" "$at"
log "done: $out/peers.md, $out/peers.csv"
