"""Fourier joints of the motion format and `sdt-gen excite`.

The series is checked against its derivatives by finite differences and its rest at both
ends; the excitation's motion against every limit at its interpolation period, and its
condition number recomputed from Pinocchio's regressor (moved into link frames, with the
drive columns of eq. (2) written out in numpy) on the base columns.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import needs_cc
from sdt_sym.model.motion import MotionError, load_motion, parse_motion, sample
from sdt_sym.model.robot import load_model

FOURIER = {"name": "f", "interpolation_period": 0.001, "joint": [
    {"name": "shoulder", "start": 0.3,
     "fourier": {"period": 2.0, "periods": 2, "sine": [0.4, -0.1, -0.3], "cosine": [0.2, 0.2, -0.2]}},
    {"name": "elbow", "segment": [{"target": 1.0, "qd_max": 1.0, "qdd_max": 2.0}]}]}


def test_fourier_joint_samples_its_series_from_rest_to_rest():
    prog = parse_motion(FOURIER, "f.toml", ("shoulder", "elbow"), {"shoulder": (-2.0, 2.0)})
    traj = sample(prog, ("shoulder", "elbow"))
    T = traj.period
    q, qd, qdd = traj.q[:, 0], traj.qd[:, 0], traj.qdd[:, 0]
    # the derivatives against central differences of q and qd
    assert np.max(np.abs((q[2:] - q[:-2]) / (2 * T) - qd[1:-1])) < 1e-5
    assert np.max(np.abs((qd[2:] - qd[:-2]) / (2 * T) - qdd[1:-1])) < 1e-4
    # two periods of 2 s, at rest at the start, between periods and at the end; then held
    k4 = int(round(4.0 / T))
    for k in (0, int(round(2.0 / T)), k4):
        assert abs(q[k] - 0.3) < 1e-12 and abs(qd[k]) < 1e-12 and abs(qdd[k]) < 1e-12
    assert np.all(q[k4:] == 0.3)
    # q(t) at one instant from the formula written out (omega = pi rad/s)
    t = 0.7
    k = int(round(t / T))
    a, b = [0.4, -0.1, -0.3], [0.2, 0.2, -0.2]
    ref = 0.3 + sum(a[l - 1] / (l * math.pi) * math.sin(l * math.pi * t)
                    + b[l - 1] / (l * math.pi) * (1 - math.cos(l * math.pi * t)) for l in (1, 2, 3))
    assert abs(q[k] - ref) < 1e-12


@pytest.mark.parametrize("change, message", [
    ({"sine": [0.4, -0.1, -0.2]}, "joint 'shoulder' fourier: sine: the coefficients sum to 0.1"),
    ({"cosine": [0.2, 0.2, 0.2]}, "joint 'shoulder' fourier: cosine: sum of l b_l is not 0"),
    ({"cosine": [0.2, -0.1]}, "sine has 3 coefficients and cosine 2"),
    ({"periods": 0}, "periods must be a whole number from 1 to 1000"),
    ({"period": -1.0}, "joint 'shoulder' fourier: period"),
    ({"sine": [0.4, "x", -0.4]}, "sine must be a list of 1 to 100 numbers"),
    ({"amplitude": 1.0}, "unknown key 'amplitude'"),
    ({"sine": [40.0, -10.0, -30.0]}, "outside the joint's q_limits [-2.0, 2.0]"),
])
def test_bad_fourier_tables_are_refused_in_one_line(change, message):
    doc = {**FOURIER, "joint": [dict(FOURIER["joint"][0], fourier={**FOURIER["joint"][0]["fourier"], **change})]}
    with pytest.raises(MotionError) as exc:
        parse_motion(doc, "f.toml", ("shoulder", "elbow"), {"shoulder": (-2.0, 2.0)})
    assert message in str(exc.value) and str(exc.value).startswith("f.toml: joint 'shoulder' fourier")


def test_a_joint_with_segments_and_a_series_is_refused():
    doc = {**FOURIER, "joint": [dict(FOURIER["joint"][0], segment=FOURIER["joint"][1]["segment"])]}
    with pytest.raises(MotionError, match="f.toml: joint 'shoulder': has both segments and a fourier table"):
        parse_motion(doc, "f.toml", ("shoulder", "elbow"))


def _pinocchio_base_stack(model, traj, independent):
    """The stacked base regressor from Pinocchio's joint-torque regressor (module docstring)."""
    import pinocchio as pin
    from references import pinocchio_model, pinocchio_parameter_map

    n = model.n
    pm = pinocchio_model(model)
    data = pm.createData()
    A = pinocchio_parameter_map(model)
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    rows = []
    for q, qd, qdd in zip(traj.q[::10], traj.qd[::10], traj.qdd[::10]):
        Y = pin.computeJointTorqueRegressor(pm, data, q, qd, qdd) @ A / r[:, None]
        C = np.zeros((n, 3 * n))
        for k in range(n):
            C[k, 3 * k:3 * k + 3] = [r[k] * qdd[k], r[k] * qd[k], np.sign(qd[k])]
        rows.append(np.hstack([Y, C])[:, independent])
    return np.vstack(rows)


@needs_cc
def test_excite_improves_the_condition_number_within_every_limit(tmp_path):
    pytest.importorskip("pinocchio")
    from sdt_sym.cli import main
    from sdt_sym.codegen.regressor import base_parameters
    from sdt_sym.control.excitation import condition_numbers
    from sdt_sym.control.feasibility import check_limits
    from sdt_sym.control.generated import dynamics_for

    model = load_model("planar_2r")
    out = tmp_path / "excite.toml"
    assert main(["excite", "--model", "planar_2r", "--duration", "6", "--harmonics", "3", "--out", str(out),
                 "-q"]) == 0
    prog = load_motion(out, model.joint_names, {j.name: j.q_limits for j in model.joints})
    traj = sample(prog, model.joint_names)
    dyn = dynamics_for(model)
    assert check_limits(traj, model, dyn) == []
    for i, j in enumerate(model.joints):
        assert j.q_limits[0] <= traj.q[:, i].min() and traj.q[:, i].max() <= j.q_limits[1]
    for x in (traj.qd, traj.qdd):
        assert np.max(np.abs(x[0])) < 1e-12 and np.max(np.abs(x[-1])) < 1e-9
    assert np.max(np.abs(traj.q[-1] - traj.q[0])) < 1e-9
    # the condition number the file states, from Pinocchio's regressor on the base columns
    bp = base_parameters(model)
    cond, _ = condition_numbers(_pinocchio_base_stack(model, traj, list(bp.independent)))
    header = out.read_text().splitlines()[2]
    stated = float(header.split("equilibrated columns: ")[1].split()[0])
    start = float(header.split("(start ")[1].split(")")[0])
    assert cond < start / 10, (cond, start)
    assert abs(cond - stated) < 0.05 * stated        # every 10th sample here, every sample in the file
    # trajectory takes it; its timings that retime segments refuse it in one line (exit 2)
    assert main(["trajectory", "--model", "planar_2r", "--motion", str(out), "--strict", "-q"]) == 0
    assert main(["trajectory", "--model", "planar_2r", "--motion", str(out), "--time-optimal", "-q"]) == 2
    # an existing file is not replaced without --force (exit 2, file unchanged)
    before = out.read_bytes()
    assert main(["excite", "--model", "planar_2r", "--duration", "6", "--out", str(out), "-q"]) == 2
    assert out.read_bytes() == before


@needs_cc
@pytest.mark.slow
def test_excite_a_chain_with_a_prismatic_joint():
    """A generic 4-DoF chain, its second joint prismatic, with no limits in its model: the
    defaults bound the motion (docs/identification.md), which starts and ends at rest and
    leaves the base regressor better conditioned than the start."""
    from helpers import chain_model
    from sdt_sym.control.excitation import DEFAULT_ACCELERATION, DEFAULT_SPEED, excite
    from sdt_sym.control.generated import dynamics_for

    model = chain_model(4, 21, "modified", prismatic=(1,))
    ex = excite(model, dynamics_for(model), 4.0, harmonics=3, max_iter=80)
    traj = sample(ex.program, model.joint_names)
    assert np.max(np.abs(traj.qd)) <= DEFAULT_SPEED and np.max(np.abs(traj.qdd)) <= DEFAULT_ACCELERATION
    assert np.max(np.abs(traj.q[:, 1])) <= 0.5 + 1e-12          # the prismatic joint's default range, m
    assert np.max(np.abs(traj.qd[[0, -1]])) < 1e-9 and np.max(np.abs(traj.qdd[[0, -1]])) < 1e-9
    assert ex.cond < ex.cond_start / 5


def test_the_limit_check_of_a_series_bounds_every_instant():
    """``fourier_limit_problem`` accepts a series only if q, sampled 50 times finer than it
    checks, stays within the limits; and it accepts series that keep well inside them."""
    from sdt_sym.model.motion import Fourier, fourier_limit_problem

    rng = np.random.default_rng(8)
    accepted = 0
    for _ in range(200):
        L = int(rng.integers(1, 6))
        a, b = rng.normal(size=L), rng.normal(size=L)
        a -= a.mean()
        lw = np.arange(1, L + 1)
        b -= lw * (lw @ b) / (lw @ lw)
        f = Fourier(3.0, tuple(a), tuple(b))
        q = f.evaluate(np.linspace(0, 3.0, 64 * 50 * L + 1), 0.0)[0]
        lim = (float(q.min()) - rng.uniform(0, 0.05), float(q.max()) + rng.uniform(0, 0.05))
        if fourier_limit_problem(f, 0.0, lim) is None:
            accepted += 1
        # limits that a finely sampled instant crosses are refused
        assert fourier_limit_problem(f, 0.0, (float(q.min()) + 1e-9, lim[1])) is not None
        assert fourier_limit_problem(f, 0.0, (lim[0], float(q.max()) - 1e-9)) is not None
    assert accepted > 150
