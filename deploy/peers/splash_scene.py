#!/usr/bin/env python3
"""Write a SPlisHSPlasH JSON scene from one of our dam-break scene TOMLs.

    splash_scene.py SCENE.toml OUT.json --models DIR [--max-dt S] [--fps N]

Every length comes from the TOML (fluid.spacing, fluid.tank.size and the
optional fluid.tank.min, the [[fluid.water]] boxes, fluid.density,
fluid.viscosity); nothing about the dam break is written here.

Axes: our scenes are z up; SPlisHSPlasH's scenes and examples are y up
(gravitation [0, -9.81, 0], DamBreakModel.json). Ours (x, y, z) is mapped
to SPlisHSPlasH's (x, z, -y), a rotation of -90 degrees about x: the long
axis x stays x (so the front is read along x in both), our height z becomes
its y, our width y becomes its -z. Gravity -9.81 along our z is -9.81
along its y.

The tank is one static box (data/models/UnitBox.obj, a unit cube centred
on the origin, scaled to the tank and moved to its centre) with
isWall / mapInvert as in SPlisHSPlasH's own DamBreakModel.json, so the fluid
lives inside it; no wall particles. The boundary is a density map
(boundaryHandlingMethod 1, Koschier & Bender 2017): on this case the volume
maps of the examples (method 2, Bender et al. 2019) threw the water to the
tank's lid within 0.01 s whenever a particle started within one diameter of
a wall, at map cells of 0.5 to 2.6 kernel supports and at steps down to
2e-4 s; on density maps the water sampled as below runs to 2.0 s. The water is one
FluidBlock per [[fluid.water]] box with the box's own corners, sampled by
SPlisHSPlasH (denseMode 0) at one diameter, particleRadius = spacing / 2:
its particles sit one diameter clear of every face of the box (39 x 19 x
18 = 13,338 for our 40 x 20 x 19 = 15,200 on the paper's column), which is
the start SPlisHSPlasH's samplers give. DFSPH (simulationMethod 4) with the
DamBreak examples' solver tolerances and CFL step (cflFactor 1, at most
--max-dt, default 5e-3 s as in DamBreakModel.json): the peer runs at the
step its own method takes.
"""
import argparse
import json
import math
import sys
import tomllib


def to_splash(p):
    """Our z-up (x, y, z) to SPlisHSPlasH's y-up (x, z, -y)."""
    x, y, z = p
    return [x, z, -y]


def box_to_splash(lo, hi):
    a, b = to_splash(lo), to_splash(hi)
    return [min(a[i], b[i]) for i in range(3)], [max(a[i], b[i]) for i in range(3)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--models", required=True,
                    help="SPlisHSPlasH's data/models directory (holds UnitBox.obj)")
    ap.add_argument("--max-dt", type=float, default=5e-3,
                    help="cflMaxTimeStepSize (default 5e-3 s, DamBreakModel.json's)")
    ap.add_argument("--fps", type=float, default=100.0,
                    help="particle export frames per simulated second (0: none)")
    a = ap.parse_args()

    with open(a.scene, "rb") as f:
        sc = tomllib.load(f)
    fl = sc.get("fluid")
    if fl is None:
        sys.exit(f"splash_scene: {a.scene} has no [fluid] table")
    if fl.get("dimension", 2) != 3:
        sys.exit(f"splash_scene: {a.scene} is not 3D (fluid.dimension = {fl.get('dimension')})")
    try:
        spacing = float(fl["spacing"])
        size = [float(v) for v in fl["tank"]["size"]]
        waters = fl["water"]
    except KeyError as e:
        sys.exit(f"splash_scene: {a.scene}: missing key fluid.{e.args[0]}")
    tmin = [float(v) for v in fl["tank"].get("min", [0.0, 0.0, 0.0])]
    tmax = [tmin[i] + size[i] for i in range(3)]
    radius = spacing / 2.0
    max_dt = a.max_dt

    lo, hi = box_to_splash(tmin, tmax)
    centre = [(lo[i] + hi[i]) / 2 for i in range(3)]
    extent = [hi[i] - lo[i] for i in range(3)]
    # Map resolution: SPlisHSPlasH puts the map's grid over the box plus a
    # margin of 32 r on each side; cells of one kernel support (4 r) there,
    # as DamBreakModel.json has about (0.11 m for 4 r = 0.1 m).
    res = [max(4, math.ceil((e + 64 * radius) / (4 * radius))) for e in extent]

    # SPlisHSPlasH fills a block (denseMode 0) at start + diam * (1 + i),
    # i < round((end - start) / diam) - 1: with the water box's own corners
    # its particles start one diameter clear of each face of the box.
    blocks = []
    for w in waters:
        blo, bhi = box_to_splash([float(v) for v in w["min"]], [float(v) for v in w["max"]])
        blocks.append({"denseMode": 0, "start": blo, "end": bhi})

    cfg = {
        "particleRadius": radius,
        "simulationMethod": 4,  # DFSPH
        "gravitation": to_splash([0.0, 0.0, -9.81]),
        "timeStepSize": max_dt,
        "cflMethod": 1,
        "cflFactor": 1,
        "cflMaxTimeStepSize": max_dt,
        "boundaryHandlingMethod": 1,  # density maps, see the docstring
        "enableVTKExport": a.fps > 0,
        "enablePartioExport": False,
        "enableRigidBodyVTKExport": False,
        "dataExportFPS": a.fps if a.fps > 0 else 25,
        "particleAttributes": "",
        "DFSPH": {
            "minIterations": 2,
            "maxIterations": 100,
            "maxError": 0.05,
            "maxIterationsV": 100,
            "maxErrorV": 0.1,
            "enableDivergenceSolver": True,
        },
    }
    scene = {
        "Configuration": cfg,
        "Materials": [{
            "id": "Fluid",
            "density0": float(fl.get("density", 1000.0)),
            "viscosityMethod": 1,
            "Standard viscosity": {"viscosity": float(fl.get("viscosity", 1e-6))},
        }],
        "RigidBodies": [{
            "geometryFile": f"{a.models.rstrip('/')}/UnitBox.obj",
            "translation": centre,
            "rotationAxis": [1, 0, 0],
            "rotationAngle": 0,
            "scale": extent,
            "isDynamic": False,
            "isWall": True,
            "mapInvert": True,
            "mapThickness": 0.0,
            "mapResolution": res,
        }],
        "FluidBlocks": blocks,
    }
    with open(a.out, "w") as f:
        json.dump(scene, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
