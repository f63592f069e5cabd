"""Identification (sdt_sym/control/identify.py, ``sdt-gen identify``): the fit on torques that
Pinocchio computes for a hidden model, the log reader's one-line errors, the written model file.

The data: the planar 2R arm with other masses, centres of mass, a rotor inertia and a viscous
friction (the "truth", never given to the fit) on a Fourier motion; its joint torques from
Pinocchio's RNEA (``tests/references.py``, independent of the generated regressor) plus the drive
terms of the plant's equation (``(D + diag(J_m r^2)) qdd + ... + diag(B r^2) qd = r tau_m``), plus
seeded white noise of a stated level.  The fit is given the bundled model file, whose masses are the
prior of the consistent fit.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import sys

import numpy as np
import pytest

import references
from sdt_sym.cli import main
from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.identify import (IdentificationError, LogData, consistency_problems, full_parameters, identify,
                                      log_csv, pseudo_inertia, read_log)
from sdt_sym.model.robot import load_model, resolve_model_path

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

MODEL_FILE = resolve_model_path("planar_2r")[0]


def _truth(model):
    """The hidden model: masses x1.3 and x0.8, centres of mass moved off the links' lines, a rotor
    and viscous friction on the elbow (a planar chain's only visible drive terms there)."""
    j1, j2 = model.joints
    l1 = dataclasses.replace(j1.link, mass=2.6, com=(-0.55, 0.03, 0.0))
    l2 = dataclasses.replace(j2.link, mass=1.2, com=(-0.35, -0.02, 0.01))
    a2 = dataclasses.replace(j2.actuator, rotor_inertia=0.05, viscous_friction=0.3)
    a1 = dataclasses.replace(j1.actuator, viscous_friction=0.5)
    return dataclasses.replace(model, joints=(dataclasses.replace(j1, link=l1, actuator=a1),
                                              dataclasses.replace(j2, link=l2, actuator=a2)))


def _motion(n, duration=12.0, period=0.002, seed=4):
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / period)) + 1) * period
    q, qd, qdd = (np.zeros((len(t), n)) for _ in range(3))
    for k in range(n):
        for l in range(1, 6):
            a, b = rng.standard_normal(2) * 1.5 / l
            w = 2 * math.pi * 0.2 * l
            s, c = np.sin(w * t), np.cos(w * t)
            q[:, k] += a / w * s - b / w * c
            qd[:, k] += a * c + b * s
            qdd[:, k] += -a * w * s + b * w * c
    return t, q, qd, qdd


def _torques(model, q, qd, qdd):
    """Joint torques by Pinocchio's RNEA plus the drive terms (an independent computation)."""
    import pinocchio as pin

    pm = references.pinocchio_model(model)
    data = pm.createData()
    tau = np.array([pin.rnea(pm, data, q[i], qd[i], qdd[i]) for i in range(len(q))])
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    b = np.array([j.actuator.viscous_friction for j in model.joints])
    return tau + r * r * jm * qdd + r * r * b * qd


SIGMA = np.array([0.05, 0.02])          # N m, joint side: the injected noise's standard deviation


@pytest.fixture(scope="module")
def case():
    model = load_model("planar_2r")
    truth = _truth(model)
    t, q, qd, qdd = _motion(model.n)
    tau = _torques(truth, q, qd, qdd)
    noisy = tau + np.random.default_rng(9).standard_normal(tau.shape) * SIGMA
    return dict(model=model, truth=truth, t=t, q=q, qd=qd, qdd=qdd, tau=tau, noisy=noisy, dyn=dynamics_for(model))


def _fit(case, **kw):
    log = LogData("synthetic", case["t"], case["q"], case["qd"], case["qdd"], case["noisy"], False)
    return identify(case["model"], log, cutoff=0, dyn=case["dyn"], **kw)


def test_least_squares_recover_the_hidden_base_parameters_within_their_standard_deviations(case):
    res = _fit(case)
    beta_true = res.base.matrix @ full_parameters(case["truth"])
    for est, std in ((res.ols, res.ols_std), (res.wls, res.wls_std)):
        z = (est - beta_true) / std
        assert np.all(np.abs(z) < 4.5), dict(zip(res.base.names, z.round(2)))
    # the errors are consistent with their stated spread: neither all tiny nor large
    z = (res.wls - beta_true) / res.wls_std
    assert 0.3 < np.sqrt(np.mean(z ** 2)) < 2.0
    # the consistent fit predicts as well as least squares, and its model is physically consistent
    assert np.all(res.holdout_rms["physical"] <= 1.02 * res.holdout_rms["wls"])
    assert consistency_problems(res.identified_model()) == []


def test_held_out_torque_error_is_the_injected_noise(case):
    """No filter here (the log gives qd, qdd): the held-out RMS and the fitted rows' residual standard
    deviation are the injected noise's (joint side)."""
    res = _fit(case)
    for key in ("ols", "wls", "physical"):
        assert np.all(res.holdout_rms[key] <= 1.2 * SIGMA), (key, res.holdout_rms, SIGMA)
        assert np.all(res.holdout_rms[key] >= 0.8 * SIGMA)
    assert np.allclose(res.sigma, SIGMA, rtol=0.1)


def test_the_output_may_not_be_an_input_nor_overwrite_without_force(case, tmp_path, capsys):
    src = tmp_path / "planar_2r.toml"
    shutil.copy(MODEL_FILE, src)
    before = src.read_bytes()
    data = _write_log(tmp_path / "log.csv", case, rows=4000)
    code, _, err = _run(["identify", "--model", str(src), "--data", str(data), "--out", str(src), "-q"], capsys)
    assert code == 2 and "input file" in err and src.read_bytes() == before
    other = tmp_path / "old.toml"
    other.write_text("# mine\n")
    code, _, err = _run(["identify", "--model", str(src), "--data", str(data), "--out", str(other), "-q"], capsys)
    assert code == 2 and "--force" in err and other.read_text() == "# mine\n"
    code, _, err = _run(["identify", "--model", str(src), "--data", str(data), "--out", str(tmp_path / "x.urdf"),
                         "-q"], capsys)
    assert code == 2 and ".toml" in err and not (tmp_path / "x.urdf").exists()


def test_the_filter_is_zero_phase_and_the_derivatives_are_the_analytic_ones():
    """A 0.5 Hz motion through the 10 Hz filter: positions unchanged and undelayed, rates and accelerations by
    differences equal to the closed forms (a delay of one sample would show as 3e-3 of the rate)."""
    from sdt_sym.control.identify import prepare

    t = np.arange(0, 8, 0.001)
    w = 2 * math.pi * 0.5
    q = np.column_stack([np.sin(w * t), 0.5 * np.cos(2 * w * t)])
    qd = np.column_stack([w * np.cos(w * t), -w * np.sin(2 * w * t)])
    qdd = np.column_stack([-w * w * np.sin(w * t), -2 * w * w * np.cos(2 * w * t)])
    log = LogData("x", t, q, None, None, qdd.copy(), True)
    idx, qf, qdf, qddf, tauf, D = prepare(log, 10.0)
    assert D == 50 and idx[0] == 1000 and idx[-1] <= len(t) - 1000
    assert np.allclose(qf, q[idx], atol=1e-6)
    assert np.allclose(qdf, qd[idx], atol=1e-5 * w)
    assert np.allclose(qddf, qdd[idx], atol=1e-4 * w * w)
    assert np.allclose(tauf, qdd[idx], atol=1e-4 * w * w)


def test_consistency_is_the_pseudo_inertia_being_positive_definite():
    """Wensing, Kim and Slotine (2017): J > 0 exactly when m > 0, I_c > 0 and the triangle inequalities
    hold; here checked against principal moments chosen on either side of the triangle inequality."""
    model = load_model("planar_2r")
    j = model.joints[0]
    for moments, ok in (((1.0, 1.0, 1.9), True), ((1.0, 1.0, 2.1), False), ((0.5, 0.7, 1.1), True),
                        ((0.2, 0.3, 0.6), False)):
        link = dataclasses.replace(j.link, mass=2.0, com=(0.1, -0.2, 0.3), inertia=tuple(
            tuple(moments[r] if r == c else 0.0 for c in range(3)) for r in range(3)), physical=False)
        m = dataclasses.replace(model, joints=(dataclasses.replace(j, link=link),) + model.joints[1:])
        pi = full_parameters(m)[:10]
        assert (np.linalg.eigvalsh(pseudo_inertia(pi))[0] > 0) == ok
        assert (consistency_problems(m) == []) == ok


def test_parameters_are_the_generated_codes(case):
    """pi's names and the model's own values as the code generator records them (manifest.json)."""
    from sdt_sym.codegen.regressor import DRIVE_PARAMETERS, LINK_PARAMETERS as GEN_LINK, standard_parameters
    from sdt_sym.control.identify import JOINT_PARAMETERS, LINK_PARAMETERS, parameter_names

    assert (LINK_PARAMETERS, JOINT_PARAMETERS) == (GEN_LINK, DRIVE_PARAMETERS)
    for name in ("planar_2r", "sdt"):
        model = load_model(name)
        dyn = dynamics_for(model)
        assert tuple(parameter_names(model)) == tuple(dyn.parameter_names)
        assert np.allclose(full_parameters(model), standard_parameters(model), rtol=1e-15, atol=0)
        assert np.allclose(full_parameters(model), dyn.parameters, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- the command line
def _write_log(path, case, derivatives=False, motor=False, rows=None):
    model = case["model"]
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    sl = slice(None) if rows is None else slice(0, rows)
    tau = case["noisy"][sl] / r                       # LogData holds motor-side torques
    log = LogData("x", case["t"][sl], case["q"][sl], case["qd"][sl] if derivatives else None,
                  case["qdd"][sl] if derivatives else None, tau, motor)
    path.write_text(log_csv(log, model, ["synthetic log of the planar 2R arm"]))
    return path


def _run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_identify_writes_the_model_file_with_its_comments_and_it_reads_back(case, tmp_path, capsys):
    src = tmp_path / "planar_2r.toml"
    shutil.copy(MODEL_FILE, src)
    data = _write_log(tmp_path / "log.csv", case)
    out = tmp_path / "identified.toml"
    js = tmp_path / "id.json"
    code, stdout, err = _run(["identify", "--model", str(src), "--data", str(data), "--out", str(out),
                              "--json", str(js), "-q"], capsys)
    assert code == 0, err
    assert "base parameter" in stdout and "held-out" in stdout
    before, after = src.read_text().splitlines(), out.read_text().splitlines()
    # every comment line and every line without a number the fit changes is kept byte for byte
    assert [x for x in before if x.lstrip().startswith("#")] == [x for x in after if x.lstrip().startswith("#")]
    assert len(after) >= len(before)
    new = load_model(str(out))
    assert consistency_problems(new) == []
    import json

    doc = json.loads(js.read_text())
    assert doc["torque_side"] == "joint side" and len(doc["base_parameters"]) == len(case["dyn"].base_parameter_names)
    # the file holds the consistent fit (to the 9 digits written), whose base parameters are the truth's
    P = case["dyn"].base_combination
    written = P @ full_parameters(new, coulomb=doc["coulomb_friction"])    # F_c: reported, not in the file
    rows = doc["base_parameters"]
    consistent = np.array([b["consistent"] for b in rows])
    std = np.array([b["wls_std"] for b in rows])
    assert np.allclose(written, consistent, rtol=1e-6, atol=1e-7 * np.abs(consistent).max())
    assert np.all(np.abs(written - P @ full_parameters(case["truth"])) < 4.5 * std)


@pytest.mark.slow
def test_the_identified_model_file_regenerates(case, tmp_path, capsys):
    """``sdt-gen generate`` on the written file: its code, whose inverse dynamics are Pinocchio's of it."""
    import pinocchio as pin

    src = tmp_path / "planar_2r.toml"
    shutil.copy(MODEL_FILE, src)
    out = tmp_path / "identified.toml"
    code, _, err = _run(["identify", "--model", str(src), "--data", str(_write_log(tmp_path / "log.csv", case)),
                         "--out", str(out), "-q"], capsys)
    assert code == 0, err
    code, _, err = _run(["generate", "--model", str(out), "--out", str(tmp_path / "gen"), "-q"], capsys)
    assert code == 0, err
    code, _, err = _run(["check", "--model", str(out), "--out", str(tmp_path / "gen")], capsys)
    assert code == 0, err
    new = load_model(str(out))
    dyn = dynamics_for(new)
    pm = references.pinocchio_model(new)
    q, qd, qdd = case["q"][::997], case["qd"][::997], case["qdd"][::997]
    ref = np.array([pin.rnea(pm, pm.createData(), a, b, c) for a, b, c in zip(q, qd, qdd)])
    assert np.allclose(np.asarray(dyn.inverse_dynamics(q, qd, qdd)), ref, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_identify_from_a_urdf_writes_a_urdf_and_its_side_file(case, tmp_path, capsys):
    urdf = tmp_path / "arm.urdf"
    code, _, err = _run(["export", "--model", "planar_2r", "--urdf", str(urdf), "-q"], capsys)
    assert code == 0, err
    side = tmp_path / "arm.actuators.toml"
    model = load_model(str(urdf), actuators=str(side))
    data = tmp_path / "log.csv"
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    log = LogData("x", case["t"], case["q"], None, None, case["noisy"] / r, False)
    data.write_text(log_csv(log, model))
    out = tmp_path / "arm_id.urdf"
    code, _, err = _run(["identify", "--model", str(urdf), "--actuators", str(side), "--data", str(data), "--out",
                         str(out), "-q"], capsys)
    assert code == 0, err
    again = load_model(str(out), actuators=str(tmp_path / "arm_id.actuators.toml"))
    assert consistency_problems(again) == []
    assert [j.name for j in again.joints] == [j.name for j in model.joints]
    assert again.joints[1].actuator.viscous_friction > 0          # the truth's B = 0.3 comes back written


def test_identify_never_writes_through_a_link(case, tmp_path, capsys):
    victim = tmp_path / "victim.toml"
    victim.write_text("precious\n")
    out = tmp_path / "id.toml"
    out.symlink_to(victim)
    data = _write_log(tmp_path / "log.csv", case, rows=4000)
    for force in ((), ("--force",)):
        code, _, err = _run(["identify", "--model", "planar_2r", "--data", str(data), "--out", str(out), *force, "-q"],
                            capsys)
        assert code == 2 and "symbolic link" in err and len(err.strip().splitlines()) == 1
        assert victim.read_text() == "precious\n" and out.is_symlink()


def _bad(tmp_path, capsys, text, out_name="id.toml", extra=()):
    src = tmp_path / "planar_2r.toml"
    shutil.copy(MODEL_FILE, src)
    data = tmp_path / "bad.csv"
    data.write_text(text)
    out = tmp_path / out_name
    code, stdout, err = _run(["identify", "--model", str(src), "--data", str(data), "--out", str(out), "-q",
                              *extra], capsys)
    assert code == 2, err
    assert not out.exists()
    lines = err.strip().splitlines()
    assert lines and all(str(data) in line for line in lines), err
    assert "Traceback" not in err
    return lines


HEAD = "t,q_shoulder,q_elbow,tau_shoulder,tau_elbow\n"


def test_bad_logs_get_one_line_per_problem_naming_file_row_and_column(case, tmp_path, capsys):
    lines = _bad(tmp_path, capsys, "t,q_shoulder,tau_shoulder,tau_elbow\n0,0,0,0\n")
    assert len(lines) == 1 and "column 'q_elbow' is missing" in lines[0] and "row 1" in lines[0]
    lines = _bad(tmp_path, capsys, HEAD + "0,0,0,0,0\n0.001,0,0,0,0\n0.001,0,0,0,0\n")
    assert len(lines) == 1 and "row 4, column 't'" in lines[0] and "not after" in lines[0]
    lines = _bad(tmp_path, capsys, HEAD + "0,0,0,0,0\n0.001,nan,0,0,0\n0.002,0,0,x,0\n")
    assert len(lines) == 2 and "row 3, column 'q_shoulder'" in lines[0] and "row 4, column 'tau_shoulder'" in lines[1]
    lines = _bad(tmp_path, capsys, HEAD + "0,0,0,0,0\n0.001,1e300,0,0,0\n")
    assert len(lines) == 1 and "row 3, column 'q_shoulder'" in lines[0] and "out of range" in lines[0]
    lines = _bad(tmp_path, capsys, HEAD + "0,0,0,0\n")
    assert len(lines) == 1 and "row 2: 4 fields, the header has 5" in lines[0]
    rows = "".join(f"{i * 0.001},0.1,0.2,0,0\n" for i in range(30))
    lines = _bad(tmp_path, capsys, HEAD + rows, extra=("--cutoff", "0"))
    assert len(lines) == 1 and "qd_<joint>" in lines[0]
    lines = _bad(tmp_path, capsys, HEAD + rows)
    assert len(lines) == 1 and "too few samples" in lines[0]


def test_a_rank_deficient_excitation_is_refused_naming_the_joint(case, tmp_path, capsys):
    """The elbow held still (q_elbow constant): its inertial parameters are not excited."""
    q = case["q"].copy()
    q[:, 1] = 0.3
    qd, qdd = case["qd"].copy(), case["qdd"].copy()
    qd[:, 1] = qdd[:, 1] = 0.0
    tau = _torques(case["truth"], q, qd, qdd)
    log = LogData("x", case["t"], q, qd, qdd, tau, False)
    lines = _bad(tmp_path, capsys, log_csv(log, case["model"]), extra=("--cutoff", "0"))
    assert len(lines) == 1 and "q_elbow" in lines[0] and "rank-deficient" in lines[0]


def test_a_single_sine_of_both_joints_is_refused_by_its_condition_number(case):
    """Both joints on one sine, in phase: every joint moves, yet the regressor's columns are dependent."""
    model = case["model"]
    t = case["t"]
    s = np.sin(2 * math.pi * 0.2 * t)
    q = np.column_stack([0.5 * s, 0.3 + 0.05 * s])
    qd, qdd = np.gradient(q, t, axis=0), None
    qdd = np.gradient(qd, t, axis=0)
    log = LogData("sine.csv", t, q, qd, qdd, _torques(case["truth"], q, qd, qdd), False)
    with pytest.raises(IdentificationError) as exc:
        identify(model, log, cutoff=0, dyn=case["dyn"])
    (line,) = exc.value.problems
    assert line.startswith("sine.csv: columns q_shoulder, q_elbow:") and "condition number" in line, line


def test_read_log_takes_a_byte_order_mark_comments_and_extra_columns(tmp_path):
    model = load_model("planar_2r")
    path = tmp_path / "log.csv"
    path.write_bytes("\ufeff# from a spreadsheet\nt, q_shoulder ,q_elbow,tau_shoulder,tau_elbow,current\n"
                     "0,1,2,3,4,9\n# a note\n0.001,1.5,2.5,3.5,4.5,9\n".encode("utf-8"))
    log = read_log(path, model)
    assert np.allclose(log.t, [0, 0.001]) and np.allclose(log.q, [[1, 2], [1.5, 2.5]])
    assert np.allclose(log.tau, [[3, 4], [3.5, 4.5]]) and not log.motor and log.qd is None


def test_read_log_motor_torques_are_joint_torques_over_r(case, tmp_path):
    model = load_model("sdt")
    t = np.arange(5) * 0.001
    z = np.zeros((5, model.n))
    tau_m = np.arange(20.0).reshape(5, 4) + 1
    path = tmp_path / "m.csv"
    path.write_text(log_csv(LogData("x", t, z, None, None, tau_m, True), model))
    a = read_log(path, model)
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    path.write_text(log_csv(LogData("x", t, z, None, None, tau_m, True), model).replace("tau_m_", "tau_"))
    b = read_log(path, model)                      # the same numbers read as joint torques: tau_m = tau / r
    assert a.motor and not b.motor
    assert np.allclose(a.tau, tau_m) and np.allclose(b.tau, tau_m / r)
    with pytest.raises(IdentificationError):
        path.write_text("t,q_planetary\n")
        read_log(path, model)


if __name__ == "__main__":                            # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
