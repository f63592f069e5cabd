"""Motion cueing for the SDT: a flight in, a joint trajectory whose cues the pilot perceives like the flight's.

    from sdt_sym.model.flight import load_flight
    from sdt_sym.control.cueing import cue, washout, WashoutParameters, score, closed_loop, CueResult
    fl = load_flight("leans")
    res = cue(model, dynamics, fl, method="washout")     # CueResult
    res.traj                                  # CabinTrajectory: t from 0, q, qd, qdd, attitude, g_command, g_level
    per_f, per_s = flight_perception(fl), sdt_perception(model, dynamics, res.traj)
    sc = score(per_f, per_s)                  # Score: per channel RMS, peak error, share of time within threshold
    loop = closed_loop(model, dynamics, res.traj)        # LoopCheck: tracking error, torque margins, status

**The result type.**  A cueing method is a function ``method(model, dynamics, flight, params=None) ->
CueResult`` (``METHODS`` names them: ``"washout"`` here; ``"optimal"`` and ``"mpc"`` are looked up as
``optimal_cue`` and ``mpc_cue`` of :mod:`sdt_sym.control.optimal_cueing` when that module exists).
:class:`CueResult` holds ``method`` (its name), ``traj`` (a
:class:`sdt_sym.control.cabin.CabinTrajectory` sampled from t = 0, the flight's first sample, at
``period`` s; its ``attitude`` is the commanded roll, pitch, heading of the head frame H relative to the
arm's level frame L, rad; ``g_command`` the arm's sustained G, ``g_level`` with its tangential part) and
``notes`` (one-line facts the CLI prints and the report quotes: filter settings, solver status).
:func:`cabin_trajectory` builds that trajectory from samples of the attitude and the arm rate.  A
method that cannot give a trajectory (an infeasible or diverging solve) raises :class:`CueingError` with
one line giving the solver's reason.

**Classical washout** (:func:`washout`), the structure of Reid and Nahon (1985, "Flight simulation motion-base
drive algorithms: part 1", UTIAS Report 296) adapted to a centrifuge with a three-gimbal gondola (the
"spherical" washout a machine such as Desdemona needs, because it has no linear travel: its sustained G
comes from the arm, its tilt from the gimbals).  The flight (linear interpolation of its samples) is
filtered at ``step`` s:

* **rotation**: the flight's roll, pitch and yaw rates through second-order high-passes
  ``s^2 / (s^2 + 2 zeta w s + w^2)`` (``rate_highpass`` w per axis, ``rate_damping`` zeta; w = 0
  passes the rate's change from its first sample unfiltered), integrated as Z-Y-X Euler rates of H
  relative to L to the onset angles;
* **sustained G to the arm**: the flight's G level ``|f|`` through a first-order low-pass
  (``g_lowpass`` s), ``G_arm = 1 + g_scale max(0, G - 1 - g_deadband)`` within [1, ``g_max``]
  (default: the G of 95 % of the arm's speed limit), the arm rate ``w = sqrt(g0 sqrt(G_arm^2 - 1) / R)``,
  its acceleration limited to ``arm_accel_max`` and smoothed by a critically damped second-order
  low-pass (``arm_smoothing`` rad/s);
  the SDT starts at rest (the low-pass starts from 1 G, the high-passes at rest on the flight's first
  sample, as if it had held for ever: a flight that starts in a rotation gives no onset for it);
* **tilt coordination through the gimbals**: the direction of the flight's low-passed gravito-inertial
  vector ``-f`` (second-order, ``force_lowpass`` rad/s, ``rate_damping``) as a roll and pitch in H, each
  rate-limited to ``tilt_rate_max`` (below the canals' threshold, so that the tilting goes unnoticed) and
  clipped to ``tilt_max``, then smoothed (``tilt_smoothing``); the gimbals then turn the pilot, at the
  heading of the rotation channel, so that the arm's own gravito-inertial vector ``(-alpha R, w^2 R, g0)``
  in L points along that direction in H (closed form, :func:`tilt_for`);
* **run-out**: after the flight's last sample the input goes in a smooth step (``runout_blend`` s) to
  a pilot at rest (1 G, no rotation), until the machine is at rest (:data:`REST_RATE`), so that the
  trajectory ends where the closed loop can hold it; the score covers the flight's own time;
* the attitude is the tilt plus the onset angles, the heading that of the rotation channel; both are
  made C2 (cubic splines through the filtered samples) and the gimbal angles are their closed form
  (:func:`sdt_sym.control.cabin.solve_gimbals`, branch 1), the arm angle the spline's integral.

Limits: G and the arm's speed and acceleration are bounded by the filter; the gimbals' rates and
accelerations, the motors' speed and torque are checked on the result (:func:`check_trajectory`, the
same check as ``sdt-gen trajectory``): while one is passed the onset gain and the arm's acceleration are
scaled down and the washout run again (:func:`washout`), as a machine's limiter gives up motion rather
than a limit; the nonlinear closed loop (:func:`closed_loop`) then checks the ratings with the
controller in the loop.

**Score** (:func:`score`): per channel, the perception model (:mod:`sdt_sym.control.perception`) on the
flight's own cues and on the SDT's (the specific force and rates at the head from the generated point
kinematics, :func:`sdt_sym.control.cues.pilot_cues`), the SDT's interpolated onto the flight's times:
RMS and peak of the difference, and the share of the time the difference is within the channel's
detection threshold (:data:`CHANNELS`).
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field, fields

import numpy as np

from sdt_sym.model.reader import InputError, Reader

__all__ = ["CHANNELS", "METHODS", "ChannelScore", "CueResult", "CueingError", "LoopCheck", "Score",
           "WashoutError", "WashoutParameters", "arm_acceleration_limit", "cabin_trajectory", "check_trajectory",
           "closed_loop", "cue", "flight_perception", "load_washout", "score", "sdt_perception", "tilt_for",
           "trajectory_csv", "washout"]

#: Standard gravity, m/s^2 (the flight's unit g).
G0 = 9.80665


class CueingError(ValueError):
    """A cueing method gave no trajectory: one line, the method's or solver's reason."""


class WashoutError(InputError):
    """A washout parameter file was rejected (one line per problem, naming the file and the key)."""


@dataclass(frozen=True)
class WashoutParameters:
    """The classical washout's parameters (module docstring), every one tunable (``--washout FILE.toml``,
    keys of the same names).  Defaults:

    ``rate_highpass`` (0.3, 0.3, 0.1) rad/s and ``rate_damping`` 1.0: break frequencies of the rate
    high-passes (roll, pitch, yaw) in the range Reid and Nahon (1985) tune for roll and pitch; yaw lower,
    as the gimbals turn without end.  ``force_lowpass`` 1.0 rad/s: the tilt coordination's low-pass.
    ``tilt_rate_max`` 1.8 deg/s: 90 % of the perception model's rotation threshold (2 deg/s, Benson, Hutt
    and Brown 1989; docs/perception.md).  ``tilt_max`` 60 deg: the tilt coordination's angle, 30 deg from
    the gimbal lock at 90 deg of roll.  ``g_lowpass`` 2 s, ``g_scale`` 1, ``g_deadband`` 0.25 g (the arm
    gives ``1 + g_scale max(0, G - 1 - g_deadband)``: on a centrifuge a little G costs a large yaw rate,
    0.93 rad/s for 1.035 G at R = 3 m, which the canals sense far above their threshold), ``g_max`` None
    (95 % of the arm's speed limit).  ``arm_accel_max`` None: half the arm motor's rated torque over the
    arm's largest effective inertia (gimbals at 0 and +-90 deg), the rest left to the load error and the
    tracking (0.076 rad/s^2 on the SDT).  ``arm_smoothing`` and ``tilt_smoothing`` 2 rad/s: critically
    damped second-order low-passes after the rate limits, so that the accelerations stay bounded.
    ``runout_blend`` 5 s: the run-out's smooth step from the flight's last sample to rest.  ``step``
    0.01 s: the filters' sample step; ``period`` 0.001 s: the trajectory's, the controller's period.
    """

    rate_highpass: tuple[float, float, float] = (0.3, 0.3, 0.1)
    rate_damping: float = 1.0
    force_lowpass: float = 1.0
    tilt_rate_max: float = 1.8
    tilt_max: float = 60.0
    g_lowpass: float = 2.0
    g_scale: float = 1.0
    g_deadband: float = 0.25
    g_max: float | None = None
    arm_accel_max: float | None = None
    arm_smoothing: float = 2.0
    tilt_smoothing: float = 2.0
    runout_blend: float = 5.0
    step: float = 0.01
    period: float = 0.001

    #: key: (lowest, highest, unit); the ranges a file's value must lie in.
    RANGES = {"rate_highpass": (0.0, 10.0, "rad/s"), "rate_damping": (0.3, 3.0, ""),
              "force_lowpass": (0.05, 20.0, "rad/s"), "tilt_rate_max": (0.1, 30.0, "deg/s"),
              "tilt_max": (0.0, 80.0, "deg"), "g_lowpass": (0.05, 60.0, "s"), "g_scale": (0.0, 5.0, ""),
              "g_deadband": (0.0, 5.0, "g"), "g_max": (1.0, 15.0, "g"), "arm_accel_max": (0.01, 10.0, "rad/s^2"),
              "arm_smoothing": (0.2, 50.0, "rad/s"), "tilt_smoothing": (0.2, 50.0, "rad/s"),
              "runout_blend": (0.5, 60.0, "s"), "step": (0.001, 0.05, "s"), "period": (0.0005, 0.01, "s")}

    def __post_init__(self):
        problems = []
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi, unit = self.RANGES[f.name]
            vals = v if f.name == "rate_highpass" else (v,)
            if f.name in ("g_max", "arm_accel_max") and v is None:
                continue
            if f.name == "rate_highpass" and (not isinstance(v, tuple) or len(v) != 3):
                problems.append("washout: rate_highpass must be 3 numbers (roll, pitch, yaw)")
                continue
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or not lo <= x <= hi:
                    problems.append(f"washout: {f.name} is {x!r}; it must be a number from {lo:g} to {hi:g}"
                                    f"{' ' + unit if unit else ''}")
        if not problems and self.period > self.step:
            problems.append("washout: period must not be longer than step")
        if problems:
            raise WashoutError(problems)


def load_washout(path) -> WashoutParameters:
    """Washout parameters from a TOML file (keys of :class:`WashoutParameters`, any left out at their
    defaults); :class:`WashoutError` with one line per problem naming the file and the key."""
    from sdt_sym.model.io import parse_toml, read_limited
    from sdt_sym.model.reader import ModelError

    display = str(path)
    try:
        data = parse_toml(read_limited(path, display, "washout file"), display)
    except ModelError as exc:
        raise WashoutError(exc.problems) from None
    rd = Reader(display, WashoutError)
    names = {f.name for f in fields(WashoutParameters)}
    rd.keys(data, names, set(), "")
    kw = {}
    for name in sorted(names & set(data)):
        lo, hi, unit = WashoutParameters.RANGES[name]
        if name == "rate_highpass":
            v = rd.vector(data, name, name, name, 3, limit=hi, unit=unit)
        else:
            v = rd.number(data, name, name, name, limit=1e12)
        if v is None:
            continue
        for x in (v if name == "rate_highpass" else (v,)):
            if not lo <= x <= hi:
                rd.err(name, f"{x:g} is outside {lo:g} to {hi:g}{' ' + unit if unit else ''}")
                break
        else:
            kw[name] = v
    rd.raise_if_any()
    return WashoutParameters(**kw)


@dataclass(frozen=True)
class CueResult:
    """What a cueing method gives (module docstring): ``method``, ``traj`` (CabinTrajectory from t = 0),
    ``notes`` (one-line facts)."""

    method: str
    traj: object
    notes: tuple[str, ...] = ()


# ----------------------------------------------------------------------------- filters
def _lsim(num, den, u, t):
    """The transfer function num/den on each column of ``u`` (K, m), sampled at the uniform ``t``, from a zero
    state: exact for ``u`` linear between samples (first-order hold, scipy.signal.cont2discrete), run by
    scipy.signal.lfilter."""
    from scipy import signal

    h = float(t[1] - t[0])
    numd, dend, _ = signal.cont2discrete((num, den), h, method="foh")
    return signal.lfilter(np.ravel(numd), np.ravel(dend), u, axis=0)


def _highpass2(u, t, w, zeta):
    """Second-order high-pass, its state at rest on u[0] (the first sample held before: no output)."""
    if w == 0:
        return u - u[0]
    return _lsim([1.0, 0.0, 0.0], [1.0, 2 * zeta * w, w * w], u - u[0], t)


def _lowpass2(u, t, w, zeta, start=None):
    """Second-order low-pass, its state starting at rest on ``start`` (default u[0])."""
    u0 = u[0] if start is None else np.asarray(start, dtype=float)
    return _lsim([w * w], [1.0, 2 * zeta * w, w * w], u - u0, t) + u0


def _rate_limit(x, h, rate):
    out = np.empty_like(x)
    out[0] = x[0]
    step = rate * h
    for k in range(1, len(x)):
        out[k] = out[k - 1] + np.clip(x[k] - out[k - 1], -step, step)
    return out


def tilt_for(u_level: np.ndarray, heading: np.ndarray, down_head: np.ndarray) -> np.ndarray:
    """(K, 2) roll and pitch [rad] of H relative to L such that ``R^T u = d``, R = Rz(heading) Ry(pitch)
    Rx(roll): the arm's gravito-inertial direction ``u_level`` (K, 3, unit, in L) seen in H along
    ``down_head`` (K, 3, unit).  With v = Rz(heading)^T u: pitch solves cos(pitch) v_x - sin(pitch) v_z = d_x
    (the root nearer 0), roll turns (d_y, d_z) onto (v_y, sin(pitch) v_x + cos(pitch) v_z)."""
    u, d = np.asarray(u_level, dtype=float), np.asarray(down_head, dtype=float)
    c, s = np.cos(heading), np.sin(heading)
    vx, vy, vz = c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1], u[:, 2]
    rho = np.hypot(vx, vz)
    beta = np.arctan2(vz, vx)
    a = np.arccos(np.clip(d[:, 0] / np.maximum(rho, 1e-300), -1.0, 1.0))
    cands = np.stack([a - beta, -a - beta])
    cands = (cands + np.pi) % (2 * np.pi) - np.pi
    pitch = cands[np.argmin(np.abs(cands), axis=0), np.arange(len(vx))]
    w = np.sin(pitch) * vx + np.cos(pitch) * vz
    roll = np.arctan2(w, vy) - np.arctan2(d[:, 2], d[:, 1])
    roll = (roll + np.pi) % (2 * np.pi) - np.pi
    return np.column_stack([roll, pitch])


def _euler_integrate(t, rates):
    """Z-Y-X Euler angles (roll, pitch, heading) from body rates (p, q, r), from zero (explicit midpoint)."""
    att = np.zeros((len(t), 3))
    def deriv(a, w):
        phi, th = a[0], a[1]
        sp, cp, ct, tt = math.sin(phi), math.cos(phi), math.cos(th), math.tan(th)
        p, q, r = w
        return np.array([p + tt * (q * sp + r * cp), q * cp - r * sp, (q * sp + r * cp) / ct])
    for k in range(1, len(t)):
        h = t[k] - t[k - 1]
        wm = 0.5 * (rates[k] + rates[k - 1])
        mid = att[k - 1] + 0.5 * h * deriv(att[k - 1], rates[k - 1])
        att[k] = att[k - 1] + h * deriv(mid, wm)
    return att


def arm_acceleration_limit(model, dynamics, share: float = 0.5) -> float:
    """``share`` of the arm motor's rated torque over the arm's largest effective inertia (gimbal angles
    of 0 and +-90 deg), as an arm acceleration [rad/s^2]: motor torque = J_eff r alpha."""
    import itertools

    act = model.joints[0].actuator
    if act is None or not act.rated_torque:
        return 0.3
    grid = np.array([(0.0, a, b, c) for a, b, c in itertools.product((0.0, math.pi / 2, -math.pi / 2), repeat=3)])
    jeff = float(np.max(np.asarray(dynamics.effective_inertia(grid))[:, 0]))
    return share * act.rated_torque / (jeff * act.gear_ratio)


def _filtered(flight, p: WashoutParameters, chain, alpha_max: float, tail: float, gain: float = 1.0):
    """The washout's filters on the step grid over the flight and ``tail`` s of run-out: (tc, attitude (K, 3),
    arm rate (K,), the flight's G level (K,), the G limit)."""
    from scipy.interpolate import CubicSpline

    from sdt_sym.control.perception import tilt_angles

    R, g0 = chain.radius, chain.g0
    T = float(flight.t[-1] - flight.t[0])
    n = int(math.ceil((T + tail) / p.step - 1e-9)) + 1
    tc = np.arange(n) * p.step
    ft = flight.t - flight.t[0]
    after = tc > T
    f = np.column_stack([np.interp(tc, ft, flight.f_H[:, i]) for i in range(3)])
    w_fl = np.column_stack([np.interp(tc, ft, flight.omega_H[:, i]) for i in range(3)])
    # the run-out: from the flight's last sample to a pilot at rest (1 G, no rotation) in a smooth step
    sb = np.clip((tc[after] - T) / p.runout_blend, 0.0, 1.0)
    blend = (10 * sb**3 - 15 * sb**4 + 6 * sb**5)[:, None]
    f[after] = (1 - blend) * flight.f_H[-1] + blend * np.array([0.0, 0.0, -1.0])
    w_fl[after] = (1 - blend) * flight.omega_H[-1]

    # rotation channel
    hp = np.column_stack([_highpass2(w_fl[:, [i]], tc, p.rate_highpass[i], p.rate_damping)[:, 0] for i in range(3)])
    onset = _euler_integrate(tc, gain * hp)

    # sustained G: the arm
    om_max = 0.95 * chain.omega_max
    g_arm_max = math.sqrt(1.0 + (om_max**2 * R / g0) ** 2)
    g_max = min(p.g_max, g_arm_max) if p.g_max is not None else g_arm_max
    glev = np.linalg.norm(f, axis=1)
    g_lp = _lsim([1.0], [p.g_lowpass, 1.0], (glev - 1.0)[:, None], tc)[:, 0] + 1.0
    g_t = np.clip(1.0 + p.g_scale * np.maximum(g_lp - 1.0 - p.g_deadband, 0.0), 1.0, g_max)
    w_t = np.sqrt(g0 * np.sqrt(np.maximum(g_t**2 - 1.0, 0.0)) / R)
    w_rl = _rate_limit(w_t, p.step, alpha_max)
    w = np.maximum(_lowpass2(w_rl[:, None], tc, p.arm_smoothing, 1.0, start=[0.0])[:, 0], 0.0)
    alpha = CubicSpline(tc, w)(tc, 1)
    u_level = np.column_stack([-alpha * R, w**2 * R, np.full_like(w, g0)])
    u_level /= np.linalg.norm(u_level, axis=1)[:, None]

    # tilt coordination
    f_lp = _lowpass2(f, tc, p.force_lowpass, p.rate_damping)
    want = tilt_angles(-f_lp / np.linalg.norm(f_lp, axis=1)[:, None])
    lim = math.radians(p.tilt_max)
    want = np.column_stack([_rate_limit(np.clip(want[:, i], -lim, lim), p.step, math.radians(p.tilt_rate_max))
                            for i in range(2)])
    want = _lowpass2(want, tc, p.tilt_smoothing, 1.0)
    roll_d, pitch_d = want[:, 0], want[:, 1]
    d_head = np.column_stack([-np.sin(pitch_d), np.sin(roll_d) * np.cos(pitch_d), np.cos(roll_d) * np.cos(pitch_d)])
    heading = onset[:, 2]
    tilt = tilt_for(u_level, heading, d_head)
    att = np.column_stack([tilt[:, 0] + onset[:, 0], tilt[:, 1] + onset[:, 1], heading])
    return tc, att, w, glev, g_max


#: Rates below which the machine is at rest at the end of the run-out [rad/s], and the longest run-out [s].
REST_RATE = 1e-3
MAX_TAIL = 600.0


#: How the washout keeps the machine's limits: while the trajectory passes a limit or rating, the onset
#: channel's gain and the arm's acceleration limit are multiplied by 0.95 / (the worst load, peak / rating),
#: at most LIMIT_FACTOR, and the washout run again, at most LIMIT_ROUNDS times.
LIMIT_FACTOR = 0.7
LIMIT_ROUNDS = 6


def washout(model, dynamics, flight, params: WashoutParameters | None = None) -> CueResult:
    """The classical washout (module docstring) of ``flight`` on ``model`` (the SDT's structure,
    :func:`sdt_sym.control.cabin.gimbal_chain`).  Limits as a machine handles them: while the trajectory
    passes a joint limit or motor rating (:func:`check_trajectory`), the onset channel's gain and the arm's
    acceleration limit are scaled down (:data:`LIMIT_FACTOR`) and the washout is run again (at most
    :data:`LIMIT_ROUNDS` times; the gain is in the notes).  :class:`CueingError` (one line) when the result
    would reach gimbal lock, does not come to rest within :data:`MAX_TAIL` s after the flight, or still passes
    a limit."""
    from sdt_sym.control.cabin import gimbal_chain

    p = params or WashoutParameters()
    chain = gimbal_chain(model)
    alpha_max = p.arm_accel_max if p.arm_accel_max is not None else arm_acceleration_limit(model, dynamics)
    from sdt_sym.control.feasibility import margins

    gain = 1.0
    for round_ in range(LIMIT_ROUNDS + 1):
        traj, g_max, glev = _washout_once(model, chain, flight, p, alpha_max, gain)
        violations = check_trajectory(model, dynamics, traj)
        if not violations:
            break
        if round_ == LIMIT_ROUNDS:
            raise CueingError(f"washout: the trajectory still passes a limit with the onset gain at {gain:.3g} and "
                              f"the arm's acceleration at {alpha_max:.3g} rad/s^2: {violations[0]}")
        # accelerations and torques scale about linearly with the onset: aim at 95 % of the worst rating
        load = max(m.load for m in margins(traj, model, dynamics))
        factor = min(LIMIT_FACTOR, 0.95 / load) if load > 1 else LIMIT_FACTOR
        gain *= factor
        alpha_max *= factor
    T = float(flight.t[-1] - flight.t[0])
    notes = (f"classical washout: rate high-pass {', '.join(f'{x:g}' for x in p.rate_highpass)} rad/s (roll, pitch, "
             f"yaw), damping {p.rate_damping:g}; tilt coordination low-pass {p.force_lowpass:g} rad/s, at most "
             f"{p.tilt_rate_max:g} deg/s and {p.tilt_max:g} deg; G low-pass {p.g_lowpass:g} s, scale {p.g_scale:g}, "
             f"dead band {p.g_deadband:g} g, at most {g_max:.4g} G; arm acceleration at most {alpha_max:.3g} rad/s^2",
             f"peak G at the head {traj.g_level.max():.4g} (flight {glev.max():.4g}); run-out to rest "
             f"{traj.t[-1] - T:.3g} s after the flight"
             + ("" if gain == 1.0 else f"; onset gain {gain:.3g} to keep the limits and ratings"))
    return CueResult("washout", traj, notes)


def _washout_once(model, chain, flight, p: WashoutParameters, alpha_max: float, gain: float):
    """One washout run: (CabinTrajectory, the G limit, the flight's G level on the filter grid)."""
    from scipy.interpolate import CubicSpline

    from sdt_sym.model.motion import MAX_JOINT_SAMPLES

    T = float(flight.t[-1] - flight.t[0])
    tail = 10.0
    while True:
        if ((T + tail) / p.period + 1) * model.n > MAX_JOINT_SAMPLES:
            raise CueingError(f"washout: {T:.6g} s of flight and {tail:.3g} s of run-out at {p.period:g} s for "
                              f"{model.n} joints is over the {MAX_JOINT_SAMPLES:.3g} joint samples a run may hold: "
                              "cue a shorter part of the flight or raise period")
        tc, att, w, glev, g_max = _filtered(flight, p, chain, alpha_max, tail, gain)
        sp, w_spline = CubicSpline(tc, att, axis=0), CubicSpline(tc, w)
        end = tc[-1]
        rates = np.concatenate([np.abs(sp(end, 1)), np.abs(sp(end, 2)), [abs(w[-1]), abs(w_spline(end, 1))]])
        if np.all(rates < REST_RATE):
            break
        if tail >= MAX_TAIL:
            raise CueingError(f"washout: the machine is not at rest {MAX_TAIL:g} s after the flight (a rate of "
                              f"{rates.max():.3g} rad/s or rad/s^2 remains): raise the high-pass frequencies")
        tail = min(2 * tail, MAX_TAIL)

    try:                                     # the splines again, sampled at the controller's period
        traj = cabin_trajectory(model, tc, att, w, p.period, flight.name or "flight", T, chain=chain)
    except CueingError as exc:
        raise CueingError(f"washout: {exc}: lower tilt_max or the rate high-pass frequencies") from None
    return traj, g_max, glev


def cabin_trajectory(model, t, attitude, arm_rate, period: float = 0.001, name: str = "flight",
                     flight_end: float | None = None, chain=None):
    """The joint trajectory of the SDT (a :class:`sdt_sym.control.cabin.CabinTrajectory`) from samples of the
    attitude of H relative to the arm's level frame L (``attitude`` (K, 3): roll, pitch, heading, rad) and of
    the arm rate (``arm_rate`` (K,), rad/s) at times ``t`` (K,) from 0: both made C2 by cubic splines
    (scipy), sampled every ``period`` s; the gimbal angles their closed form on branch 1
    (:func:`sdt_sym.control.cabin.solve_gimbals`, with their rates and accelerations), the arm angle the
    spline's integral from 0.  ``g_command`` is the arm rate's sustained G, ``g_level`` with its tangential
    part.  Segments: "flight" up to ``flight_end`` (default: the end), then "run-out".  :class:`CueingError`
    (one line) at gimbal lock.  A cueing method builds its result with it."""
    from scipy.interpolate import CubicSpline

    from sdt_sym.control.cabin import CABIN_SCENARIO, CabinTrajectory, LOCK_MARGIN, gimbal_chain, solve_gimbals

    chain = chain or gimbal_chain(model)
    R, g0 = chain.radius, chain.g0
    tc = np.asarray(t, dtype=float)
    sp, w_spline = CubicSpline(tc, np.asarray(attitude, dtype=float), axis=0), CubicSpline(tc, arm_rate)
    end = float(tc[-1])
    K = int(math.ceil(end / period - 1e-9)) + 1
    ts = np.arange(K) * period
    ts[-1] = min(ts[-1], end)
    series = [np.stack([sp(ts)[:, i], sp(ts, 1)[:, i], 0.5 * sp(ts, 2)[:, i]]) for i in range(3)]
    (q2, q3, q4), cosq3 = solve_gimbals(chain, series, branch=1)
    locked = np.nonzero(cosq3 < math.sin(LOCK_MARGIN))[0]
    if locked.size:
        k = locked[0]
        raise CueingError(f"the attitude reaches gimbal lock at t = {ts[k]:.6g} s (roll "
                          f"{math.degrees(series[0][0][k]):.4g} deg, pitch {math.degrees(series[1][0][k]):.4g} deg)")
    q1 = w_spline.antiderivative()(ts)
    wq, aq = w_spline(ts), w_spline(ts, 1)
    q = np.column_stack([q1, q2[0], q3[0], q4[0]])
    qd = np.column_stack([wq, q2[1], q3[1], q4[1]])
    qdd = np.column_stack([aq, 2 * q2[2], 2 * q3[2], 2 * q4[2]])
    g_cmd = np.sqrt(1.0 + (wq**2 * R / g0) ** 2)
    g_lev = np.sqrt(g_cmd**2 + (aq * R / g0) ** 2)
    fe = end if flight_end is None else float(flight_end)
    segments = [(0, "flight", 0.0, fe, "cue")] + ([(1, "run-out", fe, float(ts[-1]), "cue")] if fe < ts[-1] else [])
    return CabinTrajectory(t=ts, q=q, qd=qd, qdd=qdd, joint_names=model.joint_names, period=period, motion=name,
                           scenario=CABIN_SCENARIO, segments=segments, attitude=sp(ts), g_command=g_cmd,
                           g_level=g_lev, branch=1, radius=R)


#: The cueing methods by name: a function or "module:function", looked up when asked for.
METHODS = {"washout": washout, "optimal": "sdt_sym.control.optimal_cueing:optimal_cue",
           "mpc": "sdt_sym.control.optimal_cueing:mpc_cue"}


def cue(model, dynamics, flight, method: str = "washout", params=None) -> CueResult:
    """The trajectory of ``method`` (:data:`METHODS`) for ``flight``; :class:`CueingError` (one line) when the
    method is unknown, not available or gives no trajectory."""
    if method not in METHODS:
        raise CueingError(f"unknown cueing method '{method}'; one of {', '.join(METHODS)}")
    fn = METHODS[method]
    if isinstance(fn, str):
        mod, name = fn.split(":")
        try:
            fn = getattr(importlib.import_module(mod), name)
        except (ImportError, AttributeError):
            raise CueingError(f"cueing method '{method}' is not available in this installation ({fn})") from None
    res = fn(model, dynamics, flight, params=params) if params is not None else fn(model, dynamics, flight)
    if not isinstance(res, CueResult):
        raise CueingError(f"cueing method '{method}' gave {type(res).__name__}, not a CueResult")
    return res


# ----------------------------------------------------------------------------- perception and score
def flight_perception(flight, params=None):
    """The perception model on the flight's own cues (time from 0), the true vertical from its attitude."""
    from sdt_sym.control.perception import perceive

    return perceive(flight.t - flight.t[0], flight.omega_H, flight.f_H, params, true_down=flight.true_down)


def sdt_perception(model, dynamics, traj, params=None):
    """The perception model on the SDT's cues along ``traj`` (the generated point kinematics at the head,
    the true vertical from the commanded attitude relative to L)."""
    from sdt_sym.control.perception import cabin_perception

    return cabin_perception(model, dynamics, traj, params)


#: The score's channels: key, label, unit, detection threshold in that unit, and its source.  The
#: perceived rates and tilt use the perception model's thresholds (docs/perception.md); the otoliths'
#: specific force the linear-motion direction thresholds of Benson, Spencer and Stott (1986, Aviat.
#: Space Environ. Med. 57:1088-1096): 0.063 (x), 0.057 (y), 0.154 (z) m/s^2.
CHANNELS = (("perceived_roll_rate", "perceived roll rate", "deg/s"),
            ("perceived_pitch_rate", "perceived pitch rate", "deg/s"),
            ("perceived_yaw_rate", "perceived yaw rate", "deg/s"),
            ("perceived_roll", "perceived roll (vertical)", "deg"),
            ("perceived_pitch", "perceived pitch (vertical)", "deg"),
            ("Gx", "Gx (otoliths)", "g"), ("Gy", "Gy (otoliths)", "g"), ("Gz", "Gz (otoliths)", "g"))
FORCE_THRESHOLDS = (0.063 / G0, 0.057 / G0, 0.154 / G0)


@dataclass(frozen=True)
class ChannelScore:
    key: str
    label: str
    unit: str
    threshold: float
    rms: float
    peak: float
    within: float                 # share of the flight's time with |SDT - flight| <= threshold


@dataclass(frozen=True)
class Score:
    """Per channel (:data:`CHANNELS`) the perception error of the SDT against the flight's own."""

    channels: tuple[ChannelScore, ...]
    t: np.ndarray = field(repr=False, default=None)
    flight: dict = field(repr=False, default_factory=dict)        # key -> (K,) the flight's perception
    sdt: dict = field(repr=False, default_factory=dict)           # key -> (K,) the SDT's, at the flight's t

    def as_dict(self) -> dict:
        return {c.key: {"label": c.label, "unit": c.unit, "threshold": c.threshold, "rms": c.rms, "peak": c.peak,
                        "within_threshold": c.within} for c in self.channels}


def _channels(per) -> dict:
    deg = 180.0 / math.pi
    out = {}
    for i, a in enumerate(("roll", "pitch", "yaw")):
        out[f"perceived_{a}_rate"] = per.perceived_velocity[:, i] * deg
    out["perceived_roll"], out["perceived_pitch"] = per.perceived_tilt[:, 0] * deg, per.perceived_tilt[:, 1] * deg
    g = per.g_vector
    out["Gx"], out["Gy"], out["Gz"] = g[:, 0], g[:, 1], g[:, 2]
    return out


def score(flight_perception, sdt_perception) -> Score:
    """The SDT's perception against the flight's (both :class:`sdt_sym.control.perception.Perception`, time
    from 0), the SDT's interpolated onto the flight's samples within the SDT's run: per channel the RMS (over
    time) and peak of the difference and the share of the time within the detection threshold (each sample
    standing for the time half-way to its neighbours, so that a flight sampled unevenly is scored by time)."""
    pf, ps = flight_perception, sdt_perception
    th = dict(zip(("perceived_roll_rate", "perceived_pitch_rate", "perceived_yaw_rate"),
                  np.degrees(pf.params.rotation_threshold)))
    th["perceived_roll"] = th["perceived_pitch"] = math.degrees(pf.params.tilt_threshold)
    th.update(zip(("Gx", "Gy", "Gz"), FORCE_THRESHOLDS))
    inside = pf.t <= ps.t[-1] + 1e-9
    t = pf.t[inside]
    # each sample stands for the time half-way to its neighbours: shares and RMS are of time, not of samples
    if len(t) > 1:
        mid = np.concatenate([[t[0]], 0.5 * (t[1:] + t[:-1]), [t[-1]]])
        weight = np.diff(mid) / (t[-1] - t[0])
    else:
        weight = np.ones(1)
    cf, cs = _channels(pf), _channels(ps)
    out, fl, sd = [], {}, {}
    for key, label, unit in CHANNELS:
        a = cf[key][inside]
        b = np.interp(t, ps.t, cs[key])
        e = b - a
        fl[key], sd[key] = a, b
        out.append(ChannelScore(key, label, unit, float(th[key]), float(np.sqrt(np.sum(weight * e**2))),
                                float(np.max(np.abs(e))), float(np.sum(weight * (np.abs(e) <= th[key])))))
    return Score(tuple(out), t, fl, sd)


# ----------------------------------------------------------------------------- feasibility and the closed loop
def check_trajectory(model, dynamics, traj) -> list:
    """The limits and ratings ``traj`` exceeds (:func:`sdt_sym.control.feasibility.check_limits`)."""
    from sdt_sym.control.feasibility import check_limits

    return check_limits(traj, model, dynamics)


@dataclass(frozen=True)
class LoopCheck:
    """The nonlinear closed loop along a cueing trajectory: the generated controller (PD + the whole inverse
    dynamics, discrete, torque held, saturation at the ratings), the cabin scenario's load error; per joint
    the peak tracking error (rad), the torque margin (1 - peak / rating), and the run's status."""

    max_error: tuple[float, ...]
    rms_error: tuple[float, ...]
    torque_margin: tuple[float | None, ...]
    peak_torque: tuple[float, ...]
    status: str
    saturated: bool
    problems: tuple[str, ...]
    kp: tuple[float, ...]
    kd: tuple[float, ...]


def closed_loop(model, dynamics, traj) -> LoopCheck:
    """Run ``traj`` through the nonlinear closed loop (:class:`LoopCheck`); needs the model's
    lowest_natural_frequency for the gains."""
    from sdt_sym.control.closedloop import HOLD_SECONDS, check_run
    from sdt_sym.control.tuning import tune
    from sdt_sym.model.motion import Trajectory
    from sdt_sym.model.options import Feedforward, Plant
    from sdt_sym.runtime.engine import SimOptions, SimulationError, engine_for

    if model.lowest_natural_frequency is None:
        raise CueingError(f"{model.source}: [structure] lowest_natural_frequency is needed for the gains")
    rows = tune(dynamics.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    sc = traj.scenario
    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, load=True, amplitude=sc.A, omega_d=sc.omega_d,
                     saturation=True)
    eng = engine_for(dynamics)
    try:
        run = eng.run(traj, kp, kd, Feedforward.INVERSE_DYNAMICS, opt, chunk=20_000)
    except SimulationError as exc:
        raise CueingError(f"closed loop: {exc}") from None
    n = int(round(HOLD_SECONDS / traj.period))
    th = traj.t[-1] + traj.period * np.arange(1, n + 1)
    held = Trajectory(t=np.concatenate([[traj.t[-1]], th]), q=np.repeat(traj.q[-1:], n + 1, axis=0),
                      qd=np.zeros((n + 1, model.n)), qdd=np.zeros((n + 1, model.n)), joint_names=traj.joint_names,
                      period=traj.period, motion=traj.motion, scenario=sc)
    try:
        hold = eng.run(held, kp, kd, Feedforward.INVERSE_DYNAMICS, opt, state=run.state)
    except SimulationError:
        hold = None
    chk = check_run(run, hold, model)
    err = np.abs(run.error)
    return LoopCheck(tuple(float(x) for x in err.max(axis=0)),
                     tuple(float(x) for x in np.sqrt(np.mean(err**2, axis=0))),
                     tuple(chk.torque_margin), tuple(float(x) for x in chk.peak_torque), chk.status, chk.saturated,
                     tuple(chk.problems), tuple(kp), tuple(kd))


def trajectory_csv(model, traj) -> str:
    """The joint trajectory as ``sdt-gen trajectory --cabin ... --csv`` writes it: t [s]; q [rad], qd [rad/s],
    qdd [rad/s^2] per joint; the commanded roll, pitch, heading of H relative to L [rad]; the arm's sustained
    G and the G level with its tangential part [g]; shortest exact decimals."""
    from sdt_sym.control.cabin import CABIN_COLUMNS
    from sdt_sym.model.joints import csv_columns

    header = ",".join(["t_s"] + [c for k, x in enumerate(("q", "qd", "qdd")) for c in csv_columns(x, model.joints, k)]
                      + list(CABIN_COLUMNS))
    data = np.column_stack([traj.t, traj.q, traj.qd, traj.qdd, traj.attitude, traj.g_command, traj.g_level])
    return "\n".join([header] + [",".join(map(repr, row)) for row in data.tolist()]) + "\n"
