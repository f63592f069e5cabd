"""Motion programs: profiles continuous and within their limits, scaling, validation."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from sdt_sym import load_model
from sdt_sym.control.feasibility import check_limits
from sdt_sym.model.motion import (MotionError, SCENARIOS, load_motion, parse_motion, sample, scurve_pieces,
                                  trapezoid_pieces)

SDT = load_model("sdt")
NAMES = SDT.joint_names


def one_joint(target, v, a, j=None, profile="trapezoidal", start=0.0, dwell=0.0):
    seg = {"target": target, "qd_max": v, "qdd_max": a, "dwell": dwell, "profile": profile}
    if j is not None:
        seg["jerk_max"] = j
    return parse_motion({"name": "m", "joint": [{"name": "yaw", "start": start, "segment": [seg]}]}, "m.toml")


def test_trapezoid_durations_match_closed_form():
    # long move: T = D/v + v/a ; short move (triangle): T = 2 sqrt(D/a)
    for D, v, a in ((3.0, 0.5, 0.2), (0.1, 0.5, 0.2)):
        T = sum(d for d, _, _ in trapezoid_pieces(D, v, a))
        expect = D / v + v / a if D >= v * v / a else 2 * math.sqrt(D / a)
        assert T == pytest.approx(expect, rel=1e-14)


def test_scurve_reaches_distance_and_respects_limits_in_every_case():
    rng = np.random.default_rng(8)
    for _ in range(300):
        D, v, a, j = rng.uniform(0.01, 5), rng.uniform(0.05, 2), rng.uniform(0.05, 3), rng.uniform(0.1, 20)
        pieces = scurve_pieces(D, v, a, j)
        assert all(d >= -1e-15 for d, _, _ in pieces)
        # integrate exactly: distance, and the peaks of velocity and acceleration
        q = vv = 0.0
        vmax = amax = 0.0
        for d, a0, jj in pieces:
            q += vv * d + a0 * d * d / 2 + jj * d**3 / 6
            vv += a0 * d + jj * d * d / 2
            vmax = max(vmax, abs(vv))
            amax = max(amax, abs(a0), abs(a0 + jj * d))
        assert q == pytest.approx(D, rel=1e-9)
        assert abs(vv) < 1e-9 * max(1, v)
        assert vmax <= v * (1 + 1e-9) and amax <= a * (1 + 1e-9)


@pytest.mark.parametrize("profile, j", [("trapezoidal", None), ("scurve", 2.0)])
@pytest.mark.parametrize("target, start", [(1.3, 0.0), (-0.7, 0.4), (0.02, 0.0)])
def test_sampled_profile_is_continuous_within_limits_and_lands_on_the_target(profile, j, target, start):
    v, a, T = 0.4, 0.5, 0.001
    traj = sample(one_joint(target, v, a, j, profile, start, dwell=0.5), NAMES)
    q, qd, qdd = traj.q[:, 1], traj.qd[:, 1], traj.qdd[:, 1]
    assert q[0] == start and q[-1] == target and qd[-1] == 0 and qd[0] == 0
    assert np.all(np.abs(qd) <= v * (1 + 1e-12)) and np.all(np.abs(qdd) <= a * (1 + 1e-12))
    # q and qd continuous: steps bounded by what the limits allow in one period
    assert np.max(np.abs(np.diff(q))) <= v * T * (1 + 1e-9)
    assert np.max(np.abs(np.diff(qd))) <= a * T * (1 + 1e-9)
    # qd is the derivative of q, qdd of qd (central differences, smooth parts)
    np.testing.assert_allclose(np.gradient(q, T)[1:-1], qd[1:-1], atol=a * T)
    if profile == "scurve":
        assert np.max(np.abs(np.diff(qdd))) <= j * T * (1 + 1e-9)          # qdd continuous too
    # joints the program does not name stay put
    assert np.all(traj.q[:, [0, 2, 3]] == 0)


def test_scenarios_scale_limits_and_keep_end_points():
    prog = load_motion("typical", NAMES)
    nominal = sample(prog, NAMES, "nominal")
    fast = sample(prog, NAMES, "vel_x20")
    acc = sample(prog, NAMES, "acc_x50")
    for tr in (fast, acc):
        np.testing.assert_array_equal(tr.q[-1], nominal.q[-1])
        assert tr.q.min() == pytest.approx(nominal.q.min()) and tr.q.max() == pytest.approx(nominal.q.max())
    seg_v = {jp.name: max(s.qd_max for s in jp.segments) for jp in prog.joints}
    for k, name in enumerate(NAMES):
        assert np.abs(fast.qd[:, k]).max() > 3 * np.abs(nominal.qd[:, k]).max()
        assert np.abs(fast.qd[:, k]).max() <= 20 * seg_v[name] * (1 + 1e-12)
        assert np.abs(acc.qdd[:, k]).max() > 3 * np.abs(nominal.qdd[:, k]).max()
    assert fast.duration < nominal.duration and SCENARIOS["vel_x20"].A == 0.125


def test_typical_motion_is_slow_and_within_the_sdt_ratings():
    from sdt_sym import load_dynamics

    traj = sample(load_motion("typical", NAMES), NAMES)
    assert 50 < traj.duration < 70
    assert check_limits(traj, SDT, load_dynamics("sdt")) == []


def test_limits_are_reported_per_joint_and_time():
    from sdt_sym import load_dynamics

    traj = sample(load_motion("typical", NAMES), NAMES, "acc_x50")
    v = check_limits(traj, SDT, load_dynamics("sdt"))
    kinds = {(x.joint, x.kind) for x in v}
    assert ("yaw", "qdd_max") in kinds and ("planetary", "rated_torque") in kinds
    yaw = next(x for x in v if (x.joint, x.kind) == ("yaw", "qdd_max"))
    k = NAMES.index("yaw")
    first = traj.t[np.argmax(np.abs(traj.qdd[:, k]) > SDT.joints[k].qdd_max * (1 + 1e-9))]   # round-off is not a violation
    assert yaw.time == first and yaw.peak == pytest.approx(np.abs(traj.qdd[:, k]).max())
    assert "joint 'yaw'" in str(yaw) and f"t = {first:.3f} s" in str(yaw)


@pytest.mark.parametrize("doc, message", [
    ({"joint": [{"name": "yaw", "segment": [{"target": 1, "qd_max": 1, "qdd_max": 1}]}]}, "m.toml: missing key 'name'"),
    ({"name": "m", "joint": [{"name": "yaww", "segment": []}]}, "m.toml: joint 'yaww': not a joint of the model (did you mean 'yaw'?)"),
    ({"name": "m", "joint": [{"name": "yaw", "segment": [{"target": 1, "qd_max": 0, "qdd_max": 1}]}]},
     "m.toml: joint 'yaw' segment 1: qd_max must be > 0, not 0.0"),
    ({"name": "m", "joint": [{"name": "yaw", "segment": [{"target": float("nan"), "qd_max": 1, "qdd_max": 1}]}]},
     "m.toml: joint 'yaw' segment 1: target must be finite, not nan"),
    ({"name": "m", "joint": [{"name": "yaw", "segment": [{"target": 1, "qd_max": 1}]}]},
     "m.toml: joint 'yaw' segment 1: missing key 'qdd_max'"),
    ({"name": "m", "joint": [{"name": "yaw", "segment": [{"target": 1, "qd_max": 1, "qdd_max": 1, "profile": "scurve"}]}]},
     "m.toml: joint 'yaw' segment 1: an S-curve segment needs jerk_max"),
    ({"name": "m", "joint": [{"name": "yaw", "segment": [{"target": 1, "qd_max": 1, "qdd_max": 1, "dwel": 2}]}]},
     "m.toml: joint 'yaw' segment 1: unknown key 'dwel' (did you mean 'dwell'?)"),
    ({"name": "m", "profile": "cubic", "joint": [{"name": "yaw"}]}, "m.toml: profile must be"),
    ({"name": "m", "joint": [{"name": "roll", "segment": [{"target": 4, "qd_max": 1, "qdd_max": 1}]}]},
     "m.toml: joint 'roll' segment 1: target 4.0 is outside the joint's q_limits [-3.0, 3.0]"),
    ({"name": "m", "interpolation_period": -1, "joint": [{"name": "yaw"}]}, "m.toml: interpolation_period must be > 0"),
])
def test_broken_motions_get_clear_errors(doc, message):
    limits = {"roll": (-3.0, 3.0)}
    with pytest.raises(MotionError) as exc:
        parse_motion(doc, "m.toml", NAMES, limits)
    assert any(p.startswith(message) for p in exc.value.problems), exc.value.problems


def test_unknown_bundled_motion():
    with pytest.raises(MotionError, match="no such bundled motion"):
        load_motion("typcial")


# ----------------------------------------------------------------------------- bounded input
from pathlib import Path  # noqa: E402

from sdt_sym.model.motion import MAX_JOINT_SAMPLES, MAX_SEGMENTS  # noqa: E402

TYPICAL = (Path(__file__).parents[2] / "sdt_sym" / "motions" / "typical.toml").read_text()
HEAD = TYPICAL.split("[[joint]]", 1)[0]
SEG = "[[joint.segment]]\ntarget = 1.0\nqd_max = 0.5\nqdd_max = 0.5\njerk_max = 1.0\n"


def _motion_problems(text: str, tmp_path) -> list[str]:
    f = tmp_path / "m.toml"
    f.write_text(text)
    with pytest.raises(MotionError) as exc:
        load_motion(f, NAMES, {j.name: j.q_limits for j in SDT.joints})
    assert all(line.startswith(f"{f}: ") and "\n" not in line for line in exc.value.problems)
    return exc.value.problems


@pytest.mark.parametrize("body, message", [
    ('[[joint]]\nname = "yaw"\nsegment = 5\n', "joint 'yaw': segment must be an array of [[joint.segment]] tables, not int"),
    ('[[joint]]\nname = "yaw"\nsegment = "3"\n', "joint 'yaw': segment must be an array of [[joint.segment]] tables, not str"),
    ('[[joint]]\nname = "yaw"\n[joint.segment]\ntarget = 1.0\nqd_max = 0.5\nqdd_max = 0.5\njerk_max = 1.0\n',
     "joint 'yaw': segment must be an array of [[joint.segment]] tables, not one table"),
    ('[[joint]]\nname = "yaw"\n' + SEG * (MAX_SEGMENTS + 1), f"joint 'yaw': {MAX_SEGMENTS + 1} segments; at most {MAX_SEGMENTS}"),
    ('[[joint]]\nname = "yaw"\n' + SEG.replace("target = 1.0", "target = " + "9" * 400),
     "joint 'yaw' segment 1: target is an integer of 400 digits; at most 1e+06 in magnitude"),
    ('[[joint]]\nname = "yaw"\n' + SEG.replace("qd_max = 0.5", "qd_max = 1e-12"),
     "joint 'yaw' segment 1: qd_max is 1e-12; at least 1e-09"),
    ('[[joint]]\nname = "yaw"\n' + SEG.replace("qd_max = 0.5", "qd_max = 1e-6"),
     "interpolation_period: the motion lasts 1e+06 s (joint 'yaw' ends last)"),
    ('[[joint]]\nname = "yaw"\n' + SEG + "dwell = 1e7\n", "joint 'yaw' segment 1: dwell is 1e+07; at most 1e+06 s"),
    ('joint = 3\n', "joint must be an array of [[joint]] tables"),
])
def test_hostile_motion_values_get_one_line(tmp_path, body, message):
    problems = _motion_problems(HEAD + body, tmp_path)
    assert len(problems) == 1 and message in problems[0], problems


@pytest.mark.parametrize("old, new, message", [
    ("interpolation_period = 0.001", "interpolation_period = 1e-9", "interpolation_period is 1e-09; at least 1e-06 s"),
    ("interpolation_period = 0.001", "interpolation_period = 2.0", "interpolation_period is 2; at most 1 s"),
    ("interpolation_period = 0.001", "interpolation_period = 1e-6", "at most 8e+06 joint samples"),
    ('model = "sdt"', "model = 4", "model must be a string, not int"),
    ('name = "typical"', 'name = "two\\nlines"', "name must be one line of printable text"),
])
def test_hostile_top_level_values_get_one_line(tmp_path, old, new, message):
    assert old in TYPICAL
    problems = _motion_problems(TYPICAL.replace(old, new), tmp_path)
    assert len(problems) == 1 and message in problems[0], problems


def test_the_sample_budget_allows_the_bundled_motion_and_guards_sample():
    prog = load_motion("typical", NAMES)
    traj = sample(prog, NAMES)
    assert len(traj.t) * len(NAMES) <= MAX_JOINT_SAMPLES
    with pytest.raises(MotionError, match="joint samples a run may hold"):
        sample(prog, NAMES, period=1e-6)               # a caller's period is held to the same budget


@pytest.mark.parametrize("special", ["/dev/zero", "fifo"])
def test_motion_files_are_regular_files(tmp_path, special):
    path = Path(special) if special.startswith("/") else tmp_path / "f.toml"
    if special == "fifo":
        os.mkfifo(path)
    with pytest.raises(MotionError) as exc:
        load_motion(path, NAMES)
    assert len(exc.value.problems) == 1 and "only a regular file is read" in exc.value.problems[0]
