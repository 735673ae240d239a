#!/usr/bin/env python3
"""A structure participant of the FSI co-simulation, in Python.

Written from proto/PROTOCOL.md alone (protocol version 1); it can replace the
Rust structure node. Needs eclipse-zenoh 1.10.2, msgpack and numpy
(deploy/requirements.txt).

Model: the [structure] section of the scene (plate or beam, the same keys as
the Rust node). Beam: Euler-Bernoulli, cubic Hermite elements (w, w_s per
node). Plate: Kirchhoff, the tensor product of the same 1D Hermite bases
(Bogner-Fox-Schmit elements: w, w_s, w_t, w_st per node), reduced by
Rayleigh-Ritz onto products of the first --modes-per-direction 1D modes of
each direction (exact when that covers all 1D degrees of freedom). Time:
Newmark (beta, gamma from the scene) in the modal coordinates, Rayleigh
damping alpha1 M + alpha2 K, sub-stepping the coupling window with
[structure].dt.

Interface: the nodes of the (nu+1) x (nv+1) grid origin + s axis_u + t axis_v,
node (i, j) at index i + j (nu+1), as the Rust structure node; beam: nodes
origin + s axis_u, i = 0..n. Normal: axis_u x axis_v (beam: axis_u turned
+90 degrees about z). Input field `force` (3 per node, N, scene coordinates:
its normal component acts on w); output `displacement`, `velocity`
(3 per node, along the normal).

Usage:
  structure_node.py --run RUN [--connect tcp/127.0.0.1:7447] [--listen EP]
                    [--zenoh-config FILE] [--modes-per-direction 16]
                    [--exit-with-coupler]
"""

import argparse
import math
import queue
import signal
import sys
import time
import tomllib

import msgpack
import numpy as np
import zenoh

VERSION = 1
ROLE = "structure"
VERBS = [
    "hello",
    "configure",
    "write_checkpoint",
    "read_checkpoint",
    "advance",
    "snapshot",
    "save_state",
    "load_state",
    "finalize",
]
NAME = "structure_node.py 0.1.0"


class PError(Exception):
    """An error sent back as {"ok": false, "error": {...}}."""

    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind
        self.message = message


def ok(body):
    return msgpack.packb({"ok": True, "body": body}, use_bin_type=True)


def err(kind, message):
    return msgpack.packb(
        {"ok": False, "error": {"version": VERSION, "kind": kind, "message": message}},
        use_bin_type=True,
    )


def f64s_out(a):
    """Field values on the wire: a bin of little-endian doubles."""
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def f64s_in(v, what):
    """Field values from the wire: a bin of little-endian doubles or a list."""
    if isinstance(v, (bytes, bytearray)):
        if len(v) % 8 != 0:
            raise PError("protocol", f"{what}: a bin of f64 must have a multiple of 8 bytes, got {len(v)}")
        return np.frombuffer(v, dtype="<f8").astype(float)
    if isinstance(v, list):
        return np.asarray(v, dtype=float)
    raise PError("protocol", f"{what}: expected a bin or an array of numbers")


# ---------------------------------------------------------------- 1D Hermite

_GX, _GW = np.polynomial.legendre.leggauss(5)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


def hermite(xi, L):
    """Cubic Hermite shape functions on an element of length L at local
    xi in [0, 1]: values, d/ds, d2/ds2 for the DOFs (w0, w0', w1, w1')."""
    x2, x3 = xi * xi, xi * xi * xi
    n = np.array([1 - 3 * x2 + 2 * x3, L * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, L * (-x2 + x3)])
    d1 = np.array([(-6 * xi + 6 * x2) / L, 1 - 4 * xi + 3 * x2, (6 * xi - 6 * x2) / L, -2 * xi + 3 * x2])
    d2 = np.array([(-6 + 12 * xi) / L**2, (-4 + 6 * xi) / L, (6 - 12 * xi) / L**2, (-2 + 6 * xi) / L])
    return n, d1, d2


class Line:
    """1D Hermite discretization of [0, length] with n elements and the
    supports of its two ends; assembled integrals of shape products."""

    def __init__(self, length, n, end0, end1):
        self.length, self.n = length, n
        self.h = length / n
        nd = 2 * (n + 1)
        self.M0 = np.zeros((nd, nd))  # int N N
        self.K1 = np.zeros((nd, nd))  # int N' N'
        self.K2 = np.zeros((nd, nd))  # int N'' N''
        self.C = np.zeros((nd, nd))  # int N'' N
        self.L = np.zeros(nd)  # int N
        for e in range(n):
            idx = slice(2 * e, 2 * e + 4)
            for x, w in zip(_GX, _GW):
                f, d1, d2 = hermite(x, self.h)
                wl = w * self.h
                self.M0[idx, idx] += wl * np.outer(f, f)
                self.K1[idx, idx] += wl * np.outer(d1, d1)
                self.K2[idx, idx] += wl * np.outer(d2, d2)
                self.C[idx, idx] += wl * np.outer(d2, f)
                self.L[idx] += wl * f
        fixed = set()
        for node, cond in ((0, end0), (n, end1)):
            if cond in ("clamped", "simply_supported"):
                fixed.add(2 * node)
            if cond == "clamped":
                fixed.add(2 * node + 1)
        self.free = np.array([d for d in range(nd) if d not in fixed], dtype=int)

    def modes(self, count):
        """First `count` modes of (K2, M0) on the free DOFs, M0-normalized,
        as full-length vectors; and their eigenvalues."""
        f = self.free
        M, K = self.M0[np.ix_(f, f)], self.K2[np.ix_(f, f)]
        Lc = np.linalg.cholesky(M)
        Li = np.linalg.inv(Lc)
        lam, Y = np.linalg.eigh(Li @ K @ Li.T)
        phi_f = Li.T @ Y
        k = min(count, len(f))
        phi = np.zeros((self.M0.shape[0], k))
        phi[f, :] = phi_f[:, :k]
        return np.maximum(lam[:k], 0.0), phi

    def at(self, s):
        """Full-length vectors of N, N', N'' at coordinate s."""
        e = min(max(int(math.floor(s / self.h)), 0), self.n - 1)
        xi = min(max(s / self.h - e, 0.0), 1.0)
        f, d1, d2 = hermite(xi, self.h)
        out = [np.zeros(self.M0.shape[0]) for _ in range(3)]
        for o, v in zip(out, (f, d1, d2)):
            o[2 * e : 2 * e + 4] = v
        return out

    def corner_rows(self, order):
        """For every node: the rows of the `order`-th derivative evaluated at
        that node from the element on its left (index 0) and on its right
        (index 1); None where there is no such element."""
        out = [[None] * (self.n + 1), [None] * (self.n + 1)]
        for e in range(self.n):
            for side, xi, node in ((1, 0.0, e), (0, 1.0, e + 1)):
                vals = hermite(xi, self.h)[order]
                row = np.zeros(self.M0.shape[0])
                row[2 * e : 2 * e + 4] = vals
                out[side][node] = row
        return out

    def nodal(self, phi):
        """Values of w at the nodes of each column of phi."""
        return phi[0::2, :]


# ------------------------------------------------------------------ the model


def _vec3(v, key, allow2=True):
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) for x in v):
        raise PError("config", f"{key}: must be an array of numbers")
    if len(v) == 3:
        return np.array(v, dtype=float)
    if len(v) == 2 and allow2:
        return np.array([v[0], v[1], 0.0])
    raise PError("config", f"{key}: needs 2 or 3 coordinates, got {len(v)}")


def _unit(v, key):
    n = float(np.linalg.norm(v))
    if not n > 1e-12 or abs(n - 1.0) > 1e-6:
        raise PError("config", f"{key}: must be a unit vector (its length is {n})")
    return v / n


KNOWN = {
    "kind", "origin", "axis_u", "axis_v", "size", "elements", "thickness", "density",
    "youngs_modulus", "poisson_ratio", "width", "rayleigh_alpha1", "rayleigh_alpha2", "dt",
    "newmark_beta", "newmark_gamma", "edges", "load",
}


def time_factor(tf, t):
    kind = tf.get("kind", "constant")
    start = float(tf.get("start", 0.0))
    if kind == "constant":
        return 1.0
    if kind == "step":
        return 1.0 if t >= start else 0.0
    if kind == "ramp":
        return min(max((t - start) / float(tf["duration"]), 0.0), 1.0)
    if kind == "sine":
        if t < start:
            return 0.0
        return math.sin(2 * math.pi * float(tf["frequency"]) * (t - start) + float(tf.get("phase", 0.0)))
    raise PError("config", f"structure.load.time.kind: unknown {kind!r}")


class Model:
    """Modal model of a plate or beam from the [structure] section."""

    def __init__(self, s, probes, modes_per_direction):
        unknown = set(s) - KNOWN
        if unknown:
            raise PError("config", f"structure: unknown key(s) {sorted(unknown)}")
        try:
            self.kind = s["kind"]
            size = [float(x) for x in s["size"]]
            elements = [int(x) for x in s["elements"]]
            h = float(s["thickness"])
            rho = float(s["density"])
            E = float(s["youngs_modulus"])
            self.dt = float(s["dt"])
        except KeyError as e:
            raise PError("config", f"structure.{e.args[0]}: missing") from None
        except (TypeError, ValueError) as e:
            raise PError("config", f"structure: {e}") from None
        nu = float(s.get("poisson_ratio", 0.3))
        width = float(s.get("width", 1.0))
        self.alpha1 = float(s.get("rayleigh_alpha1", 0.0))
        self.alpha2 = float(s.get("rayleigh_alpha2", 0.0))
        self.beta = float(s.get("newmark_beta", 0.25))
        self.gamma = float(s.get("newmark_gamma", 0.5))
        for key, v in (("thickness", h), ("density", rho), ("youngs_modulus", E), ("dt", self.dt), ("width", width)):
            if not (math.isfinite(v) and v > 0):
                raise PError("config", f"structure.{key}: must be positive, got {v}")
        edges = s.get("edges", {})
        cond = {k: edges.get(k, "free") for k in ("u_min", "u_max", "v_min", "v_max")}
        for k, c in cond.items():
            if c not in ("clamped", "simply_supported", "free"):
                raise PError("config", f"structure.edges.{k}: unknown condition {c!r}")
        origin = _vec3(s.get("origin", [0.0, 0.0, 0.0]), "structure.origin")
        u = _unit(_vec3(s.get("axis_u", [1.0, 0.0, 0.0]), "structure.axis_u"), "structure.axis_u")
        self.origin, self.u = origin, u
        if self.kind == "plate":
            if len(size) != 2 or len(elements) != 2:
                raise PError("config", "structure.size and structure.elements need 2 values for a plate")
            v = _unit(_vec3(s.get("axis_v", [0.0, 1.0, 0.0]), "structure.axis_v"), "structure.axis_v")
            if abs(float(u @ v)) > 1e-6:
                raise PError("config", "structure.axis_v: must be orthogonal to structure.axis_u")
            self.v = v
            self.n = np.cross(u, v)
            self.nu_e, self.nv_e = elements
            self.lx = Line(size[0], elements[0], cond["u_min"], cond["u_max"])
            self.ly = Line(size[1], elements[1], cond["v_min"], cond["v_max"])
            D = E * h**3 / (12 * (1 - nu * nu))
            mass = rho * h
            lx_, px = self.lx.modes(modes_per_direction)
            ly_, py = self.ly.modes(modes_per_direction)
            self.px, self.py = px, py
            r = lambda A, p: p.T @ A @ p  # noqa: E731
            Ix, Iy = np.eye(px.shape[1]), np.eye(py.shape[1])
            Cx, Cy = r(self.lx.C, px), r(self.ly.C, py)
            Kr = D * (
                np.kron(np.diag(lx_), Iy)
                + np.kron(Ix, np.diag(ly_))
                + nu * (np.kron(Cx, Cy.T) + np.kron(Cx.T, Cy))
                + 2 * (1 - nu) * np.kron(r(self.lx.K1, px), r(self.ly.K1, py))
            )
            Kr = 0.5 * (Kr + Kr.T)
            mu, psi = np.linalg.eigh(Kr)
            self.omega2 = np.maximum(mu, 0.0) / mass
            self.psi = psi / math.sqrt(mass)  # mass-normalized 2D modes (Ritz coefficients)
            # nodal w of each mode, nodes (i, j) at index i + j (nu+1)
            wx, wy = self.lx.nodal(px), self.ly.nodal(py)  # (nu+1, mx), (nv+1, my)
            grid = np.einsum("ia,jb->jiab", wx, wy).reshape((self.nu_e + 1) * (self.nv_e + 1), -1)
            self.W = grid @ self.psi
            self.D, self.nu, self.E, self.h = D, nu, E, h
            nodes = []
            for j in range(self.nv_e + 1):
                for i in range(self.nu_e + 1):
                    nodes.append(origin + i * self.lx.h * u + j * self.ly.h * v)
            self.nodes = np.array(nodes)
            da, db = self.lx.h, self.ly.h
            areas = np.zeros(len(nodes))
            self.quads = []
            for j in range(self.nv_e):
                for i in range(self.nu_e):
                    n0 = i + j * (self.nu_e + 1)
                    q = [n0, n0 + 1, n0 + self.nu_e + 2, n0 + self.nu_e + 1]
                    self.quads.append(q)
                    areas[q] += 0.25 * da * db
            self.areas = areas
            # modal load of a unit uniform pressure
            self.q_pressure = self.psi.T @ np.kron(px.T @ self.lx.L, py.T @ self.ly.L)
        elif self.kind == "beam":
            if len(size) != 1 or len(elements) != 1:
                raise PError("config", "structure.size and structure.elements need 1 value for a beam")
            if origin[2] != 0.0 or u[2] != 0.0:
                raise PError("config", "structure.axis_u: a beam lies in the x-y plane")
            if cond["v_min"] != "free" or cond["v_max"] != "free":
                raise PError("config", "structure.edges: a beam has only the ends u_min and u_max")
            self.n = np.array([-u[1], u[0], 0.0])
            self.nu_e = elements[0]
            self.lx = Line(size[0], elements[0], cond["u_min"], cond["u_max"])
            EI = E * width * h**3 / 12
            mass = rho * width * h
            lam, px = self.lx.modes(10**9)
            self.px = px / math.sqrt(mass)
            self.omega2 = EI * lam / mass
            self.psi = None
            self.W = self.lx.nodal(self.px)
            self.E, self.h = E, h
            self.nodes = np.array([origin + i * self.lx.h * u for i in range(self.nu_e + 1)])
            areas = np.zeros(self.nu_e + 1)
            areas[:-1] += 0.5 * self.lx.h * width
            areas[1:] += 0.5 * self.lx.h * width
            self.areas = areas
            self.quads = []
            self.q_pressure = width * (self.px.T @ self.lx.L)
        else:
            raise PError("config", f"structure.kind: must be plate or beam, got {self.kind!r}")
        if not any(c == "clamped" for c in cond.values()) and sum(c == "simply_supported" for c in cond.values()) < 2:
            raise PError("config", "structure.edges: the structure is not supported: clamp one edge or simply support two")
        self.damp = self.alpha1 + self.alpha2 * self.omega2
        self.loads = []
        for k, ld in enumerate(s.get("load", [])):
            kind, value = ld.get("kind"), float(ld.get("value", float("nan")))
            if not math.isfinite(value):
                raise PError("config", f"structure.load[{k}].value: must be finite")
            tf = ld.get("time", {"kind": "constant"})
            if kind == "pressure":
                self.loads.append((value * self.q_pressure, tf))
            elif kind == "point":
                if "position" not in ld:
                    raise PError("config", f"structure.load[{k}].position: a point load needs a position")
                self.loads.append((value * self.modal_at(_vec3(ld["position"], f"structure.load[{k}].position"))[0], tf))
            else:
                raise PError("config", f"structure.load[{k}].kind: must be point or pressure")
        self.probes = []
        for k, p in enumerate(probes):
            if p.get("kind") in ("displacement", "von_mises"):
                if "position" not in p:
                    raise PError("config", f"probe[{k}].position: probe {p.get('name')!r} needs a position")
                self.probes.append((p["name"], p["kind"], self.modal_at(_vec3(p["position"], f"probe[{k}].position"))))

    def local(self, p):
        d = p - self.origin
        if self.kind == "plate":
            return float(d @ self.u), float(d @ self.v)
        return float(d @ self.u), 0.0

    def modal_at(self, p):
        """Rows mapping modal coordinates to w, w_ss, w_tt, w_st at point p."""
        s, t = self.local(p)
        fx, dx, ddx = self.lx.at(s)
        if self.kind == "beam":
            return fx @ self.px, ddx @ self.px, None, None
        fy, dy, ddy = self.ly.at(t)
        k = lambda a, b: np.kron(a @ self.px, b @ self.py) @ self.psi  # noqa: E731
        return k(fx, fy), k(ddx, fy), k(fx, ddy), k(dx, dy)

    def von_mises(self, rows, q):
        if self.kind == "beam":
            return self.E * 0.5 * self.h * abs(float(rows[1] @ q))
        wss, wtt, wst = (float(r @ q) for r in rows[1:])
        z = 0.5 * self.h
        c = self.E * z / (1 - self.nu**2)
        sx, sy = -c * (wss + self.nu * wtt), -c * (wtt + self.nu * wss)
        txy = -self.E * z / (1 + self.nu) * wst
        return math.sqrt(max(sx * sx - sx * sy + sy * sy + 3 * txy * txy, 0.0))

    def nodal_von_mises(self, q):
        """Von Mises stress at each node: the mean of the values at that
        corner of its adjacent elements (as the Rust node)."""
        if self.kind == "beam":
            rows = self.lx.corner_rows(2)
            out = np.zeros(self.nu_e + 1)
            for i in range(self.nu_e + 1):
                vals = [self.E * 0.5 * self.h * abs(float(r @ self.px @ q)) for r in (rows[0][i], rows[1][i]) if r is not None]
                out[i] = sum(vals) / len(vals)
            return out
        c = (self.psi @ q).reshape(self.px.shape[1], self.py.shape[1])
        rx = [self.lx.corner_rows(k) for k in range(3)]
        ry = [self.ly.corner_rows(k) for k in range(3)]
        z = 0.5 * self.h
        cc = self.E * z / (1 - self.nu**2)
        out = np.zeros((self.nv_e + 1, self.nu_e + 1))
        for j in range(self.nv_e + 1):
            for i in range(self.nu_e + 1):
                vals = []
                for sx in (0, 1):
                    for sy in (0, 1):
                        if rx[0][sx][i] is None or ry[0][sy][j] is None:
                            continue
                        ev = lambda kx, ky: float(rx[kx][sx][i] @ self.px @ c @ (ry[ky][sy][j] @ self.py))  # noqa: E731
                        wss, wtt, wst = ev(2, 0), ev(0, 2), ev(1, 1)
                        sxx, syy = -cc * (wss + self.nu * wtt), -cc * (wtt + self.nu * wss)
                        txy = -self.E * z / (1 + self.nu) * wst
                        vals.append(math.sqrt(max(sxx * sxx - sxx * syy + syy * syy + 3 * txy * txy, 0.0)))
                out[j, i] = sum(vals) / len(vals)
        return out.reshape(-1)

    def scene_load(self, t):
        q = np.zeros(len(self.omega2))
        for vec, tf in self.loads:
            q += time_factor(tf, t) * vec
        return q


class StructureParticipant:
    def __init__(self, modes_per_direction):
        self.mpd = modes_per_direction
        self.m = None
        self.checkpoint = None

    def need(self):
        if self.m is None:
            raise PError("state", "not configured: call configure first")
        return self.m

    def configure(self, req):
        try:
            doc = tomllib.loads(req["scene"])
        except tomllib.TOMLDecodeError as e:
            raise PError("config", f"scene: {e}") from None
        if "structure" not in doc:
            raise PError("config", "scene: no [structure] section")
        self.m = m = Model(doc["structure"], doc.get("probe", []), self.mpd)
        nm = len(m.omega2)
        self.t = 0.0
        self.q, self.qd = np.zeros(nm), np.zeros(nm)
        self.qdd = m.scene_load(0.0)
        self.checkpoint = None
        return {
            "version": VERSION,
            "mesh": {
                "points": m.nodes.tolist(),
                "normals": [m.n.tolist()] * len(m.nodes),
                "areas": m.areas.tolist(),
            },
            "probes": [p[0] for p in m.probes],
            # The scene's step, also when Newmark is unconditionally stable
            # (PROTOCOL.md, ConfigureReply.dt_max): the coupler makes its
            # windows whole multiples of it, as with the Rust node.
            "dt_max": m.dt,
        }

    def state(self):
        return (self.t, self.q.copy(), self.qd.copy(), self.qdd.copy())

    def advance(self, req):
        m = self.need()
        t0, dt = float(req["t"]), float(req["dt"])
        if abs(t0 - self.t) > 1e-9 * max(abs(t0), 1.0):
            raise PError("state", f"advance from t = {t0} but the structure is at t = {self.t}")
        if not (math.isfinite(dt) and dt > 0):
            raise PError("config", f"advance: dt must be positive, got {dt}")
        fields = {f["name"]: f for f in req["fields"]}
        if "force" not in fields:
            raise PError("protocol", "advance needs the field `force` (3 per node)")
        f = fields["force"]
        if int(f["components"]) != 3:
            raise PError("protocol", f"field `force` must have 3 components, got {f['components']}")
        force = f64s_in(f["values"], "force.values")
        nn = len(m.nodes)
        if force.size != 3 * nn:
            raise PError("config", f"force field has {force.size} values; expected 3 per node for {nn} nodes")
        if not np.all(np.isfinite(force)):
            raise PError("numerical", "force field is not finite")
        fq = m.W.T @ (force.reshape(nn, 3) @ m.n)
        nsub = max(1, math.ceil(dt / m.dt - 1e-9))
        h = dt / nsub
        b, g = m.beta, m.gamma
        k, c = m.omega2, m.damp
        q, qd, qdd = self.q, self.qd, self.qdd
        for step in range(nsub):
            t1 = t0 + (step + 1) * h
            qp = q + h * qd + h * h * (0.5 - b) * qdd
            vp = qd + h * (1 - g) * qdd
            a1 = (fq + m.scene_load(t1) - c * vp - k * qp) / (1 + g * h * c + b * h * h * k)
            q, qd, qdd = qp + b * h * h * a1, vp + g * h * a1, a1
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise PError("numerical", f"the structure state is not finite at t = {t0 + dt}")
        self.q, self.qd, self.qdd = q, qd, qdd
        self.t = t0 + dt
        w, wd = m.W @ q, m.W @ qd
        return {
            "version": VERSION,
            "fields": [
                {"name": "displacement", "components": 3, "values": f64s_out(np.outer(w, m.n))},
                {"name": "velocity", "components": 3, "values": f64s_out(np.outer(wd, m.n))},
            ],
            "dt_next": float("inf"),
            "probes": self.probe_values(),
            "substeps": nsub,
            "stats": [
                ["kinetic_energy", float(0.5 * qd @ qd)],
                ["strain_energy", float(0.5 * q @ (k * q))],
            ],
        }

    def probe_values(self):
        m = self.m
        out = []
        for _, kind, rows in m.probes:
            out.append(float(rows[0] @ self.q) if kind == "displacement" else m.von_mises(rows, self.q))
        return out

    def snapshot(self):
        m = self.need()
        w = m.W @ self.q
        return {
            "version": VERSION,
            "t": self.t,
            "points": m.nodes.tolist(),
            "quads": m.quads,
            "scalars": [
                {"name": "displacement", "components": 3, "values": f64s_out(np.outer(w, m.n))},
                {"name": "von_mises", "components": 1, "values": f64s_out(m.nodal_von_mises(self.q))},
            ],
        }

    def save_state(self):
        self.need()
        cp = self.checkpoint
        blob = {
            "t": self.t,
            "q": f64s_out(self.q),
            "qd": f64s_out(self.qd),
            "qdd": f64s_out(self.qdd),
            "checkpoint": None
            if cp is None
            else {"t": cp[0], "q": f64s_out(cp[1]), "qd": f64s_out(cp[2]), "qdd": f64s_out(cp[3])},
        }
        return msgpack.packb(blob, use_bin_type=True)

    def load_state(self, data):
        m = self.need()
        try:
            blob = msgpack.unpackb(data, raw=False)
            parts = [f64s_in(blob[k], k) for k in ("q", "qd", "qdd")]
            t = float(blob["t"])
            cp = blob["checkpoint"]
            cpv = None if cp is None else (float(cp["t"]),) + tuple(f64s_in(cp[k], k) for k in ("q", "qd", "qdd"))
        except PError:
            raise
        except Exception as e:
            raise PError("protocol", f"load_state: undecodable state: {e}") from None
        nm = len(m.omega2)
        if any(p.size != nm for p in parts) or (cpv is not None and any(p.size != nm for p in cpv[1:])):
            raise PError("state", f"load_state: the state has another size than this model ({nm} modes)")
        self.t, (self.q, self.qd, self.qdd), self.checkpoint = t, parts, cpv

    def handle(self, verb, req):
        if verb == "hello":
            return {"version": VERSION, "role": ROLE, "name": NAME, "capabilities": CAPABILITIES}
        if verb == "configure":
            return self.configure(req)
        if verb == "write_checkpoint":
            self.need()
            self.checkpoint = self.state()
            return {"version": VERSION}
        if verb == "read_checkpoint":
            self.need()
            if self.checkpoint is None:
                raise PError("state", "read_checkpoint without write_checkpoint")
            t, q, qd, qdd = self.checkpoint
            self.t, self.q, self.qd, self.qdd = t, q.copy(), qd.copy(), qdd.copy()
            return {"version": VERSION}
        if verb == "advance":
            carried = carried_checkpoint(req)
            if carried:
                self.handle(carried, {})
            return self.advance(req)
        if verb == "snapshot":
            return self.snapshot()
        if verb == "save_state":
            return {"version": VERSION, "state": self.save_state()}
        if verb == "load_state":
            if not isinstance(req.get("state"), (bytes, bytearray)):
                raise PError("protocol", "malformed load_state request: `state` must be bin")
            self.load_state(req["state"])
            return {"version": VERSION}
        if verb == "finalize":
            return {"version": VERSION, "summary": [["t_end", float(getattr(self, "t", 0.0))]]}
        raise PError("protocol", f"unknown verb {verb!r}")


# Optional features (PROTOCOL.md): `checkpoint_in_advance` takes the
# checkpoint call inside `advance` (its optional `checkpoint` field).
CAPABILITIES = ["checkpoint", "save_state", "snapshot", "checkpoint_in_advance"]


def carried_checkpoint(req):
    """The checkpoint verb an `advance` carries (`write_checkpoint`,
    `read_checkpoint`) or None."""
    op = req.get("checkpoint")
    if op is None:
        return None
    if op not in ("write", "read"):
        raise PError("protocol", f"malformed advance request: `checkpoint` must be \"write\" or \"read\", got {op!r}")
    return f"{op}_checkpoint"


REQUIRED = {
    "hello": ["from"],
    "configure": ["scene", "threads"],
    "advance": ["window", "iteration", "t", "dt", "fields"],
    "load_state": ["state"],
}


def dispatch(p, verb, payload):
    """Return (reply bytes, finalized)."""
    try:
        try:
            req = msgpack.unpackb(payload, raw=False)
        except Exception as e:
            raise PError("protocol", f"malformed {verb} request: not MessagePack ({e})") from None
        if not isinstance(req, dict):
            raise PError("protocol", f"malformed {verb} request: not a MessagePack map")
        if "version" not in req:
            raise PError("protocol", f"malformed {verb} request: no `version` field")
        if req["version"] != VERSION:
            raise PError(
                "protocol",
                f"protocol version mismatch: the {verb} request has version {req['version']}, "
                f"this side speaks version {VERSION}",
            )
        missing = [k for k in REQUIRED.get(verb, []) if k not in req]
        if missing:
            raise PError("protocol", f"malformed {verb} request: missing field(s) {missing}")
        body = p.handle(verb, req)
        return ok(body), verb == "finalize"
    except PError as e:
        return err(e.kind, e.message), False
    except Exception as e:  # the participant keeps serving
        return err("internal", f"the structure participant failed in {verb}: {type(e).__name__}: {e}"), False


def zenoh_config(args):
    conf = zenoh.Config.from_file(args.zenoh_config) if args.zenoh_config else zenoh.Config()
    if not args.zenoh_config:
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("listen/endpoints", "[]")
        if not args.connect and not args.listen:
            args.connect = ["tcp/127.0.0.1:7447"]
    if args.mode:
        conf.insert_json5("mode", f'"{args.mode}"')
    if args.listen:
        conf.insert_json5("listen/endpoints", "[" + ",".join(f'"{e}"' for e in args.listen) + "]")
    if args.connect:
        conf.insert_json5("connect/endpoints", "[" + ",".join(f'"{e}"' for e in args.connect) + "]")
    return conf


def add_bus_args(ap):
    """The run id and Zenoh options every external node takes."""
    ap.add_argument("--run", required=True, help="run id (key chunk fsi/<run>/...)")
    ap.add_argument("--zenoh-config", help="zenoh JSON5 config file")
    ap.add_argument("--connect", action="append", default=[], help="endpoint to connect to (repeatable)")
    ap.add_argument("--listen", action="append", default=[], help="endpoint to listen on (repeatable)")
    ap.add_argument("--mode", choices=["peer", "client"], help="zenoh mode")
    ap.add_argument("--exit-with-coupler", action="store_true",
                    help="stop when the coupler's token fsi/<run>/coupler/alive, once seen, drops")


def check_run_id(name, run):
    """None for a valid run id, else the message (1-128 of A-Z a-z 0-9 - _ .)."""
    if run and len(run) <= 128 and all(ch.isascii() and (ch.isalnum() or ch in "-_.") for ch in run):
        return None
    return f"{name}: invalid run id {run!r}: 1-128 characters from A-Z a-z 0-9 - _ ."


def serve(args, participant, name, banner=""):
    """Serve `participant` under fsi/<run>/structure/<verb> until `finalize`,
    SIGTERM, Ctrl-C or (with --exit-with-coupler) the coupler's token
    dropping. Returns the exit code."""
    run = args.run
    session = zenoh.open(zenoh_config(args))
    inbox = queue.Queue()
    queryables = [
        session.declare_queryable(f"fsi/{run}/{ROLE}/{verb}", (lambda q, v=verb: inbox.put((v, q))), complete=True)
        for verb in VERBS
    ]
    token = session.liveliness().declare_token(f"fsi/{run}/{ROLE}/alive")
    print(f"{name}: serving fsi/{run}/{ROLE}{banner}", file=sys.stderr, flush=True)

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    watch = None
    if args.exit_with_coupler:
        seen = []

        def on_coupler(sample):
            if sample.kind == zenoh.SampleKind.PUT:
                seen.append(1)
            elif seen:
                print(f"{name}: the coupler left, stopping", file=sys.stderr, flush=True)
                stop.append(1)

        watch = session.liveliness().declare_subscriber(f"fsi/{run}/coupler/alive", on_coupler, history=True)
    code = 0
    try:
        while not stop:
            try:
                verb, query = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply, finalized = dispatch(participant, verb, payload)
            query.reply(query.key_expr, reply)
            query.drop()
            if finalized:
                time.sleep(0.1)  # let the reply leave before the session closes
                break
    except KeyboardInterrupt:
        code = 130
    if watch is not None:
        watch.undeclare()
    token.undeclare()
    for q in queryables:
        q.undeclare()
    session.close()
    return code


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_args(ap)
    ap.add_argument("--modes-per-direction", type=int, default=16, help="plate: 1D modes per direction in the Ritz basis")
    args = ap.parse_args(argv)
    bad = check_run_id("structure_node.py", args.run)
    if bad:
        print(bad, file=sys.stderr)
        return 2
    return serve(args, StructureParticipant(args.modes_per_direction), "structure_node.py")


if __name__ == "__main__":
    sys.exit(main())
