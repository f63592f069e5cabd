"""The symbolic dynamics against independent numeric implementations.

* Pinocchio (``pip install pin``), built from the same model file, at 200 seeded
  random states per bundled model: tau, D, g and h to 1e-9 relative.
* Corke's Robotics Toolbox: its own PUMA 560 (``roboticstoolbox.models.DH.Puma560``,
  motors and friction removed) against our ``puma560.toml``.
* The numpy RNEA oracle of :mod:`sdt_sym.references` against Pinocchio.
"""
from __future__ import annotations

import numpy as np
import pytest

from sdt_sym import load_model
from sdt_sym.references import numpy_rnea, pinocchio_model
from conftest import MODELS, assert_rel, numeric, states

pin = pytest.importorskip("pinocchio")
N_STATES = 200


def pin_h(pm, data, q):
    """h_ijk by polarising Pinocchio's velocity terms b(v) = rnea(q, v, 0) - g(q)."""
    n = pm.nv
    z = np.zeros(n)
    g = pin.rnea(pm, data, q, z, z)
    eye = np.eye(n)
    b = [pin.rnea(pm, data, q, eye[i], z) - g for i in range(n)]
    h = np.zeros((n, n, n))
    for i in range(n):
        h[i, i] = b[i]
        for j in range(i + 1, n):
            h[i, j] = h[j, i] = 0.5 * (pin.rnea(pm, data, q, eye[i] + eye[j], z) - g - b[i] - b[j])
    return h


@pytest.mark.parametrize("name", MODELS)
def test_against_pinocchio_ref(name):
    m = load_model(name)
    f = numeric(name)
    pm = pinocchio_model(m)
    data = pm.createData()
    n = m.n
    for q, qd, qdd in zip(*states(n, N_STATES)):
        tau = pin.rnea(pm, data, q, qd, qdd)
        assert_rel(np.ravel(f["tau"](q, qd, qdd)), tau, what=f"{name} tau")
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert_rel(f["D"](q), M, what=f"{name} D")
        assert_rel(np.ravel(f["g"](q)), pin.computeGeneralizedGravity(pm, data, q), what=f"{name} g",
                   floor=np.max(np.abs(tau)))
        assert_rel(np.reshape(f["h"](q), (n, n, n)), pin_h(pm, data, q), what=f"{name} h")


@pytest.mark.parametrize("name", MODELS)
def test_numpy_oracle_against_pinocchio_ref(name):
    m = load_model(name)
    pm = pinocchio_model(m)
    data = pm.createData()
    for q, qd, qdd in zip(*states(m.n, 50, seed=7)):
        assert_rel(numpy_rnea(m, q, qd, qdd), pin.rnea(pm, data, q, qd, qdd), rel=1e-12, what=name)


def test_puma560_against_corke_toolbox_ref():
    rtb = pytest.importorskip("roboticstoolbox")
    robot = rtb.models.DH.Puma560().nofriction(coulomb=True, viscous=True)
    for link in robot.links:          # the toolbox adds Jm G^2 qdd; compare the links alone
        link.Jm = 0.0
    ours = load_model("puma560")
    # the file transcribes the toolbox's published parameters
    for j, link in zip(ours.joints, robot.links):
        assert (j.a, j.d, j.alpha.value, j.link.mass) == pytest.approx((link.a, link.d, link.alpha, link.m), abs=1e-12)
        np.testing.assert_allclose(j.link.com, link.r, atol=1e-12)
        np.testing.assert_allclose(np.array(j.link.inertia), link.I, atol=1e-12)
    f = numeric("puma560")
    for q, qd, qdd in zip(*states(6, N_STATES, seed=3)):
        assert_rel(np.ravel(f["tau"](q, qd, qdd)), robot.rne(q, qd, qdd), what="tau")
        assert_rel(f["D"](q), robot.inertia(q), what="D")
        assert_rel(np.ravel(f["g"](q)), robot.gravload(q), what="g")
        C = robot.coriolis(q, qd)
        vel = np.ravel(f["tau"](q, qd, np.zeros(6))) - np.ravel(f["g"](q))
        assert_rel(vel, C @ qd, what="C qd")


def test_non_quarter_angles_ref(tmp_path):
    """Twists and offsets that are not multiples of pi/2 stay exact (C_k, S_k symbols)."""
    text = """
name = "skew"
convention = "modified"
gravity = [0.0, -3.0, -9.81]
[[joint]]
name = "a"
a = 0.0
alpha = 0.3
d = 0.2
offset = "pi/3"
[joint.link]
mass = 2.0
com = [0.1, -0.05, 0.2]
inertia = { xx = 0.3, yy = 0.25, zz = 0.1, xy = 0.01, xz = -0.02, yz = 0.015 }
[[joint]]
name = "b"
a = 0.4
alpha = "-pi/6"
d = 0.1
[joint.link]
mass = 1.2
com = [0.2, 0.03, -0.01]
inertia = { xx = 0.05, yy = 0.08, zz = 0.07, xy = -0.004 }
[[joint]]
name = "c"
a = 0.3
alpha = "2*pi/3"
d = 0.0
offset = 0.7
[joint.link]
mass = 0.7
com = [0.0, 0.1, 0.05]
inertia = { xx = 0.02, yy = 0.02, zz = 0.01 }
"""
    path = tmp_path / "skew.toml"
    path.write_text(text)
    import sympy as sp

    from sdt_sym import derive

    m = load_model(path)
    d = derive(m, closed_form=True)
    assert d.mass_matrix.free_symbols <= set(d.q)
    tau = sp.lambdify([list(d.q), list(d.qd), list(d.qdd)], d.tau, "numpy", cse=True)
    D = sp.lambdify([list(d.q)], d.mass_matrix, "numpy", cse=True)
    pm = pinocchio_model(m)
    data = pm.createData()
    for q, qd, qdd in zip(*states(3, 50, seed=11)):
        assert_rel(np.ravel(tau(q, qd, qdd)), pin.rnea(pm, data, q, qd, qdd), what="tau")
        M = pin.crba(pm, data, q)
        assert_rel(D(q), np.triu(M) + np.triu(M, 1).T, what="D")
