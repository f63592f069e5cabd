"""The generated real-time controller core and its software-in-the-loop program.

* the C step (through ctypes) against the law written again in numpy
  (:mod:`sdt_sym.control.simulate`), with and without feedforward;
* saturation at the rated torques: the count of clipped joints and the byte per
  joint, against the reference's bit mask; bad input;
* the SIL program (controller + generated plant + RK4 in C) against the Python
  reference simulation over the whole typical motion, to 1e-9.
"""
from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime.build import C_FLAGS, compile_c, compiler, dynamics_sources
from sdt_sym.control.simulate import ControllerConfig, controller_step, sil_stdin, simulate_nonlinear_reference
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.control.tuning import tune

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")
GEN = Path(__file__).resolve().parents[1] / "generated" / "sdt"
N = 4


class Config(ctypes.Structure):
    _fields_ = [("kp", ctypes.c_double * N), ("kd", ctypes.c_double * N), ("rated_torque", ctypes.c_double * N),
                ("gear_ratio", ctypes.c_double * N), ("feedforward", ctypes.c_int)]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("ctl") / "libsdt_controller.so"
    compile_c([GEN / "sdt_controller.c", *dynamics_sources(GEN, "sdt")], out,
              flags=C_FLAGS + [f"-I{GEN}"], shared=True)
    so = ctypes.CDLL(str(out))
    so.sdt_controller_step.restype = ctypes.c_int
    return so


@pytest.fixture(scope="module")
def setup():
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    return m, dyn, traj, [r.kp for r in rows], [r.kd for r in rows]


def c_step(lib, cfg: ControllerConfig, *vecs):
    c = Config((ctypes.c_double * N)(*cfg.kp), (ctypes.c_double * N)(*cfg.kd),
               (ctypes.c_double * N)(*cfg.rated_torque), (ctypes.c_double * N)(*cfg.gear_ratio), int(cfg.feedforward))
    arrs = [np.ascontiguousarray(v, dtype=float) for v in vecs]
    out = np.full(N, 7.0)
    clipped = np.full(N, 9, dtype=np.uint8)
    ptr = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
    rc = lib.sdt_controller_step(ctypes.byref(c), *[ptr(a) for a in arrs], ptr(out),
                                 clipped.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)))
    return out, rc, clipped


def mask_bits(mask: int) -> list[int]:
    """The reference's bit mask as one 0/1 per joint."""
    return [(mask >> k) & 1 for k in range(N)]


def test_default_config_carries_the_models_ratings(lib):
    cfg = Config.in_dll(lib, "sdt_default_config")
    m = load_model("sdt")
    assert list(cfg.gear_ratio) == [j.actuator.gear_ratio for j in m.joints]
    assert list(cfg.rated_torque) == [j.actuator.rated_torque for j in m.joints]
    assert list(cfg.kp) == [0.0] * N and cfg.feedforward == 0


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
    got, _, _ = c_step(lib, ControllerConfig.for_model(m, z, z, True), traj.q[5000], traj.qd[5000], traj.qdd[5000],
                    traj.q[5000], traj.qd[5000])
    np.testing.assert_allclose(got, dyn.load_torque(traj.q[5000], traj.qd[5000], traj.qdd[5000]), rtol=1e-14)
    # mode 2 is the whole inverse dynamics with the rotors, motor side: (tau + J_m r^2 qdd) / r
    i = 5000
    got, _, _ = c_step(lib, ControllerConfig.for_model(m, z, z, 2), traj.q[i], traj.qd[i], traj.qdd[i], traj.q[i],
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
    cfg = ControllerConfig.for_model(m, kp, kd, True)
    z = np.zeros(N)
    got, rc, clipped = c_step(lib, cfg, z, z, z, np.array([0, np.nan, 0, 0]), z)
    assert rc == -1 and np.all(got == 0) and np.all(clipped == 0)
    out = np.full(N, 3.0)
    ptr = out.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    assert lib.sdt_controller_step(None, ptr, ptr, ptr, ptr, ptr, ptr, None) == -1


@pytest.fixture(scope="module")
def sil(tmp_path_factory):
    exe = tmp_path_factory.mktemp("sil") / "sdt_sil"
    return compile_c([GEN / "sdt_sil.c", GEN / "sdt_controller.c", *dynamics_sources(GEN, "sdt")],
                     exe, flags=C_FLAGS + [f"-I{GEN}"])


@pytest.mark.parametrize("ff", [False, True])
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


def test_sil_under_sanitizers_and_its_errors(setup, tmp_path):
    m, dyn, traj, kp, kd = setup
    exe = compile_c([GEN / "sdt_sil.c", GEN / "sdt_controller.c", *dynamics_sources(GEN, "sdt")],
                    tmp_path / "sil_asan", flags=C_FLAGS + ["-g", "-O1", "-fsanitize=address,undefined",
                                                            "-fno-sanitize-recover=all", f"-I{GEN}"])
    proc = subprocess.run([str(exe)], input=sil_stdin(traj, kp, kd, True, substeps=2, rows=3000),
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "runtime error" not in proc.stderr, proc.stderr[-1500:]
    bad = subprocess.run([str(exe)], input="kp 1 2 3\n", capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip() == "sdt_sil: bad header (kp, kd, ff, substeps, print)"


def test_cli_sil_reports_the_same_errors_as_the_reference(setup, tmp_path):
    m, dyn, traj, kp, kd = setup
    proc = run_cli(["sil", "--feedforward", "--csv", str(tmp_path / "e.csv"), "-q"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = {line.split()[0]: [float(x) for x in line.split()[1:]] for line in proc.stdout.splitlines()[2:]}
    ref = simulate_nonlinear_reference(dyn, traj, ControllerConfig.for_model(m, kp, kd, True))
    for k, name in enumerate(m.joint_names):
        assert table[name][0] == pytest.approx(ref.max_abs_error[k], rel=1e-4)      # printed to 5 digits
        assert table[name][1] == pytest.approx(ref.rms_error[k], rel=1e-4)
    data = np.loadtxt(tmp_path / "e.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1:1 + N], ref.error, rtol=0, atol=1e-9)
    bad = run_cli(["sil", "--substeps", "0"], tmp_path)
    assert bad.returncode == 2 and bad.stderr.strip() == "sdt-gen: --substeps must be >= 1"
