"""Self-test of structure_node.py's mechanics (no Zenoh traffic):
python3 -m unittest deploy/external/test_structure_node.py

Reference values are closed forms: simply supported beam, point load at
mid-span, P L^3 / (48 E I); its first frequency (pi/L)^2 sqrt(EI / rho A);
simply supported square plate, central point load, 0.01160 P a^2 / D
(Timoshenko & Woinowsky-Krieger, table 23) and first frequency
2 pi^2 / a^2 sqrt(D / rho h)."""

import importlib.util
import math
import pathlib
import unittest

import msgpack
import numpy as np

_spec = importlib.util.spec_from_file_location("structure_node", pathlib.Path(__file__).with_name("structure_node.py"))
sn = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sn)

SS = "simply_supported"


class Mechanics(unittest.TestCase):
    def test_beam_static_and_first_frequency(self):
        L, E, h, rho, b = 2.0, 2e11, 0.02, 7800.0, 0.1
        m = sn.Model(dict(kind="beam", size=[L], elements=[20], thickness=h, density=rho, youngs_modulus=E,
                          width=b, dt=1e-3, edges=dict(u_min=SS, u_max=SS)), [], 16)
        EI = E * b * h**3 / 12
        w = m.W @ (m.W[10] * 100.0 / m.omega2)
        self.assertLess(abs(w[10] / (100.0 * L**3 / (48 * EI)) - 1), 1e-6)
        w1 = (math.pi / L) ** 2 * math.sqrt(EI / (rho * b * h))
        self.assertLess(abs(math.sqrt(m.omega2[0]) / w1 - 1), 1e-4)

    def test_beam_nodal_stress_is_the_bending_stress(self):
        # static mid-span load P: M(x) = P x / 2 left of the middle; the FE
        # solution is exact (w is cubic per element), so at x = L/4
        # sigma = M (h/2) / I with I = b h^3 / 12
        L, E, h, rho, b, P = 2.0, 2e11, 0.02, 7800.0, 0.1, 100.0
        m = sn.Model(dict(kind="beam", size=[L], elements=[20], thickness=h, density=rho, youngs_modulus=E,
                          width=b, dt=1e-3, edges=dict(u_min=SS, u_max=SS)), [], 16)
        q = m.W[10] * P / m.omega2
        vm = m.nodal_von_mises(q)
        sigma = (P * (L / 4) / 2) * (h / 2) / (b * h**3 / 12)
        self.assertLess(abs(vm[5] / sigma - 1), 1e-6)

    def test_plate_static_and_first_frequency(self):
        a, h, E, nu, rho = 1.0, 0.01, 2e11, 0.3, 7800.0
        m = sn.Model(dict(kind="plate", size=[a, a], elements=[10, 10], thickness=h, density=rho, youngs_modulus=E,
                          poisson_ratio=nu, dt=1e-3, edges=dict(u_min=SS, u_max=SS, v_min=SS, v_max=SS)), [], 16)
        c = 5 + 5 * 11
        w = m.W @ (m.W[c] / m.omega2)
        self.assertLess(abs(w[c] * m.D / a**2 / 0.01160 - 1), 1e-2)
        w11 = 2 * math.pi**2 / a**2 * math.sqrt(m.D / (rho * h))
        self.assertLess(abs(math.sqrt(m.omega2[0]) / w11 - 1), 1e-3)
        vm = m.nodal_von_mises(m.W[c] / m.omega2)
        self.assertEqual(vm.shape, (121,))
        self.assertTrue(np.all(np.isfinite(vm)))
        self.assertEqual(vm.argmax(), c)  # the stress peaks under the load


class Protocol(unittest.TestCase):
    def call(self, p, verb, body):
        reply, _ = sn.dispatch(p, verb, msgpack.packb(body))
        return msgpack.unpackb(reply, raw=False)

    def test_version_mismatch_names_both(self):
        r = self.call(sn.StructureParticipant(4), "hello", {"version": 7, "from": "t"})
        self.assertFalse(r["ok"])
        self.assertEqual(r["error"]["kind"], "protocol")
        self.assertIn("version 7", r["error"]["message"])
        self.assertIn("version 1", r["error"]["message"])

    def test_garbage_and_order(self):
        p = sn.StructureParticipant(4)
        reply, _ = sn.dispatch(p, "advance", b"\xc1 not msgpack")
        self.assertEqual(msgpack.unpackb(reply)["error"]["kind"], "protocol")
        r = self.call(p, "write_checkpoint", {"version": 1})
        self.assertEqual(r["error"]["kind"], "state")
        r = self.call(p, "configure", {"version": 1, "scene": "[structure]\nkind = 'disc'\n", "threads": 1})
        self.assertEqual(r["error"]["kind"], "config")

    def test_checkpoint_carried_by_advance(self):
        """`advance` with `checkpoint` = write / read acts as the separate
        call before it: a repeat from a carried read equals the first pass."""
        p = sn.StructureParticipant(4)
        self.assertIn("checkpoint_in_advance", self.call(p, "hello", {"version": 1, "from": "t"})["body"]["capabilities"])
        scene = ("[structure]\nkind = 'beam'\norigin = [0.0, 0.0, 0.0]\naxis_u = [1.0, 0.0, 0.0]\nsize = [2.0]\n"
                 "elements = [8]\nthickness = 0.02\ndensity = 7800.0\nyoungs_modulus = 2e11\nwidth = 0.1\n"
                 "dt = 1e-3\n[structure.edges]\nu_min = 'clamped'\nu_max = 'clamped'\n")
        r = self.call(p, "configure", {"version": 1, "scene": scene, "threads": 1})
        self.assertTrue(r["ok"], r)
        n = len(r["body"]["mesh"]["points"])
        force = [0.0, 50.0, 0.0] * n

        def advance(op, it):
            body = {"version": 1, "window": 0, "iteration": it, "t": 0.0, "dt": 1e-3,
                    "fields": [{"name": "force", "components": 3, "values": force}]}
            if op:
                body["checkpoint"] = op
            return self.call(p, "advance", body)

        first = advance("write", 0)
        self.assertTrue(first["ok"], first)
        again = advance("read", 1)
        self.assertTrue(again["ok"], again)
        self.assertEqual(first["body"]["fields"], again["body"]["fields"])
        # Without the carried read the node is at the window's end, not at t = 0.
        self.assertEqual(advance(None, 2)["error"]["kind"], "state")
        bad = advance("later", 2)
        self.assertEqual(bad["error"]["kind"], "protocol")
        self.assertIn("`checkpoint`", bad["error"]["message"])


if __name__ == "__main__":
    unittest.main()
