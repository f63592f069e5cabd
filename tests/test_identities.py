"""Physical identities of the derived dynamics, run over every bundled model.

Exact (SymPy, modulo sin^2 + cos^2 = 1):
* D is symmetric;
* h_ijk equals the Christoffel symbols of the first kind of D,
  ``c_ijk = (dd_kj/dq_i + dd_ki/dq_j - dd_ij/dq_k) / 2`` (Lagrange gives what
  Newton-Euler gives; Spong, Hutchinson and Vidyasagar 2006, eq. 7.59);
* ``dD/dt - 2C`` is skew-symmetric, ``C_kj = sum_i h_ijk qd_i`` (ibid., 7.3.3);
* ``g = dP/dq`` with ``P = -sum_i m_i g0 . p_ci(q)`` (ibid., 7.62);
* eq. (1) assembled from D, h and g is the Newton-Euler tau.
Numeric: D is positive definite at seeded random states.
"""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from sdt_sym import derive, load_model
from sdt_sym.symbolic.dynamics import trig_normal_form
from sdt_sym.symbolic.kinematics import exact, forward_kinematics
from conftest import MODELS, derived, numeric, states

# exact identities on the 7-DoF arm are thorough but slow; the others cover the same code
EXACT = [m for m in MODELS if m != "arm7"] + [pytest.param("arm7", marks=pytest.mark.slow)]


def is_zero(e, q):
    return trig_normal_form(e, q) == 0


@pytest.mark.parametrize("name", MODELS)
def test_mass_matrix_symmetric_positive_definite(name):
    d = derived(name)
    assert d.mass_matrix == d.mass_matrix.T
    D = numeric(name)["D"]
    for q in states(d.n, 200)[0]:
        assert np.linalg.eigvalsh(D(q))[0] > 0


@pytest.mark.parametrize("name", EXACT)
def test_h_equals_christoffel_symbols(name):
    d = derived(name)
    D, q, n = d.mass_matrix, d.q, d.n
    dD = [D.diff(x) for x in q]
    for k in range(n):
        for i in range(n):
            for j in range(i, n):
                c = (dD[i][k, j] + dD[j][k, i] - dD[k][i, j]) / 2
                assert is_zero(d.coriolis_coefficients[i, j, k] - c, q), (i, j, k)
                assert d.coriolis_coefficients[i, j, k] == d.coriolis_coefficients[j, i, k]


@pytest.mark.parametrize("name", EXACT)
def test_Ddot_minus_2C_is_skew(name):
    d = derived(name)
    Ddot = sum((d.mass_matrix.diff(x) * v for x, v in zip(d.q, d.qd)), sp.zeros(d.n, d.n))
    N = Ddot - 2 * d.coriolis_matrix()
    for a in range(d.n):
        for b in range(a, d.n):
            assert is_zero(N[a, b] + N[b, a], d.q), (a, b)


@pytest.mark.parametrize("name", MODELS)
def test_gravity_is_gradient_of_potential(name):
    d = derived(name)
    m = d.model
    frames = forward_kinematics(m, d.q)
    g0 = sp.Matrix([exact(x) for x in m.gravity])
    P = 0
    for j, T in zip(m.joints, frames):
        pc = T.apply(sp.Matrix([exact(x) for x in j.link.com]))
        P -= exact(j.link.mass) * g0.dot(pc)
    for k in range(d.n):
        assert is_zero(d.gravity_torques[k] - sp.diff(P, d.q[k]), d.q), k


@pytest.mark.parametrize("name", EXACT)
def test_equation_1_assembles_to_newton_euler_tau(name):
    d = derived(name)
    lhs = d.mass_matrix * d.qdd + d.velocity_terms + d.gravity_torques
    for k in range(d.n):
        assert is_zero(lhs[k] - d.tau[k], d.q), k


@pytest.mark.parametrize("name", EXACT)
def test_nested_velocity_terms_equal_the_h_quadratic_form(name):
    d = derived(name)
    for k in range(d.n):
        assert is_zero(d.velocity_terms_ne[k] - d.velocity_terms[k], d.q), k


@pytest.mark.parametrize("name", ["planar_2r", "sdt", "puma560"])
def test_symbolic_inertia_is_linear_and_matches_numeric(name):
    m = load_model(name)
    ds = derive(m, symbolic_inertia=True, closed_form=True)
    assert len(ds.parameters) == 10 * m.n
    values = {}
    for j in m.joints:
        mass, c, I = j.link.mass, j.link.com, np.array(j.link.inertia)
        mc = [mass * x for x in c]
        I_o = I + mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        vals = [mass, *mc, I_o[0, 0], I_o[1, 1], I_o[2, 2], I_o[0, 1], I_o[0, 2], I_o[1, 2]]
        names = ["m", "mx", "my", "mz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"]
        for nm, v in zip(names, vals):
            values[sp.Symbol(f"{nm}_{j.name}", real=True)] = v
    # linear: every second derivative in the parameters vanishes
    for k in range(m.n):
        for p in ds.parameters[:10]:
            assert sp.diff(ds.tau[k], p, 2) == 0
    f_sym = sp.lambdify([list(ds.q), list(ds.qd), list(ds.qdd), list(values)], ds.tau, "numpy", cse=True)
    f_num = numeric(name)["tau"]
    for q, qd, qdd in zip(*states(m.n, 30, seed=5)):
        a = np.ravel(f_sym(q, qd, qdd, list(values.values())))
        b = np.ravel(f_num(q, qd, qdd))
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(b)))
