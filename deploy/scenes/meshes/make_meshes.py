#!/usr/bin/env python3
"""Write the shipped obstacle meshes of deploy/scenes/meshes/.

A vertical cylinder (a bridge pier) standing on z = 0, its axis through the
origin, approximated by N flat facets: the radius is the circumradius (the
facets' corners lie on the circle), and the facets' corners sit at angles
(k + 1/2) 2 pi / N, so one facet faces -x (its outward normal is -x) and one
+x. The units are millimetres, as a CAD export would have them: a scene
places the file with `scale = 0.001` and an `offset` in metres.

Two files of the same surface, to exercise both readers:

- cylinder.stl: binary STL (80-byte header, triangle count, per triangle the
  outward unit normal, three corners counter-clockwise seen from outside, a
  zero attribute), every coordinate as little-endian float32;
- cylinder.obj: Wavefront OBJ text, the sides as quads (b_k, b_k+1, t_k+1,
  t_k), the caps as triangles from the cap's centre.

Both have the same triangles in the same order: each side quad split as
(a, b, c), (a, c, d), the way the OBJ reader triangulates it, then the top
cap, then the bottom cap. The surface is closed (every edge in two
triangles) and its winding is outward.

Usage: python3 make_meshes.py [--facets N] [--radius MM] [--height MM]
(defaults 24, 40, 250); writes next to this script. Standard library only.
"""

import argparse
import math
import os
import struct


def cylinder(n, radius, height):
    """The corners and the triangles (corner indices, outward) of the
    cylinder: bottom ring 0..n-1, top ring n..2n-1, bottom centre 2n, top
    centre 2n+1. Returns (vertices, quads, triangles): the side quads and
    the cap triangles, before the quads are split."""
    verts = []
    for z in (0.0, height):
        for k in range(n):
            a = (k + 0.5) * 2.0 * math.pi / n
            verts.append((radius * math.cos(a), radius * math.sin(a), z))
    verts.append((0.0, 0.0, 0.0))
    verts.append((0.0, 0.0, height))
    bottom, top = 2 * n, 2 * n + 1
    quads = [(k, (k + 1) % n, n + (k + 1) % n, n + k) for k in range(n)]
    caps = [(top, n + k, n + (k + 1) % n) for k in range(n)]
    caps += [(bottom, (k + 1) % n, k) for k in range(n)]
    return verts, quads, caps


def split(quads, caps):
    """All triangles in file order: each quad as (a, b, c), (a, c, d)."""
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return tris + caps


def normal(p, q, r):
    u = [q[i] - p[i] for i in range(3)]
    v = [r[i] - p[i] for i in range(3)]
    c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    length = math.sqrt(sum(x * x for x in c))
    return tuple(x / length for x in c)


def write_stl(path, verts, tris, title):
    header = title.encode("ascii")[:80].ljust(80, b" ")
    with open(path, "wb") as f:
        f.write(header)
        f.write(struct.pack("<I", len(tris)))
        for t in tris:
            p, q, r = (verts[i] for i in t)
            f.write(struct.pack("<3f", *normal(p, q, r)))
            for v in (p, q, r):
                f.write(struct.pack("<3f", *v))
            f.write(struct.pack("<H", 0))


def write_obj(path, verts, quads, caps, title):
    with open(path, "w", encoding="ascii") as f:
        f.write(f"# {title}\n")
        f.write("o cylinder\n")
        for v in verts:
            f.write("v {:.10g} {:.10g} {:.10g}\n".format(*(x + 0.0 for x in v)))
        for face in quads + caps:
            f.write("f " + " ".join(str(i + 1) for i in face) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--facets", type=int, default=24)
    ap.add_argument("--radius", type=float, default=40.0, help="circumradius, mm")
    ap.add_argument("--height", type=float, default=250.0, help="mm")
    args = ap.parse_args()
    if args.facets < 3 or args.radius <= 0 or args.height <= 0:
        ap.error("needs at least 3 facets and a positive radius and height")
    verts, quads, caps = cylinder(args.facets, args.radius, args.height)
    title = (
        f"vertical cylinder, {args.facets} facets, circumradius {args.radius:g} mm, "
        f"height {args.height:g} mm (make_meshes.py)"
    )
    here = os.path.dirname(os.path.abspath(__file__))
    write_stl(os.path.join(here, "cylinder.stl"), verts, split(quads, caps), title)
    write_obj(os.path.join(here, "cylinder.obj"), verts, quads, caps, title)


if __name__ == "__main__":
    main()
