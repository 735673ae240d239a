#!/usr/bin/env python3
"""A structure participant whose structure is computed by CalculiX (`ccx`).

Speaks proto/PROTOCOL.md (version 1) like deploy/external/structure_node.py,
whose message handling it shares; the model is ccx_structure.py beside this
file: the [structure] plate of the scene as S8R shells in a CalculiX deck,
driven by one of two routes (README.md beside this file):

  matrix   (default) ccx assembles K and M once; Newmark in this process
  restart  one ccx *DYNAMIC step per window, continued from *RESTART files

Interface: the S8R nodes of the node's own mesh (not the scene's
`elements`: `--refine` times as many per side, or `--elements`), their
mid-surface displacements and velocities (3 per node, scene coordinates).
Input field `force` (3 per node, N, scene coordinates).

A failure of ccx (an error in the deck, a step that does not converge, a
ccx killed or past --ccx-timeout) is an error reply of kind `internal`
quoting ccx's `*ERROR` lines; the node keeps serving.

Usage:
  ccx_node.py --run RUN [--connect tcp/127.0.0.1:7447] [--listen EP]
              [--zenoh-config FILE] [--mode peer|client] [--exit-with-coupler]
              [--route matrix|restart] [--refine 1.3333] [--elements NU,NV]
              [--ccx ccx] [--ccx-timeout 600] [--workdir DIR] [--extra-model FILE]
"""

import argparse
import importlib.util
import math
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import ccx_structure as cs  # noqa: E402

_spec = importlib.util.spec_from_file_location("structure_node", HERE.parent / "structure_node.py")
sn = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sn)

VERSION = sn.VERSION
ROLE = "structure"
NAME = "ccx_node.py 0.1.0"


def ccx_version(ccx):
    try:
        out = subprocess.run([ccx, "-v"], capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    for line in (out.stdout + out.stderr).splitlines():
        if "Version" in line:
            return line.split("Version", 1)[1].strip()
    return "unknown"


class CcxParticipant:
    def __init__(self, args, workdir):
        self.args = args
        self.workdir = pathlib.Path(workdir)
        self.configures = 0
        self.m = None
        self.busy_checkpoint = 0.0
        self.extra = pathlib.Path(args.extra_model).read_text() if args.extra_model else ""
        self.version = ccx_version(args.ccx)

    def need(self):
        if self.m is None:
            raise sn.PError("state", "not configured: call configure first")
        return self.m

    def configure(self, req):
        try:
            doc = tomllib.loads(req["scene"])
        except tomllib.TOMLDecodeError as e:
            raise sn.PError("config", f"scene: {e}") from None
        threads = int(req.get("threads", 0)) or (os.cpu_count() or 1)
        self.configures += 1
        wd = self.workdir / f"configure-{self.configures}"
        if wd.exists():
            shutil.rmtree(wd)
        a = self.args
        self.m = None
        self.m = m = cs.Structure(
            doc,
            route=a.route,
            ccx=a.ccx,
            workdir=wd,
            timeout=a.ccx_timeout,
            threads=threads,
            elements=a.elements,
            refine=a.refine,
            extra=self.extra,
        )
        if a.route == "restart" and (m.sc.alpha1 or m.sc.alpha2):
            print(
                "ccx_node.py: warning: restart route with Rayleigh damping: ccx sets the acceleration at the "
                "start of every *DYNAMIC step without the damping force, so the motion depends on the window "
                "length (README.md beside this file)",
                file=sys.stderr,
                flush=True,
            )
        n = m.mesh.n
        return {
            "version": VERSION,
            "mesh": {
                "points": m.points().tolist(),
                "normals": [m.sc.normal.tolist()] * n,
                "areas": m.mesh.areas.tolist(),
            },
            "probes": [p[0] for p in m.sc.probes],
            # the scene's step (PROTOCOL.md, ConfigureReply.dt_max), as the Rust node
            "dt_max": m.sc.dt,
        }

    def advance(self, req):
        m = self.need()
        t0, dt = float(req["t"]), float(req["dt"])
        if abs(t0 - m.t) > 1e-9 * max(abs(t0), 1.0):
            raise sn.PError("state", f"advance from t = {t0} but the structure is at t = {m.t}")
        if not (math.isfinite(dt) and dt > 0):
            raise sn.PError("config", f"advance: dt must be positive, got {dt}")
        fields = {f["name"]: f for f in req["fields"] if isinstance(f, dict) and "name" in f}
        if "force" not in fields:
            raise sn.PError("protocol", "advance needs the field `force` (3 per node)")
        f = fields["force"]
        if int(f.get("components", 0)) != 3:
            raise sn.PError("protocol", f"field `force` must have 3 components, got {f.get('components')}")
        force = sn.f64s_in(f.get("values"), "force.values")
        nn = m.mesh.n
        if force.size != 3 * nn:
            raise sn.PError("config", f"force field has {force.size} values; expected 3 per node for {nn} nodes")
        if not np.all(np.isfinite(force)):
            raise sn.PError("numerical", "force field is not finite")
        d, v, nsub = m.advance(t0, dt, force.reshape(nn, 3))
        stats = []
        ke, se = m.energies()
        if math.isfinite(ke):
            stats += [["kinetic_energy", ke], ["strain_energy", se]]
        return {
            "version": VERSION,
            "fields": [
                {"name": "displacement", "components": 3, "values": sn.f64s_out(d)},
                {"name": "velocity", "components": 3, "values": sn.f64s_out(v)},
            ],
            "dt_next": float("inf"),
            "probes": [float(x) for x in m.probes()],
            "substeps": nsub,
            "stats": stats,
        }

    def snapshot(self):
        m = self.need()
        pts, quads, d, vm = m.snapshot()
        return {
            "version": VERSION,
            "t": m.t,
            "points": pts.tolist(),
            "quads": quads,
            "scalars": [
                {"name": "displacement", "components": 3, "values": sn.f64s_out(d)},
                {"name": "von_mises", "components": 1, "values": sn.f64s_out(vm)},
            ],
        }

    def finalize(self):
        m = self.m
        if m is None:
            return {"version": VERSION, "summary": []}
        r = m.route
        return {
            "version": VERSION,
            "summary": [
                ["t_end", float(m.t)],
                ["busy_advance_s", float(m.busy_advance)],
                ["busy_checkpoint_s", float(self.busy_checkpoint)],
                ["ccx_s", float(r.ccx_s)],
                ["ccx_runs", float(r.ccx_runs)],
                ["factorizations", float(r.factorizations)],
                ["dofs", float(r.nfree)],
                ["nodes", float(m.mesh.n)],
                ["elements", float(len(m.mesh.elements))],
            ],
        }

    def handle(self, verb, req):
        try:
            return self._handle(verb, req)
        except cs.ModelError as e:
            raise sn.PError(e.kind, e.message) from None

    def _handle(self, verb, req):
        if verb == "hello":
            return {
                "version": VERSION,
                "role": ROLE,
                "name": f"{NAME} (CalculiX {self.version}, {self.args.route} route)",
                "capabilities": sn.CAPABILITIES,
            }
        if verb == "configure":
            return self.configure(req)
        if verb in ("write_checkpoint", "read_checkpoint"):
            m = self.need()
            t0 = time.perf_counter()
            m.write_checkpoint() if verb == "write_checkpoint" else m.read_checkpoint()
            self.busy_checkpoint += time.perf_counter() - t0
            return {"version": VERSION}
        if verb == "advance":
            carried = sn.carried_checkpoint(req)
            if carried:
                self._handle(carried, {})
            return self.advance(req)
        if verb == "snapshot":
            return self.snapshot()
        if verb == "save_state":
            return {"version": VERSION, "state": self.need().save_state()}
        if verb == "load_state":
            if not isinstance(req.get("state"), (bytes, bytearray)):
                raise sn.PError("protocol", "malformed load_state request: `state` must be bin")
            self.need().load_state(bytes(req["state"]))
            return {"version": VERSION}
        if verb == "finalize":
            return self.finalize()
        raise sn.PError("protocol", f"unknown verb {verb!r}")


def elements_arg(text):
    try:
        nu, nv = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--elements: two integers NU,NV, got {text!r}") from None
    if not (1 <= nu <= 2000 and 1 <= nv <= 2000):
        raise argparse.ArgumentTypeError(f"--elements: each in [1, 2000], got {text!r}")
    return nu, nv


def positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sn.add_bus_args(ap)
    ap.add_argument("--route", choices=sorted(cs.ROUTES), default="matrix", help="how ccx is driven (README.md)")
    ap.add_argument("--refine", type=positive, default=4.0 / 3.0,
                    help="S8R elements per side = ceil(refine x the scene's structure.elements) (default 4/3)")
    ap.add_argument("--elements", type=elements_arg, help="S8R elements NU,NV (instead of --refine)")
    ap.add_argument("--ccx", default="ccx", help="the CalculiX executable (default: ccx on PATH)")
    ap.add_argument("--ccx-timeout", type=positive, default=600.0, help="seconds one ccx run may take (default 600)")
    ap.add_argument("--workdir", help="keep ccx's decks and files here (default: a temporary directory, removed)")
    ap.add_argument("--extra-model", help="file of CalculiX model-definition lines added to the deck before the step")
    args = ap.parse_args(argv)
    bad = sn.check_run_id("ccx_node.py", args.run)
    if bad:
        print(bad, file=sys.stderr)
        return 2
    if shutil.which(args.ccx) is None and not os.path.isfile(args.ccx):
        print(f"ccx_node.py: ccx not found ({args.ccx!r}): install CalculiX (Debian: apt-get install calculix-ccx)", file=sys.stderr)
        return 2
    if args.extra_model and not os.path.isfile(args.extra_model):
        print(f"ccx_node.py: --extra-model {args.extra_model}: no such file", file=sys.stderr)
        return 2
    if args.workdir:
        workdir, tmp = pathlib.Path(args.workdir), None
        workdir.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="ccx-node-")
        workdir = pathlib.Path(tmp)

    banner = f" ({args.route} route, ccx {args.ccx}, work in {workdir})"
    code = sn.serve(args, CcxParticipant(args, workdir), "ccx_node.py", banner)
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
