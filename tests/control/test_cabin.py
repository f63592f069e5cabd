"""Cabin programs: the gimbal inverse kinematics, the arm's G level, coordinated mode, bad programs."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sdt_sym import cli, load_model
from sdt_sym.control.cabin import (CabinTrajectory, attitude_matrix, forward_attitude, gimbal_chain, plan_cabin,
                                   solve_gimbals)
from sdt_sym.control.feasibility import check_limits
from sdt_sym.control.generated import dynamics_for
from sdt_sym.model.cabin import CabinError, bundled_cabin_programs, load_cabin_program, parse_cabin_program
from sdt_sym.model.motion import Trajectory

SDT = load_model("sdt")
CHAIN = gimbal_chain(SDT)
G0 = 9.81                         # |gravity| of sdt.toml


def program(*segments, **top):
    return parse_cabin_program({"name": "p", **top, "segment": list(segments)}, "p.toml")


def random_attitudes(count, seed=14):
    """Roll, pitch, heading away from lock (|roll| < 80 deg at any pitch keeps cos q3 > sin 10 deg)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-1.4, 1.4, count), rng.uniform(-1.5, 1.5, count),
                            rng.uniform(-math.pi, math.pi, count)])


def gimbals(att, branch):
    series = [att[None, :, i] for i in range(3)]
    (q2, q3, q4), cb = solve_gimbals(CHAIN, series, branch)
    return np.column_stack([q2[0], q3[0], q4[0]]), cb


def head_in_level_frame_pinocchio(q):
    """L^T Rot(u0, q1)^T R_04 C with R_04 from Pinocchio's forward kinematics of the same DH chain."""
    pin = pytest.importorskip("pinocchio")
    from sdt_sym.model.kinematics import link_transforms, rz
    from references import pinocchio_model

    pm = pinocchio_model(SDT)
    data = pm.createData()
    post = link_transforms(SDT)[-1][1][:3, :3]
    out = []
    for qk in q:
        pin.forwardKinematics(pm, data, qk)
        R04 = data.oMi[4].rotation @ post
        out.append(CHAIN.L.T @ rz(qk[0]).T @ R04 @ CHAIN.C)
    return np.array(out)


# ----------------------------------------------------------------------------- inverse kinematics
def test_structure_read_from_the_dh_table():
    """The SDT's numbers as sdt.toml gives them: arm a = 3.0 m, vertical planetary axis, and the
    gimbals realising heading, then roll about the pilot's fore-aft axis, then pitch."""
    assert CHAIN.radius == pytest.approx(3.0, abs=1e-12)
    assert np.allclose(CHAIN.axis, [0, 0, 1], atol=1e-12)
    w1, w2, w3 = CHAIN.F.T
    x_l, y_l, z_l = CHAIN.L.T
    assert abs(abs(w1 @ z_l) - 1) < 1e-12 and abs(abs(w2 @ x_l) - 1) < 1e-12 and abs(abs(w3 @ y_l) - 1) < 1e-12
    assert CHAIN.omega_max == pytest.approx(4.6)                  # qd_max, below 3000 rpm / 67.2


@pytest.mark.parametrize("branch", [1, 2])
def test_ik_round_trip_against_independent_forward_kinematics(branch):
    att = random_attitudes(500)
    g, cb = gimbals(att, branch)
    assert cb.min() > math.sin(math.radians(10))
    q1 = np.random.default_rng(3).uniform(-10, 10, len(att))
    q = np.column_stack([q1, g])
    target = attitude_matrix(att)
    err_numpy = np.abs(forward_attitude(SDT, CHAIN, q) - target).max()
    err_pin = np.abs(head_in_level_frame_pinocchio(q[:100]) - target[:100]).max()
    assert err_numpy <= 1e-9 and err_pin <= 1e-9, (err_numpy, err_pin)
    inside = np.abs(g[:, 1]) < math.pi / 2
    assert inside.all() if branch == 1 else not inside.any()


def test_the_two_branches_are_distinct_solutions_of_one_attitude():
    att = random_attitudes(200, seed=5)
    a, _ = gimbals(att, 1)
    b, _ = gimbals(att, 2)
    wrap = lambda x: (x + math.pi) % (2 * math.pi) - math.pi       # noqa: E731
    # branch 2 = (q2 + pi, pi - q3, q4 + s pi): checked entry by entry, and both reach the attitude
    assert np.abs(wrap(b[:, 0] - a[:, 0] - math.pi)).max() < 1e-12
    assert np.abs(wrap(b[:, 1] - (math.pi - a[:, 1]))).max() < 1e-12
    assert np.abs(wrap(b[:, 2] - a[:, 2] - math.pi)).max() < 1e-12
    assert np.abs(wrap(a[:, 1] - b[:, 1])).min() > 0.1


def test_derivatives_are_exact_and_the_path_continuous_across_segments():
    prog = program({"kind": "ramp", "roll": 40, "pitch": -25, "heading": 120, "duration": 4.0},
                   {"kind": "ramp", "g": 1.5, "duration": 8.0, "profile": "scurve"},
                   {"kind": "ramp", "roll": -30, "pitch": 10, "heading": -60, "duration": 3.0, "profile": "scurve"},
                   {"kind": "hold", "duration": 1.0}, branch=2)
    tr = plan_cabin(SDT, prog)
    assert isinstance(tr, CabinTrajectory) and isinstance(tr, Trajectory) and tr.branch == 2
    assert not tr.gimbal_lock and tr.fk_error <= 1e-9
    dt = tr.period
    # central differences of q and qd: O(dt^2) where the motion is smooth (away from the boundaries,
    # where qdd of a cosine ramp jumps); a wrong analytic derivative would be off by O(1)
    bounds = np.array([s[2] for s in tr.segments] + [tr.segments[-1][3]])
    smooth = np.min(np.abs(tr.t[:, None] - bounds[None, :]), axis=1) > 3 * dt
    smooth[[0, -1]] = False
    fd_qd = (tr.q[2:] - tr.q[:-2]) / (2 * dt)
    fd_qdd = (tr.qd[2:] - tr.qd[:-2]) / (2 * dt)
    s = smooth[1:-1]
    assert np.abs(fd_qd - tr.qd[1:-1])[s].max() < 1e-5
    assert np.abs(fd_qdd - tr.qdd[1:-1])[s].max() < 1e-4
    # continuity everywhere, boundaries included: no step bigger than the rates allow
    assert (np.abs(np.diff(tr.q, axis=0)) <= np.abs(tr.qd).max(axis=0) * dt * 1.001 + 1e-12).all()
    assert (np.abs(np.diff(tr.qd, axis=0)) <= np.abs(tr.qdd).max(axis=0) * dt * 1.001 + 1e-12).all()
    assert np.abs(tr.q[:, 2]).min() > math.pi / 2                 # branch 2 kept from start to end


def test_gimbal_lock_is_reported_at_the_time_the_attitude_reaches_it():
    T, margin = 10.0, math.radians(1.0)
    tr = plan_cabin(SDT, program({"kind": "ramp", "roll": 90, "duration": T}, {"kind": "hold", "duration": 1}))
    # roll(t) = 90 deg (1 - cos(pi t / T)) / 2 reaches 89 deg at t*; lock is cos q3 < sin(1 deg), and at
    # level pitch and heading |cos q3| = cos(roll)
    t_star = T / math.pi * math.acos(1 - 2 * (math.pi / 2 - margin) / (math.pi / 2))
    assert len(tr.gimbal_lock) == 1
    t_lock, att = tr.gimbal_lock[0]
    assert t_star <= t_lock < t_star + tr.period + 1e-12
    assert math.degrees(att[0]) == pytest.approx(89.0, abs=0.01) and att[1] == att[2] == 0.0


# ----------------------------------------------------------------------------- the arm and the G level
def test_sustained_g_matches_the_engines_point_acceleration():
    prog = program({"kind": "ramp", "g": 2.5, "duration": 30.0, "profile": "scurve"},
                   {"kind": "hold", "duration": 2.0, "name": "sustained"})
    tr = plan_cabin(SDT, prog)
    dyn = dynamics_for(SDT)
    _, _, acc = dyn.point("pilot_head", tr.q, tr.qd, tr.qdd)
    G = np.linalg.norm(acc - np.array(SDT.gravity), axis=1) / G0
    hold = tr.t >= tr.segments[1][2]
    assert np.abs(G[hold] - 2.5).max() < 1e-9
    # the arm rate from |f|^2 = g0^2 + (w^2 R)^2: w = sqrt(g0 sqrt(G^2 - 1) / R), R = 3 m (sdt.toml a)
    assert np.abs(tr.qd[hold, 0] - math.sqrt(G0 * math.sqrt(2.5**2 - 1) / 3.0)).max() < 1e-12
    assert np.abs(tr.g_command[hold] - 2.5).max() < 1e-12
    # in the ramp the tangential acceleration adds to the commanded G: g_level is what the head gets
    assert np.abs(G - tr.g_level).max() < 1e-9 and (tr.g_level - tr.g_command).max() > 1e-4


def test_coordinated_mode_keeps_the_specific_force_on_the_head_to_seat_axis():
    prog = program({"kind": "coordinated", "g": 1.6, "onset": 0.05, "profile": "scurve"},
                   {"kind": "coordinated", "g": 2.2, "heading": 70, "onset": 0.1, "profile": "scurve"},
                   {"kind": "hold", "duration": 3.0})
    tr = plan_cabin(SDT, prog)
    dyn = dynamics_for(SDT)
    _, _, acc = dyn.point("pilot_head", tr.q, tr.qd, tr.qdd)
    f = acc - np.array(SDT.gravity)
    from sdt_sym.model.kinematics import rz

    H = np.array([rz(q1) for q1 in tr.q[:, 0]]) @ CHAIN.L @ forward_attitude(SDT, CHAIN, tr.q)   # base frame
    f_head = np.einsum("kji,kj->ki", H, f)
    assert np.abs(f_head[:, :2]).max() / np.linalg.norm(f, axis=1).min() < 1e-9
    assert (f_head[:, 2] < 0).all()                                 # from the seat toward the head
    # the gondola is banked by acos(1 / G) at the sustained end; heading as commanded
    end = -1
    assert tr.g_level[end] == pytest.approx(2.2, abs=1e-12)
    assert math.cos(tr.attitude[end, 0]) * math.cos(tr.attitude[end, 1]) == pytest.approx(1 / 2.2, abs=1e-12)
    assert math.degrees(tr.attitude[end, 2]) == pytest.approx(70.0, abs=1e-12)


def test_stretch_lengthens_a_segment_and_lowers_its_onset():
    prog = program({"kind": "ramp", "g": 2.0, "onset": 0.05, "profile": "scurve"})
    a = plan_cabin(SDT, prog)
    b = plan_cabin(SDT, prog, stretch={0: 2.0})
    assert b.segments[0][3] == pytest.approx(2 * a.segments[0][3], rel=1e-12)
    rate = lambda tr: np.abs(np.gradient(tr.g_command, tr.period)).max()   # noqa: E731
    assert rate(b) == pytest.approx(rate(a) / 2, rel=1e-3)
    with pytest.raises(CabinError, match="stretch: segment 0: the factor must be a number from 1"):
        plan_cabin(SDT, prog, stretch={0: 0.5})


@pytest.mark.parametrize("name", ["coordinated_turn", "leans", "coriolis", "somatogravic", "graveyard_spin"])
def test_bundled_profiles_plan_within_the_sdts_limits(name):
    assert name in bundled_cabin_programs()
    tr = plan_cabin(SDT, load_cabin_program(name))
    assert not tr.gimbal_lock and tr.fk_error <= 1e-9
    assert check_limits(tr, SDT, dynamics_for(SDT)) == []
    peak = {"coordinated_turn": 3.0, "leans": 1.00244, "coriolis": 1.1, "somatogravic": 1.044, "graveyard_spin": 1.1}[name]
    assert tr.g_command.max() == pytest.approx(peak, abs=1e-12)


def test_other_models_are_refused_in_one_line():
    for name in ("puma560", "planar_2r", "arm7"):
        with pytest.raises(CabinError) as exc:
            plan_cabin(load_model(name), program({"kind": "hold", "duration": 1}))
        assert len(exc.value.problems) == 1 and "yaw-roll-pitch gimbal" in exc.value.problems[0]


@pytest.mark.parametrize("edit,why", [
    (('name = "roll"\na = 0.0\nalpha = "pi/2"', 'name = "roll"\na = 0.0\nalpha = 0.0'),
     "the gimbal axes (joints 2, 3, 4) are not each perpendicular to the next"),
    (("position = [0.0, 0.0, 0.0]", "position = [0.0, 0.0, 0.4]"),
     "pilot_head is not on the yaw axis (the head must be at the gimbal centre)"),          # along the pitch axis
    (('gravity = [0.0, 0.0, -9.81]', 'gravity = [0.0, -9.81, 0.0]'),
     "joint 1 does not turn about the vertical (its axis is not parallel to gravity)"),
])
def test_an_sdt_of_another_structure_is_refused(edit, why, tmp_path):
    from importlib import resources

    text = (resources.files("sdt_sym") / "models" / "sdt.toml").read_text()
    assert edit[0] in text
    (tmp_path / "sdt.toml").write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(CabinError) as exc:
        plan_cabin(load_model(tmp_path / "sdt.toml"), program({"kind": "hold", "duration": 1}))
    assert exc.value.problems == [f"sdt: not a planetary arm with a yaw-roll-pitch gimbal (the SDT's structure): {why}"]


# ----------------------------------------------------------------------------- bad programs, via the CLI
GOOD = 'name = "bad"\nmodel = "sdt"\n'
# The numbers in the messages: 6.548 G = sqrt(1 + (4.6^2 3 / 9.81)^2) (qd_max and a of sdt.toml); a
# cosine roll ramp to 95 deg over 5 s is within 1 deg of lock (89 deg) from t = 5/pi acos(1 - 2 89/95)
# = 4.1917 s, the first sample after it 4.192 s; coordinated flight at 2 G banks by acos(1/2) = 60 deg.
BAD = [
    ('[[segment]]\nkind = "hold"\nduraton = 2.0\n',
     ["bad.toml: segment 1: unknown key 'duraton' (did you mean 'duration'?)",
      "bad.toml: segment 1: missing key 'duration' (a hold needs one)"]),
    ('[[segment]]\nkind = "rampp"\nduration = 2.0\n',
     ["bad.toml: segment 1: kind must be one of hold, ramp, coordinated, not 'rampp' (did you mean 'ramp'?)"]),
    ('[[segment]]\nname = "up"\nkind = "ramp"\ng = 0.5\nduration = 9.0\n',
     ["bad.toml: segment 1 'up': g is 0.5; it must be from 1 to 15 G"]),
    ('[[segment]]\nname = "up"\nkind = "ramp"\ng = 7.0\nduration = 9.0\n',
     ["bad.toml: segment 1 'up': g: 7 G is above the 6.548 G the arm gives at the arm's qd_max (4.6 rad/s, arm "
      "radius 3 m)"]),
    ('[[segment]]\nkind = "hold"\nduration = 2.0\nroll = 10.0\n',
     ["bad.toml: segment 1: roll: a hold keeps the attitude and the G level; targets belong in a ramp or "
      "coordinated segment"]),
    ('[[segment]]\nkind = "coordinated"\ng = 2.0\npitch = 5.0\nduration = 20.0\nprofile = "scurve"\n',
     ["bad.toml: segment 1: pitch: a coordinated segment sets roll and pitch from the specific force; only "
      "heading and g are commanded"]),
    ('[[segment]]\nkind = "ramp"\nroll = 20.0\nduration = 2.0\nprofile = "linear"\n',
     ['bad.toml: segment 1: profile: "linear" is for G only: an attitude ramp needs a rate that starts and ends '
      'at 0 ("cosine" or "scurve")']),
    ('[[segment]]\nname = "tilt"\nkind = "ramp"\nroll = 95.0\nduration = 5.0\n',
     ["bad.toml: segment 1 'tilt': roll, pitch: unreachable attitude at t = 4.192 s: roll 89.009, pitch 0, heading "
      "0 deg is within 1 deg of gimbal lock (the pitch axis along the yaw axis)"]),
    ('[[segment]]\nkind = "ramp"\ng = 2.0\nduration = 20.0\n[[segment]]\nname = "turn"\nkind = "coordinated"\n'
     'duration = 5.0\n',
     ["bad.toml: segment 2 'turn': roll: the commanded roll jumps from 0 to -60 deg at t = 20 s (ramp the "
      "attitude to it first)"]),
    ('[[segment]]\nkind = "coordinated"\ng = 2.0\nduration = 20.0\n[[segment]]\nkind = "hold"\nduration = 1.0\n',
     ["bad.toml: segment 2: pitch: the commanded pitch rate jumps from 0.514445 to 0 deg/s at t = 20 s (a "
      "coordinated G ramp needs profile \"scurve\", whose onset rate and its rate start and end at 0)"]),
    ('interpolation_period = 1e-6\n[[segment]]\nkind = "hold"\nduration = 90000.0\n',
     ["bad.toml: interpolation_period: the program lasts 90000 s, 9e+10 samples at 1e-06 s for 4 joints; at most "
      "8e+06 joint samples are allowed: shorten the program or lengthen the period"]),
    ('start = { g = 2.0 }\n[[segment]]\nkind = "coordinated"\nduration = 1.0\n',
     ["bad.toml: start: roll: is 0 deg, but the coordinated segment 1 starts at -60 deg (set start's roll and "
      "pitch to it, or start with a ramp)"]),
    ('branch = 3\nstart = { g = 1.0, rol = 2 }\n',
     ["bad.toml: branch must be 1 or 2, not 3", "bad.toml: start: unknown key 'rol' (did you mean 'roll'?)",
      "bad.toml: at least one [[segment]] table is needed"]),
]


@pytest.mark.parametrize("body,lines", BAD, ids=[f"bad{k}" for k in range(len(BAD))])
def test_bad_programs_one_line_each_exit_2_nothing_written(body, lines, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text(GOOD + body)
    code = cli.main(["trajectory", "--cabin", "bad.toml", "--csv", "out.csv", "--plot", "out.png", "-q"])
    err = capsys.readouterr().err.splitlines()
    assert code == 2
    assert [line for line in err if "warning" not in line] == lines
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_devices_and_unknown_names_are_refused(capsys):
    assert cli.main(["trajectory", "--cabin", "/dev/zero", "-q"]) == 2
    assert "--cabin /dev/zero: the cabin program is a device; only a regular file is read" in capsys.readouterr().err
    assert cli.main(["trajectory", "--cabin", "lean", "-q"]) == 2
    assert capsys.readouterr().err.strip().endswith("(did you mean 'leans'?)")
    assert cli.main(["trajectory", "--cabin", "leans", "--model", "puma560", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sdt-gen: puma560: not a planetary arm") or "puma560: not a planetary arm" in err[-1]


def test_cabin_replaces_motion_and_scenario(capsys):
    assert cli.main(["trajectory", "--cabin", "leans", "--scenario", "vel_x20", "-q"]) == 2
    assert capsys.readouterr().err.strip() == "sdt-gen: --cabin plans its own motion: drop --motion and --scenario"


@pytest.mark.slow
def test_cli_writes_the_joint_trajectory(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert cli.main(["trajectory", "--cabin", "leans", "--csv", str(out), "-q"]) == 0
    rows = out.read_text().splitlines()
    header = rows[0].split(",")
    assert header[:5] == ["t_s", "q_planetary_rad", "q_yaw_rad", "q_roll_rad", "q_pitch_rad"]
    assert header[5] == "qd_planetary_rad_s" and header[9] == "qdd_planetary_rad_s2"
    assert header[-5:] == ["roll_L_rad", "pitch_L_rad", "heading_L_rad", "g_command_g", "g_level_g"]
    data = np.array([r.split(",") for r in rows[1:]], dtype=float)
    tr = plan_cabin(SDT, load_cabin_program("leans"))
    assert np.array_equal(data[:, 1:5], tr.q) and np.array_equal(data[:, 0], tr.t)
