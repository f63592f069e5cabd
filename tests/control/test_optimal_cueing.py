"""Optimal and receding-horizon cueing (sdt_sym/control/optimal_cueing.py).

The optimiser's model is checked against the package's independent numeric paths: its perception
recursion against perception.py's ``perceive`` (numpy prefix scans), its cues against
``pilot_cues`` (numpy link rotations, the compiled point function), its motor torque against
feasibility.py's eq. (2) on the compiled inverse dynamics and its gimbal-lock measure against the
numpy joint frames.  Its output is checked through the same independent paths: every limit and
rating by ``check_limits`` at 1 ms, the gimbal distance from the numpy frames, the nonlinear closed
loop with saturation (no saturated period), and the perceived motion by ``perceive``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sdt_sym import load_model
from sdt_sym.control.cues import pilot_cues
from sdt_sym.control.feasibility import check_limits, motor_series
from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.cueing import closed_loop, cue, flight_perception, score, sdt_perception
from sdt_sym.control.optimal_cueing import (PRERUN_SUBSTEP, CueFunctions, CueingError, CueOptions, CueWeights,
                                            OptimalCueResult, mpc_cue, optimal_cue, perception_casadi)
from sdt_sym.control.perception import PerceptionParameters, perceive
from sdt_sym.model.flight import Flight
from sdt_sym.model.kinematics import chain_frames
from sdt_sym.model.motion import Trajectory


@pytest.fixture(scope="module")
def sdt():
    model = load_model("sdt")
    return model, dynamics_for(model)


@pytest.fixture(scope="module")
def fns(sdt):
    return CueFunctions(*sdt)


def bank_entry(duration: float, rate_deg: float = 10.0, ramp: float = 2.0, dt: float = 0.05):
    """A flight that rolls at ``rate_deg`` deg/s for ``ramp`` s then holds, the G vector along the head's z
    (a coordinated entry: G = 1 / cos(bank)), the turn's yaw rate g tan(bank) / V at V = 100 m/s."""
    t = np.arange(0.0, duration + 1e-9, dt)
    bank = np.radians(rate_deg) * np.clip(t, 0, ramp)
    rate = np.where(t < ramp, np.radians(rate_deg), 0.0)
    turn = 9.80665 * np.tan(bank) / 100.0
    f = np.column_stack([0 * t, 0 * t, -1 / np.cos(bank)])
    w = np.column_stack([rate, turn * np.sin(bank), turn * np.cos(bank)])
    return Flight(t=t, f_H=f, omega_H=w, name="bank entry", source="bank entry")


def channel_rms(model, dyn, flight, traj=None) -> dict:
    """cueing.score's RMS per channel of the SDT along ``traj`` (None: the SDT at rest) against the flight."""
    pf = flight_perception(flight)
    if traj is None:
        K = len(flight.t)
        ps = perceive(flight.t - flight.t[0], np.zeros((K, 3)), np.tile([0.0, 0.0, -1.0], (K, 1)))
    else:
        ps = sdt_perception(model, dyn, traj)
    return {c.key: c.rms for c in score(pf, ps).channels}


def rate_and_tilt(rms: dict) -> tuple[float, float]:
    return (math.hypot(*(rms[f"perceived_{a}_rate"] for a in ("roll", "pitch", "yaw"))),
            math.hypot(rms["perceived_roll"], rms["perceived_pitch"]))


def test_casadi_perception_equals_perception_py():
    """The optimiser's recursion is perception.py's discretisation: the same output on the same samples
    (uneven steps, rotation about every axis, a specific force that tilts and changes magnitude)."""
    rng = np.random.default_rng(3)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.01, 0.3, 120)]))
    w = np.column_stack([0.4 * np.sin(0.7 * t), 0.3 * np.cos(1.1 * t), 0.5 * np.sin(0.3 * t) + 0.2])
    f = np.column_stack([0.3 * np.sin(0.5 * t), 0.2 * np.cos(0.9 * t), -1.0 - 0.4 * np.sin(0.2 * t)])
    p = PerceptionParameters(time_constant=(5.0, 7.0, 14.0), tilt=12.0)
    wp, d = perception_casadi(t, w, f, p)
    per = perceive(t, w, f, p)
    assert np.abs(per.perceived_velocity).max() > 0.1 and np.abs(per.perceived_down[:, :2]).max() > 0.1
    np.testing.assert_allclose(wp, per.perceived_velocity, atol=1e-12)
    np.testing.assert_allclose(d, per.perceived_down, atol=1e-12)


def test_cue_functions_equal_the_numeric_cues(sdt, fns):
    """f_H and omega_H of the CasADi functions (Trace frames, the serialized point function) against
    pilot_cues (numpy rotations, compiled point); the motor torque against eq. (2) of feasibility.py on
    the compiled inverse dynamics; the lock measure against the numpy joint frames."""
    model, dyn = sdt
    rng = np.random.default_rng(5)
    K = 40
    q, qd, qdd = rng.uniform(-2, 2, (K, 4)), rng.uniform(-1, 1, (K, 4)), rng.uniform(-1, 1, (K, 4))
    traj = Trajectory(t=np.arange(K) * 0.1, q=q, qd=qd, qdd=qdd, joint_names=model.joint_names, period=0.1,
                      motion="random", scenario=None)
    cues = pilot_cues(model, dyn, traj)
    f, w = fns.cues.map(K)(q.T, qd.T, qdd.T)
    np.testing.assert_allclose(np.asarray(f).T, cues.specific_force, atol=1e-10)
    np.testing.assert_allclose(np.asarray(w).T, cues.angular_velocity, atol=1e-10)
    tau = np.asarray(fns.motor_torque.map(K)(q.T, qd.T, qdd.T)).T
    np.testing.assert_allclose(tau, motor_series(traj, model, dyn)["tau_m"], rtol=1e-10, atol=1e-8)
    lock = np.asarray(fns.lock.map(K)(q.T)).ravel()
    # |cos q3| = |w_yaw x w_pitch| of the numpy joint frames (0 when the pitch axis is along the yaw axis)
    far = [np.linalg.norm(np.cross(fr[1][0][:3, 2], fr[3][0][:3, 2])) for fr in (chain_frames(model, qi) for qi in q)]
    np.testing.assert_allclose(np.abs(lock), far, atol=1e-12)
    # on the SDT it is cos of the roll joint (lock at roll = +-90 deg, docs/cabin-format.md), sign included
    np.testing.assert_allclose(lock, np.cos(q[:, 2]), atol=1e-12)


def lock_distance(model, q) -> np.ndarray:
    """Angle of the pitch axis from the yaw axis (90 deg: farthest from lock), numpy frames."""
    out = []
    for qi in q[::10]:
        fr = chain_frames(model, qi)
        out.append(math.acos(min(1.0, abs(float(fr[1][0][:3, 2] @ fr[3][0][:3, 2])))))
    return np.array(out)


def assert_honours_limits(model, dyn, res, opt):
    traj = res.traj
    assert np.all(np.diff(traj.t) > 0) and np.allclose(np.diff(traj.t)[:-1], opt.sample)
    assert check_limits(traj, model, dyn) == []
    # the lock distance is a constraint at the nodes; between them it may dip by a fraction of it; the
    # gimbals stay on branch 1 (|roll| < 90 deg: the washout's, cabin.solve_gimbals)
    assert lock_distance(model, traj.q).min() >= 0.99 * opt.lock_margin
    assert np.cos(traj.q[:, 2]).min() > 0
    loop = closed_loop(model, dyn, traj)
    assert not loop.saturated and loop.status == "settled", loop.problems
    assert min(loop.torque_margin) > 0
    # it ends at rest, where the closed loop's hold keeps it
    assert np.abs(traj.qd[-1]).max() < 1e-3 and np.abs(traj.qdd[-1]).max() < 1e-3


def test_a_tiny_flight_solves_within_every_limit(sdt, fns):
    """The offline optimum of a 4 s bank entry: IPOPT succeeds; the 1 ms trajectory honours every limit
    and rating (check_limits), the gimbal distance and the closed loop; the plan's perception states
    are perceive() of the plan's own cues; its perceived motion is nearer the flight's than rest's."""
    model, dyn = sdt
    flight = bank_entry(4.0)
    opt = CueOptions(step=0.25, runout=6.0, runout_step=1.0, prerun=0.0)
    res = optimal_cue(model, dyn, flight, opt)
    assert res.stats["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert isinstance(res, OptimalCueResult) and res.traj.t[0] == 0.0
    assert res.traj.t[-1] == pytest.approx(flight.t[-1] + opt.runout) and res.traj.segments[0][3] == flight.t[-1]
    assert_honours_limits(model, dyn, res, opt)
    # the optimiser's perception states: perceive() on the nodes' cues (tolerance: IPOPT's)
    t, X = res.plan["t"], res.plan["x"]
    node = Trajectory(t=t, q=X[:, :4], qd=X[:, 4:8], qdd=X[:, 8:12], joint_names=model.joint_names, period=opt.step,
                      motion="nodes", scenario=None)
    cues = pilot_cues(model, dyn, node)
    per = perceive(t, cues.angular_velocity, cues.specific_force)
    p = PerceptionParameters()
    ka = np.array([p.adaptation / (tau - p.adaptation) for tau in p.time_constant])
    kb = np.array([tau / (tau - p.adaptation) for tau in p.time_constant])
    wp = cues.angular_velocity + ka * X[:, 12:15] - kb * X[:, 15:18]
    np.testing.assert_allclose(wp, per.perceived_velocity, atol=1e-5)
    np.testing.assert_allclose(X[:, 18:21] / np.linalg.norm(X[:, 18:21], axis=1)[:, None], per.perceived_down,
                               atol=1e-5)
    # nearer the flight's perceived motion than the SDT at rest, in rate and in the perceived vertical
    # (cueing.score on the 1 ms trajectory)
    mine = rate_and_tilt(channel_rms(model, dyn, flight, res.traj))
    rest = rate_and_tilt(channel_rms(model, dyn, flight))
    assert mine[0] < 0.5 * rest[0] and mine[1] < 0.5 * rest[1]


@pytest.mark.slow
def test_the_best_start_keeps_the_lower_cost_of_rest_and_the_homotopy(sdt):
    """start="best": its cost from rest is that of an independent solve with start="rest", and
    the plan kept is the lower of that and the homotopy's, within every limit."""
    model, dyn = sdt
    flight = bank_entry(2.0, ramp=1.5)
    opt = CueOptions(step=0.25, runout=4.0, runout_step=1.0, start="best", prerun=0.0)
    best = optimal_cue(model, dyn, flight, opt)
    rest = optimal_cue(model, dyn, flight, dataclasses.replace(opt, start="rest"))
    costs = best.stats["costs"]
    assert set(costs) <= {"rest", "homotopy"} and "rest" in costs
    assert costs["rest"] == pytest.approx(rest.stats["cost"], rel=1e-9)
    assert best.stats["cost"] == min(costs.values()) and best.stats["start"] == min(costs, key=costs.get)
    assert best.stats["cost"] <= rest.stats["cost"] * (1 + 1e-12)
    assert_honours_limits(model, dyn, best, opt)


def test_mpc_records_every_step_and_honours_every_limit(sdt):
    """Receding horizon on a 2 s bank entry at 20 Hz: one solve time per period, every limit honoured
    (as above), nearer the flight's perceived rate than rest."""
    model, dyn = sdt
    flight = bank_entry(2.0, ramp=1.5)
    opt = CueOptions(horizon=1.5, runout=6.0, runout_step=1.0, prerun=0.0)
    res = mpc_cue(model, dyn, flight, opt)
    st = res.stats
    assert st["steps"] == 40 and len(st["step_seconds"]) == 40 and np.all(st["step_seconds"] > 0)
    assert st["median_seconds"] <= st["p99_seconds"] <= st["max_seconds"]
    assert sum(st["statuses"].values()) == 40
    np.testing.assert_allclose(np.diff(res.plan["t"][:41]), opt.period)
    np.testing.assert_allclose(np.diff(res.plan["t"][40:]), opt.runout_step)
    assert st["runout_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert_honours_limits(model, dyn, res, opt)
    mine = rate_and_tilt(channel_rms(model, dyn, flight, res.traj))
    rest = rate_and_tilt(channel_rms(model, dyn, flight))
    assert mine[0] < 0.5 * rest[0] and mine[1] < 0.5 * rest[1]


def test_an_infeasible_problem_is_one_line_with_ipopts_status(sdt):
    """A roll joint held within 5 deg of gimbal lock (limits 85..89 deg) against a 10 deg lock margin."""
    model, dyn = sdt
    joints = list(model.joints)
    joints[2] = dataclasses.replace(joints[2], q_limits=(math.radians(85), math.radians(89)))
    bad = dataclasses.replace(model, joints=tuple(joints))
    with pytest.raises(CueingError) as err:
        optimal_cue(bad, dyn, bank_entry(1.0), CueOptions(step=0.25, runout=0.0, prerun=0.0))
    msg = str(err.value)
    assert "\n" not in msg and "IPOPT returned Infeasible_Problem_Detected" in msg and "bank entry" in msg
    # stopped at the iteration cap: kept when feasible (the start at rest is), with its status; through
    # cueing.cue, the dispatch sdt-gen cue uses
    res = cue(model, dyn, bank_entry(1.0), "optimal", params=CueOptions(step=0.25, runout=0.0, max_iter=2,
                                                                        prerun=0.0))
    assert isinstance(res, OptimalCueResult) and res.method == "optimal"
    assert res.stats["status"] == "Maximum_Iterations_Exceeded" and res.stats["constraint_violation"] < 1e-6


@pytest.mark.parametrize("kwargs, field", [({"step": 0.0}, "step"), ({"margin": 0.6}, "margin"),
                                           ({"period": math.nan}, "period"), ({"max_iter": 0}, "max_iter"),
                                           ({"lock_margin": 2.0}, "lock_margin"), ({"start": "guess"}, "start"),
                                           ({"prerun": -1.0}, "prerun"), ({"prerun": 601.0}, "prerun"),
                                           ({"prerun": math.inf}, "prerun"), ({"prerun": True}, "prerun"),
                                           ({"prerun_step": 0.0}, "prerun_step")])
def test_bad_options_are_one_line(kwargs, field):
    with pytest.raises(ValueError, match=f"cueing option {field}"):
        CueOptions(**kwargs)
    with pytest.raises(ValueError, match="cueing weight tilt"):
        CueWeights(tilt=-1.0)
    with pytest.raises(ValueError, match="cueing weight prerun"):
        CueWeights(prerun=math.nan)


def test_a_bad_flight_is_one_line(sdt):
    model, dyn = sdt
    f = dataclasses.replace(bank_entry(1.0), t=bank_entry(1.0).t[::-1].copy())
    with pytest.raises(CueingError, match="must increase strictly"):
        optimal_cue(model, dyn, f)


def pitched_climb(duration: float, pitch_deg: float = 8.0, dt: float = 0.05):
    """A flight that starts pitched nose-up by ``pitch_deg`` (the G vector tilted back in H: f_x = sin, a
    steady climb's) and rolls at 5 deg/s for its first second, the SDT's boarding pose being upright."""
    t = np.arange(0.0, duration + 1e-9, dt)
    p = math.radians(pitch_deg)
    rate = np.where(t < 1.0, math.radians(5.0), 0.0)
    f = np.column_stack([np.full_like(t, math.sin(p)), 0 * t, np.full_like(t, -math.cos(p))])
    w = np.column_stack([rate, 0 * t, 0 * t])
    return Flight(t=t, f_H=f, omega_H=w, name="pitched climb", source="pitched climb")


@pytest.fixture(scope="module")
def prerun_solve(sdt):
    flight = pitched_climb(3.0)
    opt = CueOptions(step=0.25, runout=6.0, runout_step=1.0, prerun=20.0, prerun_step=2.0)
    return flight, opt, optimal_cue(*sdt, flight, opt)


def test_the_prerun_starts_at_the_boarding_pose_at_rest_and_goes_unnoticed(sdt, prerun_solve):
    """The trajectory starts at t = -prerun at the boarding pose (every joint at 0) at rest, t = 0 is a
    sample; over the pre-run the perceived angular velocity (perceive() on the 1 ms trajectory's own
    cues, pilot_cues, from the adapted rest state) stays within the rotation threshold per head axis
    while the gondola tilts to the flight's 8 deg nose-up start (the perceived vertical at t = 0 within
    the tilt threshold of the flight's); every limit, rating and the closed loop hold over all of it."""
    model, dyn = sdt
    flight, opt, res = prerun_solve
    traj = res.traj
    assert traj.t[0] == -opt.prerun and np.count_nonzero(traj.t == 0.0) == 1
    assert [s[1] for s in traj.segments] == ["pre-run", "flight", "run-out"]
    assert np.abs(traj.q[0]).max() < 1e-9 and np.abs(traj.qd[0]).max() < 1e-9 and np.abs(traj.qdd[0]).max() < 1e-9
    # a node every prerun_step, both ends; sub-steps of at most PRERUN_SUBSTEP within each interval
    assert res.stats["prerun_nodes"] == round(opt.prerun / opt.prerun_step) + 1
    assert res.stats["prerun_substeps"] == math.ceil(opt.prerun_step / PRERUN_SUBSTEP)
    cues = pilot_cues(model, dyn, traj)
    per = perceive(traj.t - traj.t[0], cues.angular_velocity, cues.specific_force)
    p = PerceptionParameters()
    pre = traj.t <= 0
    assert np.all(np.abs(per.perceived_velocity[pre]) <= np.asarray(p.rotation_threshold))
    k0 = int(np.nonzero(traj.t == 0.0)[0][0])
    want = -flight.f_H[0] / np.linalg.norm(flight.f_H[0])
    assert math.acos(min(1.0, float(per.perceived_down[k0] @ want))) < p.tilt_threshold
    # it moved: from upright (the boarding pose's perceived vertical is 8 deg from the flight's)
    assert math.acos(float(per.perceived_down[0] @ want)) > math.radians(7.9)
    assert_honours_limits(model, dyn, res, opt)


def test_the_flights_initial_perception_is_the_prerun_s_end(sdt, prerun_solve):
    """The plan's perception states at the flight's t = 0 are perceive() run over the pre-run on the 1 ms
    trajectory's own cues (not a state adapted to t = 0's motion), and the score over the flight only is
    that perception at the flight's samples."""
    model, dyn = sdt
    flight, opt, res = prerun_solve
    traj, X, tn = res.traj, res.plan["x"], res.plan["t"]
    cues = pilot_cues(model, dyn, traj)
    per = perceive(traj.t - traj.t[0], cues.angular_velocity, cues.specific_force)
    k0 = int(np.nonzero(traj.t == 0.0)[0][0])
    n0 = int(np.argmin(np.abs(tn)))
    assert tn[n0] == pytest.approx(0.0, abs=1e-12)
    p = PerceptionParameters()
    ka = np.array([p.adaptation / (tau - p.adaptation) for tau in p.time_constant])
    kb = np.array([tau / (tau - p.adaptation) for tau in p.time_constant])
    wp = cues.angular_velocity[k0] + ka * X[n0, 12:15] - kb * X[n0, 15:18]
    np.testing.assert_allclose(wp, per.perceived_velocity[k0], atol=2e-4)
    np.testing.assert_allclose(X[n0, 18:21] / np.linalg.norm(X[n0, 18:21]), per.perceived_down[k0], atol=2e-4)
    # not the adapted state of t = 0's motion (perceive started at t = 0): the pre-run's own history
    at0 = perceive(traj.t[k0:] - traj.t[k0], cues.angular_velocity[k0:], cues.specific_force[k0:])
    assert np.abs(at0.perceived_down[0] - per.perceived_down[k0]).max() > 1e-3
    # the score is of the flight's time only, the SDT's perception from the pre-run's start
    sc = score(flight_perception(flight), sdt_perception(model, dyn, traj))
    assert sc.t[0] == 0.0 and sc.t[-1] == pytest.approx(flight.t[-1])
    np.testing.assert_allclose(sc.sdt["perceived_roll_rate"],
                               np.degrees(np.interp(sc.t, traj.t, per.perceived_velocity[:, 0])), atol=1e-9)


@pytest.mark.slow
def test_mpc_starts_from_the_offline_prerun(sdt):
    """MPC with a pre-run: its trajectory's pre-run is the offline optimum's (the same nodes, solved the
    same way), its first step starts from that plan's state at t = 0, one solve time per period of the
    flight, every limit and the closed loop over all of it, the pre-run's perceived rate (perceive() on
    the 1 ms trajectory's cues) within the rotation threshold."""
    model, dyn = sdt
    flight = pitched_climb(2.0)
    opt = CueOptions(horizon=1.5, runout=6.0, runout_step=1.0, prerun=10.0, prerun_step=2.0, step=0.25)
    res = mpc_cue(model, dyn, flight, opt)
    off = optimal_cue(model, dyn, flight, opt)
    k0 = int(np.argmin(np.abs(off.plan["t"])))
    np.testing.assert_allclose(res.plan["t"][:k0 + 1], off.plan["t"][:k0 + 1], atol=1e-12)
    np.testing.assert_allclose(res.plan["x"][:k0 + 1], off.plan["x"][:k0 + 1], atol=1e-9)
    assert res.stats["steps"] == 40 and res.stats["prerun_nodes"] == k0 + 1 and res.stats["prerun_seconds"] > 0
    np.testing.assert_allclose(np.diff(res.plan["t"][k0:k0 + 41]), opt.period)
    assert res.traj.t[0] == -opt.prerun and any("MPC pre-run" in n for n in res.notes)
    traj = res.traj
    cues = pilot_cues(model, dyn, traj)
    per = perceive(traj.t - traj.t[0], cues.angular_velocity, cues.specific_force)
    assert np.all(np.abs(per.perceived_velocity[traj.t <= 0]) <= np.asarray(PerceptionParameters().rotation_threshold))
    assert_honours_limits(model, dyn, res, opt)
