"""Motion cueing (sdt_sym/control/cueing.py): the classical washout, its score and its closed loop."""
from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import cumulative_trapezoid
from scipy.spatial.transform import Rotation

from helpers import closed_loop as reference_loop
from sdt_sym import load_model
from sdt_sym.control.cabin import forward_attitude, gimbal_chain
from sdt_sym.control.cues import pilot_cues
from sdt_sym.control.cueing import (CueingError, WashoutError, WashoutParameters, _lsim, check_trajectory,
                                    closed_loop, cue, flight_perception, load_washout, score, sdt_perception,
                                    tilt_for, washout)
from sdt_sym.control.generated import dynamics_for
from sdt_sym.model.flight import Flight

pytestmark = pytest.mark.cc


@pytest.fixture(scope="module")
def sdt():
    model = load_model("sdt")
    return model, dynamics_for(model)


def smooth(t, t0, dur):
    s = np.clip((t - t0) / dur, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def synthetic(duration, f_of_t, w_of_t=None, name="synthetic"):
    t = np.arange(int(round(duration / 0.05)) + 1) * 0.05
    f = f_of_t(t)
    w = np.zeros((len(t), 3)) if w_of_t is None else w_of_t(t)
    return Flight(t=t, f_H=f, omega_H=w, name=name, source=name)


def test_tilt_for_turns_the_arm_vertical_onto_the_wanted_one():
    """R^T u = d for R = Rz Ry Rx of the result (scipy's rotation, independent of the closed form)."""
    rng = np.random.default_rng(7)
    K = 200
    u = rng.normal(size=(K, 3)) * [0.3, 0.5, 0.2] + [0.0, 0.0, 1.0]
    u /= np.linalg.norm(u, axis=1)[:, None]
    d = rng.normal(size=(K, 3)) * [0.3, 0.3, 0.2] + [0.0, 0.0, 1.0]
    d /= np.linalg.norm(d, axis=1)[:, None]
    heading = rng.uniform(-math.pi, math.pi, K)
    rp = tilt_for(u, heading, d)
    R = Rotation.from_euler("ZYX", np.column_stack([heading, rp[:, 1], rp[:, 0]])).as_matrix()
    assert np.max(np.abs(np.einsum("kji,kj->ki", R, u) - d)) < 1e-12


def test_first_order_hold_filter_matches_scipy_lsim():
    """The washout's filters (cont2discrete FOH + lfilter) against scipy.signal.lsim on a piecewise-linear input."""
    t = np.arange(0, 20, 0.01)
    u = np.column_stack([np.sin(0.7 * t) + (t > 3), np.cos(2.1 * t) * t / 10])
    for num, den in (([1.0, 0.0, 0.0], [1.0, 0.6, 0.09]), ([4.0], [1.0, 4.0, 4.0]), ([1.0], [2.0, 1.0])):
        ours = _lsim(num, den, u, t)
        ref = np.column_stack([signal.lsim((num, den), u[:, j], t)[1] for j in range(2)])
        assert np.max(np.abs(ours - ref)) < 1e-9


def test_washout_trajectory_is_consistent_and_within_ratings(sdt):
    """A roll into 20 deg of bank and out, with the coordinated 1.064 G: the joint trajectory's rates and
    accelerations are its derivatives, the gimbals' forward kinematics (numpy, from the DH frames) is the
    attitude column, the SDT starts and ends at rest, every limit and rating holds, and the nonlinear closed
    loop settles without saturating (against the test helpers' own closed loop)."""
    model, dyn = sdt
    bank = lambda t: math.radians(20) * (smooth(t, 1, 3) - smooth(t, 8, 3))      # noqa: E731
    f = lambda t: np.column_stack([0 * t, 0 * t, -1 / np.cos(bank(t))])          # noqa: E731
    h = 1e-4
    w = lambda t: np.column_stack([(bank(t + h) - bank(t - h)) / (2 * h), 0 * t, 0 * t])   # noqa: E731
    fl = synthetic(12.0, f, w)
    res = washout(model, dyn, fl)
    tr = res.traj
    assert res.method == "washout" and tr.t[0] == 0.0 and tr.period == 0.001
    dt = tr.period
    # the rates and accelerations integrate to the angles and rates (trapezoidal rule, error O(dt^2))
    assert np.max(np.abs(tr.q[0] + cumulative_trapezoid(tr.qd, dx=dt, axis=0, initial=0) - tr.q)) < 1e-7
    assert np.max(np.abs(tr.qd[0] + cumulative_trapezoid(tr.qdd, dx=dt, axis=0, initial=0) - tr.qd)) < 1e-7
    assert np.max(np.abs(tr.qdd)) > 1e-2                      # the check is not of a motion at rest
    chain = gimbal_chain(model)
    R = forward_attitude(model, chain, tr.q[::50])
    want = Rotation.from_euler("ZYX", tr.attitude[::50, ::-1]).as_matrix()
    assert np.max(np.abs(R - want)) < 1e-9
    assert np.all(np.abs(tr.qd[0]) < 1e-9) and np.all(np.abs(tr.qd[-1]) < 2e-3)
    assert check_trajectory(model, dyn, tr) == []
    loop = closed_loop(model, dyn, tr)
    assert loop.status == "settled" and not loop.saturated
    run, chk = reference_loop(tr, model)
    assert np.allclose(loop.max_error, np.max(np.abs(run.error), axis=0), rtol=1e-9, atol=1e-15)
    assert np.allclose([m for m in loop.torque_margin], chk.torque_margin)


def test_sustained_forward_g_is_given_by_tilt_within_the_rate_limit(sdt):
    """A sustained 0.3 g forward acceleration (the somatogravic stimulus): the SDT pitches the pilot back
    until the specific force at his head (generated point kinematics) points where the flight's does
    (pitch atan(0.3) = 16.7 deg), never faster than tilt_rate_max."""
    model, dyn = sdt
    gx = lambda t: 0.3 * smooth(t, 1, 2)                                           # noqa: E731
    fl = synthetic(30.0, lambda t: np.column_stack([gx(t), 0 * t, -np.ones_like(t)]))
    p = WashoutParameters()
    tr = washout(model, dyn, fl, p).traj
    cues = pilot_cues(model, dyn, tr)
    k = np.searchsorted(tr.t, 29.0)
    f = cues.specific_force[k]
    assert abs(math.atan2(f[0], -f[2]) - math.atan(0.3)) < math.radians(0.05)
    pitch_rate = np.gradient(tr.attitude[:, 1], tr.period)
    assert np.max(np.abs(pitch_rate)) <= math.radians(p.tilt_rate_max) * (1 + 1e-3)
    assert np.max(np.abs(tr.qd[:, 0])) == 0.0                 # below the G dead band: the arm stays at rest


def test_sustained_g_comes_from_the_arm_with_the_vertical_kept_along_the_pilot(sdt):
    """A sustained 2 G along the pilot's z: the arm gives 1 + (2 - 1 - g_deadband) G and the gimbals roll the
    pilot so that the specific force at his head (generated point kinematics) stays along his z."""
    model, dyn = sdt
    g = lambda t: 1 + smooth(t, 1, 5)                                              # noqa: E731
    fl = synthetic(60.0, lambda t: np.column_stack([0 * t, 0 * t, -g(t)]))
    p = WashoutParameters()
    tr = washout(model, dyn, fl, p).traj
    k = np.searchsorted(tr.t, 59.0)
    assert abs(tr.g_level[k] - (2 - p.g_deadband)) < 1e-3
    cues = pilot_cues(model, dyn, tr)
    f = cues.specific_force[k]
    assert abs(np.linalg.norm(f) - (2 - p.g_deadband)) < 1e-3
    assert np.hypot(f[0], f[1]) / abs(f[2]) < 1e-3
    # the g_level column is the G at the head of the generated point kinematics at every sample (the gimbals
    # at the gimbal centre add none), g_command that of the arm rate alone: sqrt(1 + (w^2 R / g0)^2)
    assert np.max(np.abs(tr.g_level - cues.g_level)) < 1e-9
    R, g0 = gimbal_chain(model).radius, float(np.linalg.norm(model.gravity))
    assert np.max(np.abs(tr.g_command - np.sqrt(1 + (tr.qd[:, 0] ** 2 * R / g0) ** 2))) < 1e-12
    assert check_trajectory(model, dyn, tr) == []


def test_score_against_an_offset_copy(sdt):
    """The score of a perception against itself shifted by a known offset: RMS = peak = the offset, within =
    whether the offset is below the threshold (computed here from the channel's own arrays)."""
    from dataclasses import replace

    model, dyn = sdt
    fl = synthetic(10.0, lambda t: np.column_stack([0 * t, 0 * t, -np.ones_like(t)]),
                   lambda t: np.column_stack([0.05 * np.sin(t), 0 * t, 0.02 * np.cos(t)]))
    pf = flight_perception(fl)
    same = score(pf, pf)
    assert all(c.rms == 0 and c.peak == 0 and c.within == 1 for c in same.channels)
    shifted = replace(pf, perceived_velocity=pf.perceived_velocity + np.radians([1.0, 3.0, 0.0]))
    sc = {c.key: c for c in score(pf, shifted).channels}
    assert sc["perceived_roll_rate"].rms == pytest.approx(1.0) and sc["perceived_roll_rate"].within == 1.0
    assert sc["perceived_pitch_rate"].peak == pytest.approx(3.0) and sc["perceived_pitch_rate"].within == 0.0
    assert sc["perceived_yaw_rate"].rms == pytest.approx(0.0, abs=1e-12)
    # scored by time: a flight sampled every 0.05 s over its first second and every 0.5 s after, off by 3 deg/s
    # in roll at the 21 samples of that second, which stand for 0 to 1.25 s (half-way to the next sample): within
    # for 8.75 s of 10, not for 18 samples of 39
    t = np.concatenate([np.linspace(0, 1, 21), np.linspace(1.5, 10, 18)])
    uneven = Flight(t=t, f_H=np.tile([0.0, 0.0, -1.0], (len(t), 1)), omega_H=np.zeros((len(t), 3)))
    pu = flight_perception(uneven)
    off = replace(pu, perceived_velocity=pu.perceived_velocity + np.radians(3.0) * (pu.t <= 1.0)[:, None] * [1, 0, 0])
    roll = next(c for c in score(pu, off).channels if c.key == "perceived_roll_rate")
    assert roll.within == pytest.approx(1 - 1.25 / 10)


def test_washout_file_errors(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text("rate_highpas = [0.3, 0.3, 0.1]\ntilt_max = 95\n")
    with pytest.raises(WashoutError) as exc:
        load_washout(p)
    assert exc.value.problems == [f"{p}: unknown key 'rate_highpas' (did you mean 'rate_highpass'?)",
                                  f"{p}: tilt_max: 95 is outside 0 to 80 deg"]
    p.write_text("rate_highpass = [0.5, 0.5, 0.0]\ng_deadband = 0.1\n")
    got = load_washout(p)
    assert got.rate_highpass == (0.5, 0.5, 0.0) and got.g_deadband == 0.1 and got.tilt_max == 60.0
    # the example of docs/flight-format.md, and its table's defaults
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "flight-format.md").read_text()
    p.write_text(doc.split("```toml\n")[1].split("```")[0])
    assert load_washout(p) == WashoutParameters(rate_highpass=(0.5, 0.5, 0.1), g_deadband=0.0)
    table = {line.split("|")[1].strip(" `"): line.split("|")[2].strip() for line in doc.splitlines()
             if line.startswith("| `")}
    for f in fields(WashoutParameters):
        default = getattr(WashoutParameters(), f.name)
        if default is not None:
            shown = table[f.name]
            want = [float(x) for x in shown.strip("[]").split(",")]
            assert want == (list(default) if isinstance(default, tuple) else [default]), f.name


def test_unknown_method_and_too_long_a_flight(sdt):
    model, dyn = sdt
    fl = synthetic(2.0, lambda t: np.column_stack([0 * t, 0 * t, -np.ones_like(t)]))
    with pytest.raises(CueingError, match="unknown cueing method 'wash'"):
        cue(model, dyn, fl, "wash")
    long = Flight(t=np.array([0.0, 2500.0]), f_H=np.array([[0.0, 0.0, -1.0]] * 2), omega_H=np.zeros((2, 3)))
    with pytest.raises(CueingError, match=r"^washout: 2500 s of flight and 10 s of run-out at 0.001 s for 4 joints "
                                          r"is over the 8e\+06 joint samples"):
        washout(model, dyn, long)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["level_turn", "climbing_turn", "graveyard_spiral", "takeoff", "leans"])
def test_every_bundled_flight_is_cued_within_every_rating(sdt, name):
    """The washout of each bundled flight keeps every joint limit and motor rating, and the nonlinear closed
    loop (generated controller, saturation at the ratings, the cabin scenario's load error) never saturates
    and settles; the perception score covers the whole flight."""
    from sdt_sym.model.flight import load_flight

    model, dyn = sdt
    fl = load_flight(name)
    tr = washout(model, dyn, fl).traj
    assert check_trajectory(model, dyn, tr) == []
    loop = closed_loop(model, dyn, tr)
    assert not loop.saturated and loop.status == "settled", loop.problems
    assert all(m is not None and m > 0.05 for m in loop.torque_margin)
    sc = score(flight_perception(fl), sdt_perception(model, dyn, tr))
    assert len(sc.t) == len(fl.t)


def test_limits_are_kept_by_scaling_the_onset_down(sdt):
    """A brisk yaw of 60 deg/s reached in 0.6 s: the high-passed onset asks the yaw gimbal for more than its
    0.8 rad/s^2; the washout scales its onset gain down until every limit and rating holds, and says so."""
    model, dyn = sdt
    h = 1e-4
    yaw = lambda t: math.radians(60.0) * (smooth(t, 1.0, 0.6) - smooth(t, 3.0, 0.6))   # noqa: E731
    fl = synthetic(5.0, lambda t: np.column_stack([0 * t, 0 * t, -np.ones_like(t)]),
                   lambda t: np.column_stack([0 * t, 0 * t, yaw(t)]))
    res = washout(model, dyn, fl, WashoutParameters(rate_highpass=(0.3, 0.3, 0.5)))    # a short run-out
    assert "onset gain" in res.notes[1]
    gain = float(res.notes[1].split("onset gain ")[1].split()[0])
    assert 0 < gain < 1
    assert check_trajectory(model, dyn, res.traj) == []
    assert np.max(np.abs(res.traj.qdd[:, 1])) > 0.5 * model.joints[1].qdd_max       # the yaw gimbal works hard


def test_limits_still_passed_after_the_last_round_is_one_line(sdt, monkeypatch):
    """No round left to scale the onset down: one line naming the gain and the first limit passed."""
    import sdt_sym.control.cueing as cueing

    model, dyn = sdt
    monkeypatch.setattr(cueing, "LIMIT_ROUNDS", 0)
    g = lambda t: 1 + 1.5 * smooth(t, 0.5, 1.0)                                     # noqa: E731
    fl = synthetic(3.0, lambda t: np.column_stack([0 * t, 0 * t, -g(t)]))
    p = WashoutParameters(arm_accel_max=3.0, g_deadband=0.0, arm_smoothing=20.0, rate_highpass=(0.3, 0.3, 0.5))
    with pytest.raises(CueingError) as exc:
        washout(model, dyn, fl, p)
    msg = str(exc.value)
    assert msg.startswith("washout: the trajectory still passes a limit with the onset gain at 1 and the arm's "
                          "acceleration at 3 rad/s^2: joint 'planetary': ") and "\n" not in msg
