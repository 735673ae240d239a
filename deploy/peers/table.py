#!/usr/bin/env python3
"""Medians of deploy/bench-peers.sh's runs: a Markdown table and a CSV.

    table.py OUT END AT

OUT/<config>/run<k>/ holds one run each; ours are the configs
ours-<particles|polygons>-c<C>-dt<DT> (walls, Courant number, largest step),
and the ratio column is each row's wall time over SPlisHSPlasH's (which runs
our scene; PySPH runs its own, so no ratio). Ours (fluid-node): summary.json
(wall_time_s, steps, particles_total, us_per_particle_step) and probes.csv
(column `front`). Peers: wall.txt (the process's wall seconds, measured by
the script), and for SPlisHSPlasH log/SPH_log.txt (particles, time-step
sums) and front.json (splash_front.py); for PySPH the particles from its
log and the steps from out/profile_info.csv.
"""
import csv
import json
import os
import re
import statistics
import sys

out, end, at = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
PEERS = {
    "splash": "SPlisHSPlasH 2.19 (DFSPH, density maps, its CFL step)",
    "pysph": "PySPH 1.0b2 dam_break_3d, WCSPH, OpenMP (its own scene: SPHERIC test 2)",
}
OURS = re.compile(r"ours-(particles|polygons)-c([0-9.]+)-dt([0-9.eE+-]+)$")


def label(cfg):
    if cfg in PEERS:
        return PEERS[cfg]
    m = OURS.match(cfg)
    walls = "wall particles" if m.group(1) == "particles" else 'fluid.walls = "polygons"'
    return f"fluid-node, {walls}, Courant {m.group(2)} (Δt ≤ {m.group(3)} s)"


def ours(d):
    s = json.load(open(os.path.join(d, "summary.json")))
    arr = None
    with open(os.path.join(d, "probes.csv")) as f:
        for row in csv.DictReader(f):
            if float(row["front"]) >= at:
                arr = float(row["t"])
                break
    return dict(wall=s["wall_time_s"], steps=s["steps"], particles=s["particles_total"],
                us=s["us_per_particle_step"], arrival=arr)


def splash(d):
    wall = float(open(os.path.join(d, "wall.txt")).read())
    log = open(os.path.join(d, "log", "SPH_log.txt")).read()
    n = int(re.search(r"Number of fluid particles: (\d+)", log).group(1))
    avg = float(re.search(r"Average number: Time step size: ([0-9.eE+-]+)", log).group(1))
    tot = float(re.search(r"Total number: Time step size: ([0-9.eE+-]+)", log).group(1))
    steps = round(tot / avg)
    fr = os.path.join(d, "front.json")
    arr = json.load(open(fr))["arrival"] if os.path.exists(fr) else None
    return dict(wall=wall, steps=steps, particles=n, us=wall * 1e6 / (steps * n), arrival=arr)


def pysph(d):
    """PySPH: wall.txt, the particle total from its log, the steps from
    out/profile_info.csv (Solver._get_timestep is called once per step and
    once more at the start)."""
    wall = float(open(os.path.join(d, "wall.txt")).read())
    n = steps = us = None
    log = d + ".log"
    if os.path.exists(log):
        m = re.search(r"Total: (\d+)", open(log).read())
        n = int(m.group(1)) if m else None
    prof = os.path.join(d, "out", "profile_info.csv")
    if os.path.exists(prof):
        for row in csv.DictReader(open(prof)):
            if row.get("function") == "Solver._get_timestep" and row.get("calls", "").isdigit():
                steps = int(row["calls"]) - 1
    if n and steps:
        us = wall * 1e6 / (steps * n)
    return dict(wall=wall, steps=steps, particles=n, us=us, arrival=None)


def med(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


rows = []
configs = sorted(c for c in os.listdir(out) if OURS.match(c)) + [c for c in PEERS]
for cfg in configs:
    base = os.path.join(out, cfg)
    if not os.path.isdir(base):
        continue
    runs = sorted(r for r in os.listdir(base)
                  if r.startswith("run") and os.path.isdir(os.path.join(base, r)))
    read = ours if cfg.startswith("ours") else splash if cfg == "splash" else pysph
    rs = [read(os.path.join(base, r)) for r in runs]
    if not rs:
        continue
    m = {k: med([r[k] for r in rs]) for k in rs[0]}
    m["n"] = len(rs)
    m["walls"] = [r["wall"] for r in rs]
    rows.append((cfg, m))

# the ratio is to SPlisHSPlasH, which runs our scene; PySPH runs its own
ref = next((m["wall"] for c, m in rows if c == "splash"), None)
fmt = lambda v, f: "–" if v is None else format(v, f)
lines = [
    f"| run ({end:g} s simulated, medians of n) | n | wall s per simulated s | steps | particles | µs per particle per step | wall ratio to SPlisHSPlasH | front ≥ {at:g} m at (s) |",
    "|---|---|---|---|---|---|---|---|",
]
for cfg, m in rows:
    lines.append("| {} | {} | {} | {} | {} | {} | {} | {} |".format(
        label(cfg), m["n"], fmt(m["wall"] / end, ".1f"), fmt(m["steps"], ".0f"),
        fmt(m["particles"], ",.0f"), fmt(m["us"], ".2f"),
        fmt(m["wall"] / ref if ref else None, ".2f"), fmt(m["arrival"], ".3f")))
md = "\n".join(lines) + "\n"
open(os.path.join(out, "peers.md"), "w").write(md)
with open(os.path.join(out, "peers.csv"), "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["config", "n", "wall_s_median", "wall_s_runs", "steps", "particles",
                "us_per_particle_step", "ratio", "arrival_s"])
    for cfg, m in rows:
        w.writerow([cfg, m["n"], m["wall"], " ".join(f"{x:.2f}" for x in m["walls"]),
                    m["steps"], m["particles"], m["us"],
                    m["wall"] / ref if ref else "", m["arrival"]])
print(md, end="")
