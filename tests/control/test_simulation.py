"""The compiled closed-loop engine, the paper's experiments and `sdt-gen simulate`.

* LTI plant against the analytic responses of eq. (6) to a step and a ramp
  (textbook second-order closed forms, critically damped, overdamped, underdamped);
* the two-mass structural mode against python-control's exact (matrix-exponential)
  response of the same linear system;
* the compiled engine against plain, slow reference integrations written here in
  numpy from the documented equations (and against ``oracle.simulate_nonlinear_reference``);
* the engine's options: keyword-only, enums for the feedforward and the plant, whose C
  values the library carries and the loader checks; another plant as a capsule;
* the paper's findings, asserted from simulated numbers;
* bad scenarios, motions, options and states: one-line errors, exit 2, nothing written.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from helpers import run_cli
from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime.build import compiler
from sdt_sym.control.closedloop import _Reference, run_scenario, run_scenarios, structural_study, summary
from sdt_sym.runtime.engine import SimOptions, SimulationError, engine_for
from sdt_sym.report.document import findings
from oracle import ControllerConfig, controller_step, rk4 as _rk4, simulate_nonlinear_reference
from sdt_sym.model.options import Feedforward, Plant
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.control.tuning import tune

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")
N = 4


@pytest.fixture(scope="module")
def setup():
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    prog = load_motion("typical", m.joint_names)
    traj = sample(prog, m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    return m, dyn, prog, traj, rows


@pytest.fixture(scope="module")
def engine(setup):
    return engine_for(setup[1])


def _ramp(v: np.ndarray, duration: float, period: float = 1e-3) -> _Reference:
    t = np.arange(int(round(duration / period)) + 1) * period
    return _Reference(t, t[:, None] * v, np.tile(v, (len(t), 1)), np.zeros((len(t), len(v))))


def _poles(J, kd, kp):
    return np.roots([J, kd, kp]).astype(complex)


def step_response(t, J, kp, kd, numerator_kd: float):
    """y(t) of (numerator_kd s + K_P) / (J s^2 + K_D s + K_P) to a unit step, by residues.

    numerator_kd = K_D is W(s) of eq. (6), the PD acting on the error's derivative too;
    0 is the same loop when the step's derivative is not fed (the planner's qd_ref = 0)."""
    disc = kd * kd - 4 * kp * J
    if abs(disc) <= 1e-9 * kd * kd:                                   # critically damped: double pole -w
        w = math.sqrt(kp / J)
        c = numerator_kd / J                                          # = 2 w for W(s)
        return 1 - np.exp(-w * t) * (1 + w * t) + c * t * np.exp(-w * t)
    p1, p2 = _poles(J, kd, kp)
    y = 1 + sum((numerator_kd * p + kp) / (J * p * (p - q)) * np.exp(p * t) for p, q in ((p1, p2), (p2, p1)))
    return y.real


def ramp_error(t, J, kp, kd, v):
    """e(t) = v t - y(t) for a ramp of slope v from rest: E(s) = v J / (J s^2 + K_D s + K_P)."""
    disc = kd * kd - 4 * kp * J
    if abs(disc) <= 1e-9 * kd * kd:
        w = math.sqrt(kp / J)
        return v * t * np.exp(-w * t)
    p1, p2 = _poles(J, kd, kp)
    return (v * sum(np.exp(p * t) / (p - q) for p, q in ((p1, p2), (p2, p1)))).real


@pytest.mark.parametrize("which", ["jmax", "jmin", "four"])
def test_lti_step_and_ramp_match_eq6_closed_forms_ref(engine, setup, which):
    """At J_eff,max the loop is critically damped, at J_eff,min overdamped; at 4 J_eff,max
    (outside the tuning, zeta = 1/2) underdamped.  RK4 at 1 ms against the exact responses."""
    m, dyn, prog, traj, rows = setup
    kp = np.array([r.kp for r in rows])
    kd = np.array([r.kd for r in rows])
    J = {"jmax": [r.jeff_max for r in rows], "jmin": [r.jeff_min for r in rows],
         "four": [4 * r.jeff_max for r in rows]}[which]
    opt = SimOptions(plant=Plant.LTI, load=False, jeff=tuple(J))
    zero = np.zeros((5, N))
    h = 1e-3
    step = _Reference.step(N, h, 1.0, 1e-3)
    plain = engine.run(step, kp, kd, Feedforward.NONE, opt, state=zero)
    # W(s)'s step: the derivative of the error carries an impulse K_D h, which gives the
    # plant the initial rate K_D h / J; from there on the law is the same.
    kick = zero.copy()
    kick[1] = kick[3] = kd * h / np.array(J)
    run = engine.run(step, kp, kd, Feedforward.NONE, opt, state=kick)
    v = np.array([0.3, -0.2, 0.5, 1.0])
    ramp = engine.run(_ramp(v, 1.0), kp, kd, Feedforward.NONE, opt, state=zero)
    fine = engine.run(step, kp, kd, Feedforward.NONE, dataclasses.replace(opt, substeps=4), state=kick)
    for k in range(N):
        # RK4 at 1 ms with |h lambda| <= 0.07: global error below 1e-7 of the step, and
        # falling with the fourth power of the step size (4 substeps: 256 times)
        y = h * step_response(run.t, J[k], kp[k], kd[k], kd[k])
        dev1 = np.max(np.abs(h - run.error[:, k] - y))
        dev4 = np.max(np.abs(h - fine.error[:, k] - y))
        assert dev1 < 1e-7 * h and dev4 < dev1 / 100, (dev1, dev4)
        y0 = h * step_response(run.t, J[k], kp[k], kd[k], 0.0)
        np.testing.assert_allclose(h - plain.error[:, k], y0, rtol=0, atol=1e-7 * h)
        e = ramp_error(ramp.t, J[k], kp[k], kd[k], v[k])
        assert np.max(np.abs(e)) > 1e-4 * abs(v[k])               # a real transient to match
        np.testing.assert_allclose(ramp.error[:, k], e, rtol=0, atol=1e-7 * np.max(np.abs(e)))
    y_plain = h - plain.error
    if which == "four":                                           # underdamped: it overshoots
        assert np.all(np.max(y_plain, axis=0) > 1.05 * h)
    else:                                                         # zeta >= 1: it never does
        assert np.all(np.max(y_plain, axis=0) <= h * (1 + 1e-12))


def test_two_mass_mode_matches_python_control(engine, setup):
    """The structural mode's plant against python-control's exact response of the same
    linear closed loop, inputs interpolated linearly between the samples."""
    import control

    m, dyn, prog, traj, rows = setup
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jmax = np.array([r_.jeff_max for r_ in rows])
    kp, kd = 4 * np.array([r_.kp for r_ in rows]), 2 * np.array([r_.kd for r_ in rows])   # omega_n = omega_r
    wr, zeta, phi = m.lowest_natural_frequency, 0.02, 0.5
    ref = traj                                                    # the whole motion: every joint moves
    run = engine.run(ref, kp, kd, Feedforward.NONE, SimOptions(plant=Plant.LTI, load=False, jeff=tuple(jmax), omega_s=wr,
                                                                zeta_s=zeta, phi=phi))
    for k in range(N):
        j1, j2 = phi * jmax[k], (1 - phi) * jmax[k]
        st = j2 * wr**2
        c = 2 * zeta * math.sqrt(st * j2)
        A = np.array([[0, 1, 0, 0], [-(st + kp[k]) / j1, -(c + kd[k]) / j1, st / j1, c / j1], [0, 0, 0, 1],
                      [st / j2, c / j2, -st / j2, -c / j2]])
        B = np.array([[0, 0], [kp[k] / j1, kd[k] / j1], [0, 0], [0, 0]])
        sys_ = control.ss(A, B, np.array([[0, 0, 1.0, 0]]), 0)
        u = np.vstack([r[k] * ref.q[:, k], r[k] * ref.qd[:, k]])       # motor side
        x0 = [r[k] * ref.q[0, k], r[k] * ref.qd[0, k]] * 2
        resp = control.forced_response(sys_, ref.t - ref.t[0], u, X0=x0)
        y = np.asarray(resp.outputs).ravel()[1:] / r[k]
        scale = np.max(np.abs(ref.q[1:, k] - y))
        assert scale > 1e-6
        np.testing.assert_allclose(ref.q[1:, k] - run.error[:, k], y, rtol=0, atol=1e-6 * scale)


def slow_lti(dyn, ref, kp, kd, ff, jeff, A, wd, r):
    """Eq. (5) per joint, continuous PD on the linearly interpolated reference, T^_L held."""
    x = np.concatenate([ref.q[0], ref.qd[0]])
    err = []
    for i in range(len(ref.t) - 1):
        t0, T = ref.t[i], ref.t[i + 1] - ref.t[i]
        tl = dyn.load_torque(ref.q[i], ref.qd[i], ref.qdd[i])
        ffv = tl * (ff >= 1) + (dyn.effective_inertia(ref.q[i]) * r * ref.qdd[i] if ff == 2 else 0)

        def f(t, x):
            a = (t - t0) / T
            qr = ref.q[i] + a * (ref.q[i + 1] - ref.q[i])
            qdr = ref.qd[i] + a * (ref.qd[i + 1] - ref.qd[i])
            u = kp * r * (qr - x[:N]) + kd * r * (qdr - x[N:]) + ffv
            return np.concatenate([x[N:], (u - tl * (1 + A * math.sin(wd * t))) / (jeff * r)])
        x = _rk4(f, t0, x, T)
        err.append(ref.q[i + 1] - x[:N])
    return np.array(err)


def slow_nonlinear(m, dyn, ref, cfg, s, A, wd, counts, plant=None):
    """The coupled chain, masses times s, discrete controller (held torque), encoder counts;
    ``plant(q, qd, tau_m)``, if given, is another model's motor forward dynamics instead."""
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jm = np.array([j.actuator.rotor_inertia for j in m.joints])
    B = np.array([j.actuator.viscous_friction for j in m.joints])
    x = np.concatenate([ref.q[0], ref.qd[0]])
    prev = None
    err, taus = [], []
    for i in range(len(ref.t) - 1):
        t0, T = ref.t[i], ref.t[i + 1] - ref.t[i]
        q, qd = x[:N], x[N:]
        if counts:
            lsb = 2 * math.pi / (counts * r)
            q = np.floor(q / lsb + 0.5) * lsb
            qd = np.zeros(N) if prev is None else (q - prev) / T
            prev = q
        u, _ = controller_step(cfg, ref.q[i], ref.qd[i], ref.qdd[i], q, qd, dyn.load_torque, dyn.effective_inertia)
        tl = dyn.load_torque(ref.q[i], ref.qd[i], ref.qdd[i])

        def f(t, x):
            if plant is not None:
                return np.concatenate([x[N:], plant(x[:N], x[N:], u - A * math.sin(wd * t) * tl)])
            M = s * dyn.mass_matrix(x[:N]) + np.diag(jm * r**2)
            b = r * (u - A * math.sin(wd * t) * tl) - s * dyn.inverse_dynamics(x[:N], x[N:], np.zeros(N)) \
                - B * r**2 * x[N:]
            return np.concatenate([x[N:], np.linalg.solve(M, b)])
        x = _rk4(f, t0, x, T)
        err.append(ref.q[i + 1] - x[:N])
        taus.append(u)
    return np.array(err), np.array(taus)


@pytest.mark.parametrize("ff", list(Feedforward))
def test_engine_against_slow_reference_lti_ref(engine, setup, ff):
    m, dyn, prog, traj, rows = setup
    kp, kd = np.array([r.kp for r in rows]), np.array([r.kd for r in rows])
    jeff = np.array([r.jeff_max for r in rows])
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    i0 = int(np.argmax(np.abs(traj.qdd[:, 1]) > 0.5 * np.abs(traj.qdd[:, 1]).max()))   # a busy stretch
    ref = dataclasses.replace(traj, t=traj.t[i0:i0 + 600], q=traj.q[i0:i0 + 600], qd=traj.qd[i0:i0 + 600],
                              qdd=traj.qdd[i0:i0 + 600])
    run = engine.run(ref, kp, kd, ff, SimOptions(plant=Plant.LTI, jeff=tuple(jeff), amplitude=0.125, omega_d=100.0))
    want = slow_lti(dyn, ref, kp, kd, ff, jeff, 0.125, 100.0, r)
    assert np.max(np.abs(want)) > 1e-7                            # a real error to match
    np.testing.assert_allclose(run.error, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", [dict(s=1.0, A=0.0, counts=0, ff=1), dict(s=1.1, A=0.125, counts=0, ff=1),
                                  dict(s=0.9, A=0.05, counts=2**18, ff=2), dict(s=1.0, A=0.0, counts=2**16, ff=0)])
def test_engine_against_slow_reference_nonlinear_ref(engine, setup, case):
    m, dyn, prog, traj, rows = setup
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    K = 500
    i0 = int(np.argmax(np.abs(traj.qdd[:, 0]) > 0.5 * np.abs(traj.qdd[:, 0]).max()))
    ref = dataclasses.replace(traj, t=traj.t[i0:i0 + K], q=traj.q[i0:i0 + K], qd=traj.qd[i0:i0 + K],
                              qdd=traj.qdd[i0:i0 + K])
    cfg = ControllerConfig.for_model(m, kp, kd, case["ff"])
    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, amplitude=case["A"], omega_d=100.0, saturation=True,
                     counts_per_rev=case["counts"])
    if case["s"] == 1.0:
        run = engine.run(ref, kp, kd, Feedforward(case["ff"]), opt)
    else:       # masses and inertias times s: the parametric plant with the model's parameters times s
        from sdt_sym.control.sweep_plant import parametric_plant

        plant, params = parametric_plant(m)
        with plant.lock:
            plant.set_parameters(case["s"] * params)
            run = engine.run(ref, kp, kd, Feedforward(case["ff"]), dataclasses.replace(opt, plant_model=plant))
    err, tau = slow_nonlinear(m, dyn, ref, cfg, case["s"], case["A"], 100.0, case["counts"])
    np.testing.assert_allclose(run.error, err, rtol=0, atol=1e-11)
    np.testing.assert_allclose(run.tau_motor, tau, rtol=1e-9, atol=1e-6)


@pytest.mark.slow
def test_engine_matches_the_python_reference_over_the_whole_motion(engine, setup):
    """The same as the generated SIL: discrete controller, nonlinear plant, saturation."""
    m, dyn, prog, traj, rows = setup
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    for ff in (Feedforward.NONE, Feedforward.LOAD_TORQUE):
        ref = simulate_nonlinear_reference(dyn, traj, ControllerConfig.for_model(m, kp, kd, ff))
        run = engine.run(traj, kp, kd, ff, SimOptions(plant=Plant.NONLINEAR, continuous=False, saturation=True),
                         chunk=7000)
        np.testing.assert_allclose(run.error, ref.error, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(run.saturation, ref.saturation)


@pytest.fixture(scope="module")
def lti_results(setup):
    m, dyn, prog, traj, rows = setup
    return {r.name: r for r in run_scenarios(m, dyn, prog, plant="lti")}


def test_paper_findings_from_simulated_numbers(lti_results, setup):
    """Slow motion: CTC about as good as PD, and in some periods worse (the paper's Fig. 7);
    faster motions: CTC's advantage grows (Fig. 8).  On acc_x50 the error is the J_eff qdd
    part that the paper's T^_L leaves out: the inverse-dynamics feedforward removes it."""
    f = findings(lti_results)
    nom, vel, acc = f["nominal"], f["vel_x20"], f["acc_x50"]
    assert all(abs(x - 1) < 0.10 for x in nom["ratio_max"])
    assert all(w > 0 for w in nom["ctc_worse_share"])              # "in some segments slightly larger"
    assert all(v > n for v, n in zip(vel["ratio_max"], nom["ratio_max"]))
    assert max(vel["ratio_max"]) > 1.4 and np.mean(vel["ratio_max"]) > 1.25
    assert all(x >= 0.99 for x in acc["ratio_max"])                # CTC is never clearly worse
    assert all(x > 5 for s in f.values() for x in s["full_ratio_max"])
    # Fig. 6: PD at J_eff,min tracks no worse than at J_eff,max (stiffer loop, same gains)
    for res in lti_results.values():
        assert np.all(res.runs["pd_jmin"].max_abs_error <= res.runs["pd"].max_abs_error * (1 + 1e-9))


def test_gains_are_recomputed_per_scenario(lti_results, setup):
    m, dyn, prog, traj, rows = setup
    wr = m.lowest_natural_frequency
    for name, res in lti_results.items():
        tr = sample(prog, m.joint_names, name)
        jmax = dyn.effective_inertia(tr.q).max(axis=0)
        np.testing.assert_allclose([t.jeff_max for t in res.tuning], jmax, rtol=1e-15)
        np.testing.assert_allclose(res.kp, jmax * wr**2 / 4, rtol=1e-14)
        np.testing.assert_allclose(res.kd, 2 * np.sqrt(np.array(res.kp) * jmax), rtol=1e-14)


def test_nonlinear_plant_close_to_lti_on_the_slow_motion_and_saturates_on_fast(setup, lti_results):
    m, dyn, prog, traj, rows = setup
    nl = {r.name: r for r in run_scenarios(m, dyn, prog, ("nominal", "acc_x50"), plant="nonlinear")}
    ratio = nl["nominal"].runs["pd"].max_abs_error / lti_results["nominal"].runs["pd"].max_abs_error
    assert np.all(np.abs(ratio - 1) < 0.15)
    assert not np.any(nl["nominal"].runs["pd"].saturation)
    sat = nl["acc_x50"].runs["pd"].saturation
    assert np.count_nonzero(sat & 1) > 100                        # the planetary drive's 37 N m rating
    assert np.all(np.abs(nl["acc_x50"].runs["pd"].tau_motor) <= np.array([j.actuator.rated_torque
                                                                           for j in m.joints]) + 1e-12)


def test_structural_mode_rule(setup):
    """omega_n = omega_r / 2 damps the structural pole best of the studied ratios; breaking
    the rule rings: overshoot and settling grow with omega_n / omega_r."""
    m, dyn, prog, traj, rows = setup
    study = structural_study(m, dyn, prog, ratios=(0.25, 0.5, 1.0, 2.0))
    by = {r["ratio"]: r for r in study}
    assert min(by[0.5]["min_damping"]) == max(min(r["min_damping"]) for r in study)
    assert max(by[0.5]["step_overshoot"]) < 0.01
    assert max(by[1.0]["step_overshoot"]) > 0.2 and max(by[2.0]["step_overshoot"]) > max(by[1.0]["step_overshoot"])
    assert max(by[2.0]["settling_time"]) > 3 * max(by[0.5]["settling_time"])


NONLINEAR = SimOptions(plant=Plant.NONLINEAR, continuous=False)


def test_bad_input_is_one_line(engine, setup):
    m, dyn, prog, traj, rows = setup
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    bad = dataclasses.replace(traj, q=traj.q.copy())
    bad.q[1234, 2] = np.nan
    with pytest.raises(SimulationError, match=r"sdt: bad input .* at t = 1\.2340 s \(sample 1234\)"):
        engine.run(bad, kp, kd, Feedforward.NONE, NONLINEAR)
    with pytest.raises(SimulationError, match="diverged at t = "):       # gains far past the sampling limit
        engine.run(traj, np.array(kp) * 1e4, np.array(kd) * 1e4, Feedforward.NONE, NONLINEAR)
    with pytest.raises(SimulationError, match="encoder quantisation needs the discrete controller"):
        engine.run(traj, kp, kd, Feedforward.NONE, SimOptions(plant=Plant.LTI, jeff=(1.0,) * N, counts_per_rev=4096))
    with pytest.raises(SimulationError, match="LTI plant needs 4 positive effective inertias"):
        engine.run(traj, kp, kd, Feedforward.NONE, SimOptions(plant=Plant.LTI, jeff=(1.0, 2.0)))
    for bad_ff in (3, True, "ctc", 1.0):
        with pytest.raises(SimulationError, match="feedforward must be a Feedforward"):
            engine.run(traj, kp, kd, bad_ff, NONLINEAR)
    with pytest.raises(SimulationError, match="plant must be a Plant"):
        engine.run(traj, kp, kd, Feedforward.NONE, SimOptions(plant="nonlinear", continuous=False))
    with pytest.raises(TypeError):                                        # keyword-only
        SimOptions(Plant.NONLINEAR, False)


@pytest.mark.slow
def test_cli_simulate_writes_csv_plots_and_json(setup, tmp_path, lti_results):
    m = setup[0]
    proc = run_cli(["simulate", "--scenario", "nominal", "vel_x20", "--out", "out", "--json", "s.json", "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "s.json").read_text())
    assert list(doc["scenarios"]) == ["nominal", "vel_x20"]
    want = summary([lti_results["nominal"], lti_results["vel_x20"]], m)
    for name in ("nominal", "vel_x20"):
        got, ref = doc["scenarios"][name], want["scenarios"][name]
        assert (got["A"], got["omega_d"]) == (ref["A"], ref["omega_d"])
        assert got["gains"] == ref["gains"]
        for key in ("pd", "ctc"):
            assert got[key]["max_abs_error"] == ref[key]["max_abs_error"]
            assert got[key]["rms_error"] == ref[key]["rms_error"]
        data = np.loadtxt(tmp_path / "out" / f"{name}.csv", delimiter=",", skiprows=1)
        header = (tmp_path / "out" / f"{name}.csv").read_text().splitlines()[0].split(",")
        res = lti_results[name]
        assert data.shape[0] == len(res.traj.t) - 1
        cols = [header.index(f"e_ctc_{j}_rad") for j in m.joint_names]
        np.testing.assert_allclose(data[:, cols], res.runs["ctc"].error, rtol=1e-9, atol=1e-15)
        cols = [header.index(f"ctc_tau_m_{j}_Nm") for j in m.joint_names]
        np.testing.assert_allclose(data[:, cols], res.runs["ctc"].tau_motor, rtol=1e-9, atol=1e-12)
        assert header[0] == "t_s" and header[1:1 + m.n] == [f"q_ref_{j}_rad" for j in m.joint_names]
        assert np.array_equal(data[:, header.index("saturation_mask_ctc")], res.runs["ctc"].saturation)
        for png in ("tracking", "errors_pd_ctc", "errors_jmax_jmin"):
            assert (tmp_path / "out" / f"{name}_{png}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "PD" in proc.stdout and "CTC (T^_L)" in proc.stdout


@pytest.mark.parametrize("args, message", [
    (["--scenario", "fast"], "scenario 'fast' is not one of nominal, vel_x20, acc_x50"),
    (["--motion", "nosuch"], "nosuch"),
    (["--mass-scale", "1.1"], "apply to the nonlinear plant"),
    (["--plant", "nonlinear", "--mass-scale", "-1"], "--mass-scale must be positive"),
    (["--substeps", "0"], "--substeps must be >= 1"),
])
def test_cli_simulate_bad_input(tmp_path, args, message):
    proc = run_cli(["simulate", *args, "--out", "out", "--json", "s.json"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "s.json").exists()


def test_cli_simulate_broken_motion_file(tmp_path):
    (tmp_path / "m.toml").write_text('name = "m"\nperiod = 0.001\n[[move]]\njoint = "yaw"\ntarget = "x"\n')
    proc = run_cli(["simulate", "--motion", "m.toml", "--out", "out"], tmp_path)
    assert proc.returncode == 2
    assert "m.toml" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_payload_model_matches_pinocchio_and_the_parallel_axis_theorem_ref(setup):
    """with_payload against first principles (inertia about the link origin is additive)
    and its generated dynamics against Pinocchio built from the same numbers."""
    pin = pytest.importorskip("pinocchio")
    from sdt_sym.model.robot import with_payload
    from references import pinocchio_model
    from sdt_sym.control.generated import dynamics_for

    m = setup[0]
    p = np.array([0.05, 0.1, -0.02])
    pm = with_payload(m, "pitch", 25.0, p)
    a, b = m.joints[3].link, pm.joints[3].link

    def about_origin(mass, c, ic):
        c = np.asarray(c)
        return np.asarray(ic) + mass * (c @ c * np.eye(3) - np.outer(c, c))

    assert b.mass == a.mass + 25.0
    np.testing.assert_allclose(b.mass * np.asarray(b.com), a.mass * np.asarray(a.com) + 25.0 * p, rtol=1e-14)
    np.testing.assert_allclose(about_origin(b.mass, b.com, b.inertia),
                               about_origin(a.mass, a.com, a.inertia) + about_origin(25.0, p, np.zeros((3, 3))),
                               rtol=1e-13, atol=1e-10)
    assert pm.name == "sdt_payload" and pm.sha256 != m.sha256 and pm.joints[:3] == m.joints[:3]
    dyn = dynamics_for(pm)
    model_p = pinocchio_model(pm)
    data = model_p.createData()
    rng = np.random.default_rng(7)
    for _ in range(20):
        q, qd, qdd = rng.uniform(-2, 2, (3, N))
        np.testing.assert_allclose(dyn.inverse_dynamics(q, qd, qdd), pin.rnea(model_p, data, q, qd, qdd),
                                   rtol=1e-9, atol=1e-9)


def test_engine_with_another_models_plant_against_slow_reference_ref(engine, setup):
    from sdt_sym.model.robot import with_payload
    from sdt_sym.control.generated import dynamics_for

    m, dyn, prog, traj, rows = setup
    pdyn = dynamics_for(with_payload(m, "pitch", 25.0, (0.0, 0.1, 0.0)))
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    K = 400
    i0 = int(np.argmax(np.abs(traj.qdd[:, 3]) > 0.5 * np.abs(traj.qdd[:, 3]).max()))
    ref = dataclasses.replace(traj, t=traj.t[i0:i0 + K], q=traj.q[i0:i0 + K], qd=traj.qd[i0:i0 + K],
                              qdd=traj.qdd[i0:i0 + K])
    ctc = Feedforward.LOAD_TORQUE
    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, amplitude=0.125, omega_d=100.0)
    run = engine.run(ref, kp, kd, ctc, dataclasses.replace(opt, plant_model=engine_for(pdyn)))
    cfg = dataclasses.replace(ControllerConfig.for_model(m, kp, kd, 1), rated_torque=np.zeros(N))
    # the controller (and T^_L of the load error) from the nominal model, the plant from the payload's
    err, _ = slow_nonlinear(m, dyn, ref, cfg, 1.0, 0.125, 100.0, 0, plant=pdyn.motor_forward_dynamics)
    np.testing.assert_allclose(run.error, err, rtol=0, atol=1e-11)
    nominal = engine.run(ref, kp, kd, ctc, opt)
    assert np.max(np.abs(nominal.error[:, 3] - run.error[:, 3])) > 1e-6      # the payload shows
    with pytest.raises(SimulationError, match="either a plant model or a mass scale"):
        run_scenario(m, dyn, prog, "nominal", plant=Plant.NONLINEAR, mass_scale=1.1, plant_model=pdyn)
    with pytest.raises(SimulationError, match="a plant model applies to the nonlinear plant only"):
        engine.run(ref, kp, kd, ctc, SimOptions(plant=Plant.LTI, jeff=(1.0,) * N, plant_model=engine_for(pdyn)))


def test_cli_plant_model_must_share_the_joints(tmp_path):
    proc = run_cli(["simulate", "--plant", "nonlinear", "--plant-model", "puma560", "--out", "out"], tmp_path)
    assert proc.returncode == 2 and "differ from" in proc.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


def _simulate_here(args, tmp_path, monkeypatch, capsys):
    """`sdt-gen simulate ARGS` in this process (the engine already built), in ``tmp_path``."""
    from sdt_sym.cli import main as cli_main

    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    rc = cli_main(["simulate", *args, "--json", "s.json", "-q"])
    out = capsys.readouterr()
    return rc, out.out, out.err, json.loads((tmp_path / "s.json").read_text())["scenarios"]


def test_cli_simulate_warns_when_the_lti_plant_asks_more_than_the_ratings(setup, lti_results, tmp_path,
                                                                           monkeypatch, capsys):
    """acc_x50 on the LTI plant: every joint whose peak motor torque in the simulated runs
    passes the model's rating is warned about on one line, and only those."""
    m = setup[0]
    rc, out, err, docs = _simulate_here(["--scenario", "acc_x50"], tmp_path, monkeypatch, capsys)
    assert rc == 0, err
    doc, res = docs["acc_x50"], lti_results["acc_x50"]
    keys = ("pd", "pd_jmin", "ctc", "ctc_full")
    warned = [ln for ln in err.splitlines() if "above its rating" in ln]
    over = []
    for k, j in enumerate(m.joints):
        peak = max(float(np.abs(res.runs[key].tau_motor[:, k]).max()) for key in keys)
        rating = j.actuator.rated_torque
        margin = min(doc[key]["torque_margin"][k] for key in keys)
        assert margin == pytest.approx(1 - peak / rating, rel=1e-12), j.name
        lines = [ln for ln in warned if f"joint '{j.name}'" in ln]
        if peak > rating:
            over.append(j.name)
            runs = ", ".join(lab for key, lab in (("pd", "PD"), ("pd_jmin", "PD at J_eff,min"), ("ctc", "CTC (T^_L)"),
                                                  ("ctc_full", "CTC (inverse dynamics)"))
                             if np.abs(res.runs[key].tau_motor[:, k]).max() > rating)
            assert lines == [f"sdt-gen: warning: acc_x50: joint '{j.name}': peak motor torque {peak:.4g} N m above "
                             f"its rating {rating:.4g} N m ({runs})"]
        else:
            assert lines == [] and margin > 0
    assert len(over) >= 2 and len(warned) == len(over)       # the paper's acc_x50 motion is beyond the motors
    # the report's LTI paragraph for the same runs quotes the same lines
    from sdt_sym.report.document import _torque_sentence

    sentence = _torque_sentence(res, m)
    assert [ln.removeprefix("sdt-gen: warning: ") for ln in warned] == \
        [ln for ln in sentence.split(": ", 1)[1].split(". The LTI")[0].split("; ")]
    assert [x["joint"] for x in doc["torque_exceeded"]] == over
    row = next(ln for ln in out.splitlines() if "torque margin [%]" in ln)
    cells = row.split("]", 1)[1].split("(")[0].split()
    assert [float(c) for c in cells] == [round(100 * min(doc[key]["torque_margin"][k] for key in keys), 1)
                                         for k in range(m.n)]


def test_cli_simulate_names_a_saturated_loop_that_does_not_settle(tmp_path, monkeypatch, capsys):
    """10 % more mass on vel_x20: the planetary drive (37 N m) saturates for most of the
    motion and the arm is still far from its target after the reference stops; the
    same command at the nominal masses holds the motion and says nothing of the kind."""
    rc, out, err, docs = _simulate_here(["--plant", "nonlinear", "--mass-scale", "1.1", "--scenario", "vel_x20"],
                                        tmp_path, monkeypatch, capsys)
    assert rc == 0, err
    doc = docs["vel_x20"]
    for key, label in (("pd", "PD"), ("ctc", "CTC (T^_L)"), ("ctc_full", "CTC (inverse dynamics)")):
        run = doc[key]
        assert run["saturated_share"][0] > 0.5 and not run["settled"]
        assert run["error_after_hold"][0] > 0.1 and run["error_at_stop"][0] > 0.1    # rad: far from the target
        lines = [ln for ln in err.splitlines() if ln.startswith(f"sdt-gen: warning: vel_x20: {label}: ")]
        assert any(f"joint 'planetary' saturated in {100 * run['saturated_share'][0]:.0f} % of the periods" in ln
                   for ln in lines)
        assert any("joint 'planetary' error" in ln and "after the reference stops" in ln for ln in lines)
        assert run["problems"] == [ln.split(f"{label}: ", 1)[1] for ln in lines]
    assert out.count("NOT SETTLED") == 3
    rc, out, err, docs = _simulate_here(["--plant", "nonlinear", "--scenario", "nominal"], tmp_path, monkeypatch,
                                        capsys)
    assert rc == 0 and err == "" and "NOT SETTLED" not in out
    doc = docs["nominal"]
    assert all(doc[key]["settled"] and doc[key]["problems"] == [] for key in ("pd", "ctc", "ctc_full"))
    assert all(0 < x < 1 for x in doc["pd"]["torque_margin"])


def test_hold_continues_the_run_from_its_final_state(engine, setup):
    """The hold after a motion is the same closed loop run on: a motion cut in two and
    run as motion + hold from the first part's state gives the uncut run's errors."""
    m, dyn, prog, traj, rows = setup
    from sdt_sym.control.closedloop import _Reference, check_run

    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, saturation=True)
    cut = len(traj.t) - 1
    run = engine.run(traj, kp, kd, Feedforward.LOAD_TORQUE, opt)
    held = _Reference.hold(traj, 0.5)
    ext = _Reference(np.concatenate([traj.t, held.t[1:]]), np.concatenate([traj.q, held.q[1:]]),
                     np.concatenate([traj.qd, held.qd[1:]]), np.concatenate([traj.qdd, held.qdd[1:]]))
    whole = engine.run(ext, kp, kd, Feedforward.LOAD_TORQUE, opt)
    hold = engine.run(held, kp, kd, Feedforward.LOAD_TORQUE, opt, state=run.state)
    np.testing.assert_allclose(hold.error, whole.error[cut:], rtol=0, atol=1e-12)
    c = check_run(run, hold, m, 0.5)
    assert c.settled and c.problems == [] and c.error_after_hold == list(np.abs(whole.error[-1]))


def test_the_library_carries_the_python_enums_and_the_loader_checks_them(setup):
    """One source: the header's C enums are rendered from sdt_sym.model.options, the
    library reports the values it was compiled with, and a library whose values
    differ from Python's is refused at load."""
    import types
    from pathlib import Path

    from sdt_sym.runtime.loader import GeneratedCodeError, _check_extension

    dyn = setup[1]
    ext = dyn.extension
    assert ext.FEEDFORWARD == {"NONE": 0, "LOAD_TORQUE": 1, "INVERSE_DYNAMICS": 2}
    assert ext.PLANT == {"LTI": 0, "NONLINEAR": 1}
    controller_h = (dyn.directory / "sdt_controller.h").read_text()
    sim_h = (dyn.directory / "sdt_sim.h").read_text()
    assert all(f"SDT_FF_{m.name} = {m.value}" in controller_h for m in Feedforward)
    assert all(f"SDT_PLANT_{m.name} = {m.value}" in sim_h for m in Plant)
    _check_extension(ext, Path("x.so"), "sdt")                       # the real library passes
    swapped = types.SimpleNamespace(FEEDFORWARD={"NONE": 0, "LOAD_TORQUE": 2, "INVERSE_DYNAMICS": 1},
                                    PLANT=ext.PLANT, DOF=ext.DOF, PLANT_CAPSULE=ext.PLANT_CAPSULE)
    with pytest.raises(GeneratedCodeError, match="rerun `sdt-gen --model sdt`"):
        _check_extension(swapped, Path("x.so"), "sdt")
    other_dof = types.SimpleNamespace(FEEDFORWARD=ext.FEEDFORWARD, PLANT=ext.PLANT, DOF=ext.DOF,
                                      PLANT_CAPSULE="sdt_sym.plant_fn.dof5")
    with pytest.raises(GeneratedCodeError):
        _check_extension(other_dof, Path("x.so"), "sdt")


def test_another_plant_is_a_capsule_the_library_checks(engine, setup):
    """Only a capsule of the plant type with this model's joint count reaches the C:
    another capsule, or a bare address, is refused before the loop starts."""
    import datetime
    import types

    m, dyn, prog, traj, rows = setup
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    short = _Reference(traj.t[:50], traj.q[:50], traj.qd[:50], traj.qdd[:50])
    own = types.SimpleNamespace(name="same", n=N, joint_names=m.joint_names, plant_capsule=engine.plant_capsule)
    a = engine.run(short, kp, kd, Feedforward.NONE, dataclasses.replace(NONLINEAR, plant_model=own))
    b = engine.run(short, kp, kd, Feedforward.NONE, NONLINEAR)
    np.testing.assert_array_equal(a.error, b.error)                 # its own plant through the capsule
    for bad in (datetime.datetime_CAPI, 140000000000, "sdt_motor_forward_dynamics"):
        fake = types.SimpleNamespace(name="fake", n=N, joint_names=m.joint_names, plant_capsule=bad)
        with pytest.raises(TypeError, match='capsule "sdt_sym.plant_fn.dof4"'):
            engine.run(short, kp, kd, Feedforward.NONE, dataclasses.replace(NONLINEAR, plant_model=fake))


def test_the_engine_binding_checks_every_array(engine, setup):
    """The extension's simulate parses and checks its arrays itself (Python mirrors no
    struct): a short output, a wrong dtype or a read-only state is refused."""
    m, dyn, prog, traj, rows = setup
    K = 20
    t, q = traj.t[:K].copy(), traj.q[:K].copy()
    state = np.vstack([q[0], q[0] * 0, q[0], q[0] * 0, np.full(N, np.nan)])
    kw = dict(kp=[1.0] * N, kd=[1.0] * N, feedforward=0, saturation=False, plant=1, continuous=0, substeps=1, load=1,
              jeff=None, amplitude=0.0, omega_d=0.0, counts_per_rev=0.0, omega_s=0.0, zeta_s=0.0, phi=0.5,
              plant_model=None, start=0, stop=K - 1)
    good = [t, q, q * 0, q * 0, state, np.empty((K - 1, N)), np.empty((K - 1, N)), np.zeros(K - 1, np.intc)]
    assert engine._module.simulate(*good, **kw) == (0, K - 1)
    for i, bad in [(5, np.empty((K - 2, N))), (7, np.zeros(K - 1, np.int64)), (1, q[:, :3].copy()),
                   (4, state[:4].copy())]:
        args = list(good)
        args[i] = bad
        with pytest.raises(ValueError, match="must hold"):
            engine._module.simulate(*args, **kw)
    ro = state.copy()
    ro.flags.writeable = False
    with pytest.raises(TypeError, match="writable"):
        engine._module.simulate(*good[:4], ro, *good[5:], **kw)
    with pytest.raises(ValueError, match="start < stop"):
        engine._module.simulate(*good, **dict(kw, stop=K))
