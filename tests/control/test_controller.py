"""The generated real-time controller core and its software-in-the-loop program.

* the C step (through the model's extension, which fills the C config itself)
  against the law written again in numpy (``oracle.py``), with and without feedforward;
* saturation at the rated torques: the count of clipped joints and the byte per
  joint, against the reference's bit mask; bad input;
* the SIL program (a text driver around the engine: controller + generated plant +
  RK4 in C) against the Python reference simulation over the whole typical motion,
  to 1e-9, and against the engine called from Python, to the bit.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli
from sdt_sym import load_dynamics, load_model
from oracle import ControllerConfig, controller_step, simulate_nonlinear_reference
from sdt_sym.control.simulate import sil_stdin
from sdt_sym.control.tuning import tune
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.model.options import Feedforward, Plant
from sdt_sym.runtime.build import C_FLAGS, NO_LANES_FLAGS, compile_c, compiler, dynamics_sources
from sdt_sym.runtime.engine import SimOptions, engine_for

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")
GEN = Path(__file__).resolve().parents[2] / "generated" / "sdt"
N = 4


@pytest.fixture(scope="module")
def lib():
    """The model's extension: its controller_step parses the arguments into the C config."""
    return load_dynamics("sdt", backend="c").extension


@pytest.fixture(scope="module")
def setup():
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    return m, dyn, traj, [r.kp for r in rows], [r.kd for r in rows]


def c_step(lib, cfg: ControllerConfig, *vecs):
    rc, out, clipped = lib.controller_step(*[np.ascontiguousarray(v, dtype=float) for v in vecs], kp=cfg.kp,
                                           kd=cfg.kd, feedforward=int(cfg.feedforward),
                                           rated_torque=cfg.rated_torque, gear_ratio=cfg.gear_ratio)
    return out, rc, clipped


def mask_bits(mask: int) -> list[int]:
    """The reference's bit mask as one 0/1 per joint."""
    return [(mask >> k) & 1 for k in range(N)]


def test_default_config_carries_the_models_ratings(lib):
    cfg = lib.default_config()
    m = load_model("sdt")
    assert cfg["gear_ratio"] == [j.actuator.gear_ratio for j in m.joints]
    assert cfg["rated_torque"] == [j.actuator.rated_torque for j in m.joints]
    assert cfg["kp"] == [0.0] * N and cfg["feedforward"] == Feedforward.NONE


@pytest.mark.parametrize("ff", [0, 1, 2])
def test_step_against_the_python_law_ref(lib, setup, ff):
    m, dyn, traj, kp, kd = setup
    cfg = ControllerConfig.for_model(m, kp, kd, ff)
    rng = np.random.default_rng(4)
    for i in rng.integers(0, len(traj.t), 300):
        q = traj.q[i] + rng.normal(0, 1e-4, N)
        qd = traj.qd[i] + rng.normal(0, 1e-3, N)
        got, rc, clipped = c_step(lib, cfg, traj.q[i], traj.qd[i], traj.qdd[i], q, qd)
        want, mask = controller_step(cfg, traj.q[i], traj.qd[i], traj.qdd[i], q, qd, dyn.load_torque,
                                     dyn.effective_inertia)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)
        assert rc == bin(mask).count("1") and list(clipped) == mask_bits(mask)
    # the feedforward is eq. (3) at the reference, from the generated dynamics
    z = np.zeros(N)
    got, _, _ = c_step(lib, ControllerConfig.for_model(m, z, z, Feedforward.LOAD_TORQUE), traj.q[5000], traj.qd[5000],
                       traj.qdd[5000],
                    traj.q[5000], traj.qd[5000])
    np.testing.assert_allclose(got, dyn.load_torque(traj.q[5000], traj.qd[5000], traj.qdd[5000]), rtol=1e-14)
    # mode 2 is the whole inverse dynamics with the rotors, motor side: (tau + J_m r^2 qdd) / r
    i = 5000
    got, _, _ = c_step(lib, ControllerConfig.for_model(m, z, z, Feedforward.INVERSE_DYNAMICS), traj.q[i], traj.qd[i], traj.qdd[i], traj.q[i],
                    traj.qd[i])
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jm = np.array([j.actuator.rotor_inertia for j in m.joints])
    tau = dyn.inverse_dynamics(traj.q[i], traj.qd[i], traj.qdd[i])
    np.testing.assert_allclose(got, (tau + jm * r**2 * traj.qdd[i]) / r, rtol=1e-12, atol=1e-10)
    bad = ControllerConfig.for_model(m, kp, kd, 3)
    got, rc, clipped = c_step(lib, bad, traj.q[i], traj.qd[i], traj.qdd[i], traj.q[i], traj.qd[i])
    assert rc == -1 and np.all(got == 0) and np.all(clipped == 0)


def test_saturation_clips_and_reports_each_joint(lib, setup):
    m, dyn, traj, kp, kd = setup
    cfg = ControllerConfig.for_model(m, kp, kd)
    z = np.zeros(N)
    err = np.array([1.0, -1.0, 0.0, 1e-6])            # joints 1, 2 far off; 3 on target; 4 barely off
    got, rc, clipped = c_step(lib, cfg, z, z, z, -err, z)
    rated = cfg.rated_torque
    assert got[0] == rated[0] and got[1] == -rated[1] and got[2] == 0.0
    assert abs(got[3]) < rated[3]
    assert rc == 2 and list(clipped) == [1, 1, 0, 0]
    none = ControllerConfig(cfg.kp, cfg.kd, np.zeros(N), cfg.gear_ratio)   # rated <= 0: no clipping
    got, rc, clipped = c_step(lib, none, z, z, z, -err, z)
    assert rc == 0 and np.all(clipped == 0) and got[0] == pytest.approx(kp[0] * 67.2 * 1.0)


def test_bad_input_returns_an_error_and_zero_torque(lib, setup):
    m, _, _, kp, kd = setup
    cfg = ControllerConfig.for_model(m, kp, kd, Feedforward.LOAD_TORQUE)
    z = np.zeros(N)
    got, rc, clipped = c_step(lib, cfg, z, z, z, np.array([0, np.nan, 0, 0]), z)
    assert rc == -1 and np.all(got == 0) and np.all(clipped == 0)
    bad = ControllerConfig(cfg.kp, np.array([1.0, np.inf, 1.0, 1.0]), cfg.rated_torque, cfg.gear_ratio, 1)
    got, rc, clipped = c_step(lib, bad, z, z, z, z, z)
    assert rc == -1 and np.all(got == 0)
    # the binding checks lengths before the C sees a pointer
    with pytest.raises(ValueError, match="q must be 4 numbers"):
        lib.controller_step(z, z, z, np.zeros(3), z, kp=kp, kd=kd)
    with pytest.raises(ValueError, match="kp must be 4 numbers"):
        lib.controller_step(z, z, z, z, z, kp=kp[:2], kd=kd)


@pytest.fixture(scope="module")
def sil(tmp_path_factory):
    exe = tmp_path_factory.mktemp("sil") / "sdt_sil"
    return compile_c([GEN / "sdt_sil.c", GEN / "sdt_sim.c", GEN / "sdt_controller.c", *dynamics_sources(GEN, "sdt")],
                     exe, flags=C_FLAGS + NO_LANES_FLAGS + [f"-I{GEN}"])


@pytest.mark.slow
@pytest.mark.parametrize("ff", [Feedforward.NONE, Feedforward.LOAD_TORQUE])
def test_sil_agrees_with_the_python_nonlinear_run_ref(sil, setup, ff):
    m, dyn, traj, kp, kd = setup
    proc = subprocess.run([str(sil)], input=sil_stdin(traj, kp, kd, ff), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    rows = np.array([[float(x) for x in line.split()] for line in lines[:-2]])
    ref = simulate_nonlinear_reference(dyn, traj, ControllerConfig.for_model(m, kp, kd, ff))
    assert rows.shape == (len(traj.t) - 1, 1 + 2 * N + 1)
    np.testing.assert_array_equal(rows[:, 0], ref.t)
    np.testing.assert_allclose(rows[:, 1:1 + N], ref.error, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rows[:, 1 + N:1 + 2 * N], ref.tau_motor, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(rows[:, -1].astype(int), ref.saturation)
    summary = np.array(lines[-2].split()[1:], dtype=float)
    np.testing.assert_allclose(summary, ref.max_abs_error, rtol=0, atol=1e-9)
    # tracking is real: errors small against the motion, not zero
    assert np.all(ref.max_abs_error > 1e-6) and np.all(ref.max_abs_error < 5e-3)
    # the SIL program is a driver of the engine: the same compiled loop as from Python, to the bit
    run = engine_for(dyn).run(traj, kp, kd, ff, SimOptions(plant=Plant.NONLINEAR, continuous=False, saturation=True))
    np.testing.assert_array_equal(rows[:, 1:1 + N], run.error)
    np.testing.assert_array_equal(rows[:, 1 + N:1 + 2 * N], run.tau_motor)
    np.testing.assert_array_equal(rows[:, -1].astype(int), run.saturation)


def test_sil_source_has_no_law_or_integrator_of_its_own():
    """The SIL program calls the engine; the law is written once, in the controller."""
    sil_c = (GEN / "sdt_sil.c").read_text()
    assert "sdt_simulate(" in sil_c
    for other in ("sdt_controller_step(", "sdt_motor_forward_dynamics(", "kp[k] *", "h / 6.0"):
        assert other not in sil_c, other
    sim_c = (GEN / "sdt_sim.c").read_text()
    assert "kp[k]" not in sim_c and "sdt_controller_law(" in sim_c and "sdt_controller_step(" in sim_c
    assert "sqrt(d)" not in sim_c and "sdt_motor_forward_dynamics(" in sim_c          # no solver of its own


def test_sil_under_sanitizers_and_its_errors(setup, tmp_path):
    m, dyn, traj, kp, kd = setup
    exe = compile_c([GEN / "sdt_sil.c", GEN / "sdt_sim.c", GEN / "sdt_controller.c", *dynamics_sources(GEN, "sdt")],
                    tmp_path / "sil_asan", flags=C_FLAGS + NO_LANES_FLAGS + ["-g", "-O1", "-fsanitize=address,undefined",
                                                            "-fno-sanitize-recover=all", f"-I{GEN}"])
    proc = subprocess.run([str(exe)], input=sil_stdin(traj, kp, kd, Feedforward.LOAD_TORQUE, substeps=2, rows=3000),
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "runtime error" not in proc.stderr, proc.stderr[-1500:]
    bad = subprocess.run([str(exe)], input="kp 1 2 3\n", capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip() == "sdt_sil: bad header (kp, kd, ff, substeps, print)"


@pytest.mark.slow
def test_cli_sil_reports_the_same_errors_as_the_reference(setup, tmp_path):
    m, dyn, traj, kp, kd = setup
    proc = run_cli(["sil", "--feedforward", "--csv", str(tmp_path / "e.csv"), "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = {line.split()[0]: [float(x) for x in line.split()[1:]] for line in proc.stdout.splitlines()[2:]}
    ref = simulate_nonlinear_reference(dyn, traj, ControllerConfig.for_model(m, kp, kd, Feedforward.LOAD_TORQUE))
    for k, name in enumerate(m.joint_names):
        assert table[name][0] == pytest.approx(ref.max_abs_error[k], rel=1e-4)      # printed to 5 digits
        assert table[name][1] == pytest.approx(ref.rms_error[k], rel=1e-4)
    data = np.loadtxt(tmp_path / "e.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1:1 + N], ref.error, rtol=0, atol=1e-9)
    header = (tmp_path / "e.csv").read_text().splitlines()[0].split(",")
    assert header == (["t_s"] + [f"e_{j}_rad" for j in m.joint_names] + [f"tau_m_{j}_Nm" for j in m.joint_names]
                      + ["saturation_mask"])
    bad = run_cli(["sil", "--substeps", "0"], tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip() == "sdt-gen: --substeps must be >= 1"
