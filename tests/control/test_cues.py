"""Pilot cues at the head and motor feasibility with time stretching.

References: the cues against Pinocchio's frame kinematics (an independent rigid-body
library) and against closed forms of a pure gimbal rotation derived below from the DH
table of sdt_sym/models/sdt.toml; the motor torques against eq. (2) evaluated here from
the generated inverse dynamics and, at the peak, from the numpy Newton-Euler oracle.
"""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import run_cli
from sdt_sym import load_dynamics, load_model
from sdt_sym.control.cues import Thresholds, classify, cues_csv, head_point, pilot_cues
from sdt_sym.control.feasibility import (FeasibilityError, check_limits, margins, program_planner,
                                         stretch_until_feasible)
from sdt_sym.control.generated import dynamics_for
from sdt_sym.model.frames import link_transforms
from sdt_sym.model.motion import load_motion, parse_motion
from sdt_sym.references import numpy_rnea, pinocchio_model

SDT = load_model("sdt")
NAMES = SDT.joint_names
SDT_TOML = Path(__file__).resolve().parents[2] / "sdt_sym" / "models" / "sdt.toml"


@pytest.fixture(scope="module")
def dyn():
    return load_dynamics("sdt")


@pytest.fixture(scope="module")
def unbalanced(tmp_path_factory):
    """The SDT with the pilot's head 0.25 m, -0.1 m, 0.8 m from the gimbal centre and the cabin's
    centre of mass 0.6 m off the pitch axis (gravity torque 312.9 kg 9.81 m/s^2 0.6 m = 1842 N m at
    home, over the pitch motor's 1350 N m): generated into the test's build cache."""
    text = SDT_TOML.read_text()
    text = text.replace('name = "sdt"', 'name = "sdt_unbalanced"', 1)
    text = text.replace("position = [0.0, 0.0, 0.0]", "position = [0.25, -0.1, 0.8]", 1)
    cabin = 'com = [0.0, 0.0, 0.0]   # balanced on the gimbal centre'
    assert text.count(cabin) == 1
    text = text.replace(cabin, "com = [0.0, 0.6, 0.0]   # unbalanced")
    path = tmp_path_factory.mktemp("model") / "sdt_unbalanced.toml"
    path.write_text(text)
    model = load_model(path)
    return path, model, dynamics_for(model)


def states(n, count, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-2, 2, (count, n)), rng.uniform(-5, 5, (count, n)))


def pinocchio_cues(model, q, qd, qdd):
    """Specific force [g], angular velocity and acceleration of the head frame from Pinocchio:
    a frame on the head's joint at the link's DH placement and the point's offset, LOCAL."""
    pin = pytest.importorskip("pinocchio")
    pm = pinocchio_model(model)
    pt = head_point(model)
    link = model.joint_index(pt.link)
    post = link_transforms(model)[link][1]                 # the link frame in its joint's frame
    placement = pin.SE3(post[:3, :3], post[:3, 3]) * pin.SE3(np.eye(3), np.array(pt.position))
    fid = pm.addFrame(pin.Frame("head", link + 1, 0, placement, pin.FrameType.OP_FRAME))
    data = pm.createData()
    g = np.array(model.gravity)
    out = []
    for k in range(len(q)):
        pin.forwardKinematics(pm, data, q[k], qd[k], qdd[k])
        pin.updateFramePlacements(pm, data)
        R = data.oMf[fid].rotation
        a = pin.getFrameClassicalAcceleration(pm, data, fid, pin.LOCAL).linear
        out.append(np.concatenate([(a - R.T @ g) / np.linalg.norm(g),
                                   pin.getFrameVelocity(pm, data, fid, pin.LOCAL).angular,
                                   pin.getFrameAcceleration(pm, data, fid, pin.LOCAL).angular]))
    return np.array(out)


@pytest.mark.parametrize("which", ["sdt", "unbalanced"])
def test_cues_match_pinocchio_frame_kinematics(which, dyn, unbalanced):
    model, dynamics = (SDT, dyn) if which == "sdt" else unbalanced[1:]
    q, qd, qdd = states(model.n, 200, seed=14)
    cues = pilot_cues(model, dynamics, SimpleNamespace(t=np.arange(200) * 1e-3, q=q, qd=qd, qdd=qdd))
    ref = pinocchio_cues(model, q, qd, qdd)
    got = np.column_stack([cues.specific_force, cues.angular_velocity, cues.angular_acceleration])
    for cols, what in ((slice(0, 3), "specific force"), (slice(3, 6), "angular velocity"),
                       (slice(6, 9), "angular acceleration")):
        scale = max(1.0, np.abs(ref[:, cols]).max())
        assert np.abs(got[:, cols] - ref[:, cols]).max() <= 1e-9 * scale, what
    assert np.abs(ref[:, :3]).max() > 1.0          # the head is not just under 1 g: a real check


def test_pure_gimbal_rotation_gives_the_analytic_head_rates_and_g_vector(dyn):
    """Yaw at a constant rate Omega while the cabin pitches sinusoidally; arm and roll still.

    From the DH table (standard, A_i = Rz(q_i + offset) Tz(d) Tx(a) Rx(alpha)) with q1 = q3 = 0:
    R_head = Rz(q2) M Rz(q4), M = Rx(pi/2) Rz(pi/2) Rx(pi/2) = [[0, 0, 1], [0, -1, 0], [1, 0, 0]].
    The yaw axis is the base z, so omega = Omega e_z + qd4 z_4 and in the head frame
    omega_h = Rz(q4)^T M^T e_z Omega + qd4 e_z = (Omega cos q4, -Omega sin q4, qd4), whose
    derivative is the canals' stimulus, the cross-coupled (Coriolis) term included:
    alpha_h = (-Omega qd4 sin q4, -Omega qd4 cos q4, qdd4).  The head sits at the gimbal
    centre, which is still, so f = R^T (-g) / |g| = R_head^T e_z = (cos q4, -sin q4, 0).
    """
    t = np.linspace(0.0, 6.0, 601)
    Omega, A, w = 0.7, 0.6, 1.3
    q, qd, qdd = (np.zeros((t.size, 4)) for _ in range(3))
    q[:, 1], qd[:, 1] = Omega * t, Omega
    q[:, 3], qd[:, 3], qdd[:, 3] = A * np.sin(w * t), A * w * np.cos(w * t), -A * w * w * np.sin(w * t)
    cues = pilot_cues(SDT, dyn, SimpleNamespace(t=t, q=q, qd=qd, qdd=qdd))
    c, s = np.cos(q[:, 3]), np.sin(q[:, 3])
    np.testing.assert_allclose(cues.angular_velocity, np.column_stack([Omega * c, -Omega * s, qd[:, 3]]),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(cues.angular_acceleration,
                               np.column_stack([-Omega * qd[:, 3] * s, -Omega * qd[:, 3] * c, qdd[:, 3]]),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(cues.specific_force, np.column_stack([c, -s, 0 * c]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cues.g_level, 1.0, atol=1e-12)


def leans(roll_qdd_slow=0.01):
    """"The leans": a slow roll (peak 0.01 rad/s^2 = 0.57 deg/s^2), a hold, then a brisk return."""
    return parse_motion({"name": "leans", "joint": [{"name": "roll", "segment": [
        {"target": 0.3, "qd_max": 0.05, "qdd_max": roll_qdd_slow, "dwell": 2.0},
        {"target": 0.0, "qd_max": 0.5, "qdd_max": 0.5}]}]}, "leans.toml", NAMES)


def test_segments_are_classified_against_the_thresholds(dyn):
    traj = program_planner(leans(), NAMES)({})
    cues = pilot_cues(SDT, dyn, traj)
    slow, brisk = classify(cues, traj.segments)
    assert (slow.name, brisk.name) == ("roll 1", "roll 2")
    # the roll axis is one of the head's axes: its acceleration is the joint's
    assert slow.peak_angular_acceleration == pytest.approx(0.01, rel=1e-9)
    assert brisk.peak_angular_acceleration == pytest.approx(0.5, rel=1e-9)
    assert slow.rotation_sub and not brisk.rotation_sub
    # a 0.3 rad tilt turns the 1 g vector by 0.3 rad: |change| = 2 sin(0.15) g, far above the otoliths' threshold
    assert slow.peak_force_change == pytest.approx(2 * math.sin(0.15), rel=1e-9)
    assert not slow.force_sub and not slow.sub_threshold
    # the thresholds are parameters: a canal threshold below 0.01 rad/s^2 makes the slow roll supra-threshold
    strict = classify(cues, traj.segments, Thresholds(angular_acceleration=0.005))
    assert not strict[0].rotation_sub
    with pytest.raises(ValueError, match="angular_acceleration must be a finite number > 0"):
        Thresholds(angular_acceleration=float("nan"))
    header, *rows = cues_csv(cues).splitlines()
    assert header.split(",")[:5] == ["t", "f_x_g", "f_y_g", "f_z_g", "g_level"] and len(rows) == len(traj.t)
    np.testing.assert_allclose(np.array(rows[-1].split(","), dtype=float)[1:4], cues.specific_force[-1], rtol=1e-11)


def test_margins_match_eq_2_from_the_inverse_dynamics(dyn):
    traj = program_planner(load_motion("typical", NAMES), NAMES, "acc_x50")({})
    got = {(m.joint, m.kind): m for m in margins(traj, SDT, dyn)}
    assert len(got) == 4 * SDT.n
    tau = dyn.inverse_dynamics(traj.q, traj.qd, traj.qdd)
    for k, j in enumerate(SDT.joints):
        act = j.actuator
        tau_m = np.abs(act.rotor_inertia * act.gear_ratio * traj.qdd[:, k] + tau[:, k] / act.gear_ratio)
        i = int(np.argmax(tau_m))
        m = got[(j.name, "rated_torque")]
        assert m.peak == tau_m[i] and m.time == traj.t[i] and m.ratio == tau_m[i] / act.rated_torque
        # the torque at the peak from the independent Newton-Euler oracle
        ref = numpy_rnea(SDT, traj.q[i], traj.qd[i], traj.qdd[i])[k]
        assert abs(act.rotor_inertia * act.gear_ratio * traj.qdd[i, k] + ref / act.gear_ratio) == \
            pytest.approx(m.peak, rel=1e-9)
        speed = np.abs(act.gear_ratio * traj.qd[:, k])
        assert got[(j.name, "rated_speed")].peak == speed.max()
        assert got[(j.name, "qdd_max")].ratio == np.abs(traj.qdd[:, k]).max() / j.qdd_max
    # the run the paper calls "accelerations x50" is over the planetary motor's rating
    assert got[("planetary", "rated_torque")].ratio > 5


def test_a_feasible_motion_is_left_unchanged(dyn):
    plan = program_planner(load_motion("typical", NAMES), NAMES)
    res = stretch_until_feasible(plan, SDT, dyn, "typical.toml")
    assert res.stretch == {} and res.plans == 1
    np.testing.assert_array_equal(res.traj.q, plan({}).q)
    assert max(m.ratio for m in res.margins) <= 1


def test_stretching_makes_an_over_rating_motion_feasible(dyn):
    # yaw: a brisk move at 2 rad/s^2 (over its qdd_max 0.8 and, with the gondola's inertia, its motor's
    # 2380 N m), then a slow one; roll moves slowly after both
    prog = parse_motion({"name": "brisk", "joint": [
        {"name": "yaw", "segment": [{"target": 1.0, "qd_max": 1.0, "qdd_max": 2.0, "dwell": 1.0},
                                    {"target": 0.0, "qd_max": 0.2, "qdd_max": 0.2}]},
        {"name": "roll", "segment": [{"target": 0.2, "qd_max": 0.1, "qdd_max": 0.1, "delay": 12.0}]}]},
        "brisk.toml", NAMES)
    plan = program_planner(prog, NAMES)
    before = plan({})
    assert {(v.joint, v.kind) for v in check_limits(before, SDT, dyn)} >= {("yaw", "qdd_max")}
    res = stretch_until_feasible(plan, SDT, dyn, "brisk.toml")
    assert set(res.stretch) == {0}                          # only the offending segment, yaw 1
    s = res.stretch[0]
    # pure time scaling: qdd by 1/s^2, so qdd_max 0.8 needs s = sqrt(2 / 0.8) unless the torque needs more
    tau_ratio = max(m.ratio for m in margins(before, SDT, dyn) if (m.joint, m.kind) == ("yaw", "rated_torque"))
    assert s == pytest.approx(max(math.sqrt(2.0 / 0.8), math.sqrt(tau_ratio)), rel=1e-3)
    assert all(m.ratio <= 1 + 1e-9 for m in res.margins) and check_limits(res.traj, SDT, dyn) == []
    (_, _, b0, b1, _), (_, _, a0, a1, _) = before.segments[0], res.traj.segments[0]
    assert a1 - a0 == pytest.approx(s * (b1 - b0), abs=2e-3)
    k = NAMES.index("yaw")
    assert np.abs(res.traj.qdd[:, k]).max() == pytest.approx(2.0 / s**2, rel=1e-9)
    # the slow second yaw move is the same profile, only later
    n2 = int(round((before.segments[1][3] - before.segments[1][2]) / before.period))
    i0, j0 = (int(round(tr.segments[1][2] / tr.period)) for tr in (before, res.traj))
    np.testing.assert_allclose(res.traj.qd[j0:j0 + n2, k], before.qd[i0:i0 + n2, k], atol=1e-3)


def test_gravity_over_the_rating_cannot_be_stretched_away(unbalanced):
    path, model, dynamics = unbalanced
    prog = parse_motion({"name": "tilt", "joint": [
        {"name": "pitch", "segment": [{"target": 0.5, "qd_max": 0.1, "qdd_max": 0.1}]}]}, "tilt.toml",
        model.joint_names)
    with pytest.raises(FeasibilityError) as exc:
        stretch_until_feasible(program_planner(prog, model.joint_names), model, dynamics, "tilt.toml")
    msg = str(exc.value)
    assert msg.startswith("tilt.toml: segment 1 'pitch 1': joint 'pitch' rated_torque: the gravity torque alone")
    assert "\n" not in msg and "reaches 1842 N m" in msg and "1350 N m" in msg


@pytest.mark.slow
def test_cli_stretch_error_is_one_line_exit_2_and_writes_nothing(unbalanced, tmp_path):
    path, _, _ = unbalanced
    (tmp_path / "tilt.toml").write_text('name = "tilt"\n[[joint]]\nname = "pitch"\n[[joint.segment]]\n'
                                        "target = 0.5\nqd_max = 0.1\nqdd_max = 0.1\n")
    proc = run_cli(["trajectory", "--model", str(path), "--motion", "tilt.toml", "--stretch", "--csv", "q.csv",
                    "--cues-csv", "c.csv", "-q"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdt-gen: tilt.toml: segment 1 'pitch 1': joint 'pitch' "
                                                   "rated_torque:"), proc.stderr
    assert not (tmp_path / "q.csv").exists() and not (tmp_path / "c.csv").exists()


def test_cli_writes_the_cues_and_the_stretched_motion(tmp_path, dyn):
    (tmp_path / "brisk.toml").write_text('name = "brisk"\n[[joint]]\nname = "yaw"\n[[joint.segment]]\n'
                                         "target = 1.0\nqd_max = 1.0\nqdd_max = 2.0\n")
    proc = run_cli(["trajectory", "--motion", "brisk.toml", "--stretch", "--strict", "--csv", "q.csv",
                    "--cues-csv", "c.csv", "--cues-plot", "c.png"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "stretched 1 segments" in proc.stderr and "yaw 1 x" in proc.stderr
    assert "yaw          rated_torque" in proc.stdout
    q = np.loadtxt(tmp_path / "q.csv", delimiter=",", skiprows=1)
    c = np.loadtxt(tmp_path / "c.csv", delimiter=",", skiprows=1)
    assert np.abs(q[:, 1 + 2 * SDT.n + 1]).max() <= SDT.joints[1].qdd_max * (1 + 1e-9)   # qdd_yaw within its limit
    traj = SimpleNamespace(t=q[:, 0], q=q[:, 1:5], qd=q[:, 5:9], qdd=q[:, 9:13])
    ref = pilot_cues(SDT, dyn, traj)
    np.testing.assert_allclose(c[:, 6:9], ref.angular_velocity, rtol=1e-10, atol=1e-12)
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the cue files are output files like the others: checked before any work
    proc = run_cli(["trajectory", "--cues-csv", "c.csv", "--csv", "c.csv"], tmp_path)
    assert proc.returncode == 2 and "--cues-csv c.csv: is the --csv file too" in proc.stderr


def test_cues_are_the_same_in_blocks(dyn, monkeypatch):
    import sdt_sym.control.cues as cues_module

    q, qd, qdd = states(4, 50, seed=3)
    traj = SimpleNamespace(t=np.arange(50) * 1e-3, q=q, qd=qd, qdd=qdd)
    whole = pilot_cues(SDT, dyn, traj)
    monkeypatch.setattr(cues_module, "CHUNK", 7)
    blocks = pilot_cues(SDT, dyn, traj)
    for field in ("specific_force", "angular_velocity", "angular_acceleration"):
        np.testing.assert_allclose(getattr(blocks, field), getattr(whole, field), rtol=0, atol=1e-15)


def test_a_model_without_a_head_point_is_one_clear_line(tmp_path):
    from dataclasses import replace

    from sdt_sym.model.robot import Point

    with pytest.raises(ValueError, match=r"^model 'sdt' has no point 'pilot_head' \(pilot cues need a \[\[point\]\]"):
        head_point(replace(SDT, points=()))
    two = replace(SDT, points=(Point("a", "pitch", (0, 0, 0)), Point("b", "roll", (0, 0, 0))))
    with pytest.raises(ValueError, match="2 other points \\(a, b\\): name the head point"):
        head_point(two)
    assert head_point(two, "b").link == "roll"
    with pytest.raises(ValueError, match="has no point 'c'; its points are a, b"):
        head_point(two, "c")


def test_stretching_is_bounded(dyn):
    prog = parse_motion({"name": "brisk", "joint": [
        {"name": "yaw", "segment": [{"target": 1.0, "qd_max": 1.0, "qdd_max": 2.0}]}]}, "brisk.toml", NAMES)
    plan = program_planner(prog, NAMES)
    with pytest.raises(FeasibilityError, match=r"^brisk.toml: segment 1 'yaw 1': joint 'yaw' qdd_max: needs the "
                                               r"segment 1\.58\d* times slower, more than the 1\.2 allowed$"):
        stretch_until_feasible(plan, SDT, dyn, "brisk.toml", max_factor=1.2)
    with pytest.raises(FeasibilityError, match="still .* % of the rating after 0 rounds of stretching$"):
        stretch_until_feasible(plan, SDT, dyn, "brisk.toml", max_rounds=0)
    for bad in ({0: 0.5}, {0: float("nan")}, {3: 2.0}):
        with pytest.raises(ValueError, match="brisk.toml: "):
            plan(bad)
