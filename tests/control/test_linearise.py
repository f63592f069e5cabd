"""Linear models of the motor-side plant (control/linearise.py).

The continuous model against central differences of the nonlinear plant
(``motor_forward_dynamics``, the compiled C), the discrete one against the zero-order
hold computed independently (the matrix exponential of the augmented matrix, Franklin,
Powell and Workman, Digital Control of Dynamic Systems, sec. 4.3.3), the closed
loop's feedback against differences of the generated controller (``controller_step``),
and the per-joint comparison against the paper's loop (6) on a decoupled chain.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from helpers import assert_rel, chain_dict
from sdt_sym import load_dynamics, load_model
from sdt_sym.control.linearise import compare_with_per_joint, linearise, operating_torque
from sdt_sym.control.tuning import closed_loop_check, tune
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.runtime.loader import extension_for


@pytest.fixture(scope="module")
def sdt():
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    return m, dyn, traj, np.array([r.kp for r in rows]), np.array([r.kd for r in rows])


def _sorted(poles):
    """Poles in a fixed order that rounding cannot swap: by imaginary part, then real part, rounded."""
    p = np.asarray(poles, dtype=complex)
    return p[np.lexsort((np.round(p.real, 6), np.round(p.imag, 6)))]


def _central(f, x, h):
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h[j] if np.ndim(h) else h
        cols.append((f(x + e) - f(x - e)) / (2 * e[j]))
    return np.array(cols).T


def test_continuous_model_is_the_plants_differences_along_the_trajectory(sdt):
    m, dyn, traj, kp, kd = sdt
    n = m.n
    for i in (0, len(traj.t) // 3, len(traj.t) // 2):
        q, qd, qdd = traj.q[i], traj.qd[i], traj.qdd[i]
        lin = linearise(m, dyn, q, qd, qdd)
        # the operating torque gives the trajectory's acceleration in the plant
        assert_rel(dyn.motor_forward_dynamics(q, qd, lin.tau_m), qdd, 1e-9, "qdd at tau_m*", floor=1.0)
        x0 = np.concatenate([q, qd])

        def f(x):
            return np.concatenate([x[n:], dyn.motor_forward_dynamics(x[:n], x[n:], lin.tau_m)])
        assert_rel(lin.A, _central(f, x0, 1e-5), 1e-7, "A")
        scale = np.maximum(np.abs(lin.tau_m), 1.0)
        Bd = _central(lambda u: np.concatenate([np.zeros(n), dyn.motor_forward_dynamics(q, qd, u)]), lin.tau_m,
                      1e-4 * scale)
        assert_rel(lin.B, Bd, 1e-7, "B")
        assert np.asarray(lin.plant.A).shape == (2 * n, 2 * n) and lin.plant.ninputs == n
        assert lin.plant.input_labels == [f"tau_m_{j}" for j in m.joint_names]


def test_discrete_models_are_the_zero_order_hold_and_the_controller_is_the_generated_one(sdt):
    m, dyn, traj, kp, kd = sdt
    n = m.n
    i = len(traj.t) // 3
    T = traj.period
    lin = linearise(m, dyn, traj.q[i], traj.qd[i], traj.qdd[i], period=T, kp=kp, kd=kd)
    big = np.zeros((3 * n, 3 * n))
    big[:2 * n, :2 * n], big[:2 * n, 2 * n:] = lin.A, lin.B
    E = scipy.linalg.expm(big * T)
    Ad, Bd = E[:2 * n, :2 * n], E[:2 * n, 2 * n:]
    assert lin.plant_discrete.dt == T
    assert_rel(np.asarray(lin.plant_discrete.A), Ad, 1e-12, "A_d")
    assert_rel(np.asarray(lin.plant_discrete.B), Bd, 1e-12, "B_d")
    # the feedback is the generated controller's: -d tau_m / d (q, qd) by differences of controller_step
    _, lib = extension_for(dyn)
    q_r, qd_r, qdd_r = traj.q[i], traj.qd[i], traj.qdd[i]

    def law(x):
        rc, out, _ = lib.controller_step(q_r, qd_r, qdd_r, np.ascontiguousarray(x[:n]), np.ascontiguousarray(x[n:]),
                                         kp=kp, kd=kd, feedforward=1)
        assert rc == 0
        return out
    K = -_central(law, np.concatenate([q_r, qd_r]), 1e-6)
    assert_rel(lin.K, K, 1e-7, "K")
    assert_rel(np.asarray(lin.closed.A), lin.A - lin.B @ K, 1e-9, "A_cl")
    assert_rel(np.asarray(lin.closed_discrete.A), Ad - Bd @ K, 1e-9, "A_d,cl")
    assert lin.closed.input_labels[:n] == [f"q_r_{j}" for j in m.joint_names]


def test_a_decoupled_chain_has_the_papers_per_joint_poles(tmp_path):
    # Two prismatic joints along orthogonal axes (x then y): D is constant and diagonal,
    # no gravity, no friction, so the coupled loop is exactly two loops (6).
    doc = chain_dict(2, 3, "standard", prismatic=(0, 1))
    doc["gravity"] = [0.0, 0.0, 0.0]
    for j in doc["joint"]:
        j.update(a=0.0, d=0.0, alpha=0.0, theta=0.0)
        j["actuator"]["viscous_friction"] = 0.0
    doc["joint"][0]["alpha"] = "pi/2"
    from sdt_sym.codegen.emit import render, write_output
    from sdt_sym.model.robot import parse_model

    model = parse_model(doc, source="decoupled.toml", sha256="decoupled-prismatic-2")
    write_output(render(model), tmp_path / "gen")
    dyn = load_dynamics(tmp_path / "gen", backend="casadi")           # no compile: the serialized functions
    M = dyn.mass_matrix(np.zeros(2))
    assert abs(M[0, 1]) < 1e-12 * M[0, 0]
    jeff = dyn.effective_inertia(np.zeros(2))
    # K_P of eq. (8) at omega_r = 40 rad/s, K_D for zeta = 0.5 (distinct poles, well conditioned)
    kp = jeff * 400.0
    kd = np.sqrt(kp * jeff)
    lin = linearise(model, dyn, np.zeros(2), np.zeros(2), np.zeros(2), period=1e-3, kp=kp, kd=kd)
    cmp = compare_with_per_joint(model, dyn, lin, kp, kd)
    want = _sorted([p for k in range(2) for p in closed_loop_check(kp[k], kd[k], jeff[k]).poles])
    got = _sorted([p for p, _, _ in cmp["coupled"]])
    assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want)), (got, want)
    assert_rel(np.array([w for w, _ in cmp["per_joint"]]), np.full(2, 20.0), 1e-12, "omega_n = omega_r / 2")
    assert_rel(np.array(cmp["natural_frequencies"]), np.full(2, 20.0), 1e-12, "coupled natural frequencies")
    assert cmp["coupling"] < 1e-12 and cmp["spectral_radius"] < 1.0


def test_the_sdts_coupled_loop_differs_from_the_per_joint_design(sdt):
    m, dyn, traj, kp, kd = sdt
    lin = linearise(m, dyn, traj.q[0], traj.qd[0], traj.qdd[0], period=traj.period, kp=kp, kd=kd)
    cmp = compare_with_per_joint(m, dyn, lin, kp, kd)
    assert len(cmp["coupled"]) == 2 * m.n and len(cmp["per_joint"]) == m.n
    # eigenvalues of the assembled matrix, independently
    ev = _sorted(np.linalg.eigvals(np.asarray(lin.A) - np.asarray(lin.B) @ lin.K))
    got = _sorted([p for p, _, _ in cmp["coupled"]])
    assert np.max(np.abs(got - ev)) <= 1e-9 * np.max(np.abs(ev)), (got, ev)
    assert cmp["spectral_radius"] < 1.0                              # the discrete loop is stable at 1 ms
    # natural frequencies from D, the rotors and dtau/dq (inverse_dynamics_derivatives, not the plant's)
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jm = np.array([j.actuator.rotor_inertia for j in m.joints])
    Dm = dyn.mass_matrix(traj.q[0]) + np.diag(jm * r ** 2)
    stiff = np.diag(kp * r ** 2) + dyn.inverse_dynamics_derivatives(traj.q[0], traj.qd[0], traj.qdd[0])[0]
    want = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(Dm, stiff)).real))
    assert_rel(np.array(cmp["natural_frequencies"]), want, 1e-9, "natural frequencies")
    assert all(w > 0 and 0 < z for _, w, z in cmp["coupled"])


def test_bad_points_and_gains_are_refused(sdt):
    m, dyn, traj, kp, kd = sdt
    z = np.zeros(m.n)
    for args, kw, text in (((z[:-1], z, z), {}, "q must have shape"), ((z, z * np.nan, z), {}, "qd is not finite"),
                           ((z, z, z), {"period": 0.0}, "period must be a positive"),
                           ((z, z, z), {"kp": kp}, "give both kp and kd"),
                           ((z, z, z), {"kp": kp[:2], "kd": kd}, "kp must be 4 finite numbers")):
        with pytest.raises(ValueError, match=text):
            linearise(m, dyn, *args, **kw)
    assert_rel(operating_torque(m, dyn, z, z, z), dyn.gravity_torques(z) / np.array(
        [j.actuator.gear_ratio for j in m.joints]), 1e-12, "tau_m at rest", floor=1.0)
