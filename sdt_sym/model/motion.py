"""Motion programs: per-joint point-to-point segments sampled at the interpolation period.

A motion file (TOML) lists, per joint, segments executed one after another::

    name = "typical"
    model = "sdt"                    # the model it is written for (joint names are checked)
    interpolation_period = 0.001     # s (default 0.001)
    profile = "scurve"               # "trapezoidal" or "scurve" (default "trapezoidal")

    [[joint]]
    name = "yaw"
    start = 0.0                      # rad (default 0)
    [[joint.segment]]
    target = 1.5                     # rad, absolute
    qd_max = 0.3                     # rad/s
    qdd_max = 0.1                    # rad/s^2
    jerk_max = 0.4                   # rad/s^3, S-curve only
    delay = 0.0                      # s before the move (default 0)
    dwell = 2.0                      # s after it (default 0)
    profile = "trapezoidal"          # overrides the file's profile (optional)

Every segment starts and ends at rest.  The trapezoidal profile has piecewise
constant acceleration; the S-curve (double-S, Biagiotti and Melchiorri 2008,
section 3.4) piecewise constant jerk.  Both are built from exact pieces, so q
and qd are continuous, and the S-curve's qdd too.

Scaling (the paper's "velocities x20" and "accelerations x50") multiplies the
limits and keeps the end points: ``velocity_scale`` multiplies every qd_max,
``acceleration_scale`` every qdd_max and jerk_max (so an S-curve keeps the time it
takes to build up its acceleration).  The result is the motion the planner
produces with the faster limits, not the same curve replayed faster.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sdt_sym.text import did_you_mean, quoted_key, short
from sdt_sym.model.io import parse_toml, read_limited
from sdt_sym.model.reader import InputError, ModelError, Reader
from sdt_sym.model.robot import MAX_JOINTS

__all__ = ["Fourier", "fourier_limit_problem", "MotionError", "MotionProgram", "Scenario", "SCENARIOS", "Segment", "Trajectory",
           "joint_pieces", "load_motion", "sample", "scurve_pieces", "trapezoid_pieces"]


class MotionError(InputError):
    """A motion file was rejected; one line per problem naming file, joint, segment and field."""


@dataclass(frozen=True)
class Scenario:
    """A named variant of a motion: limit scales and the load-torque disturbance of its runs."""

    name: str
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    A: float = 0.05            # relative load-torque error amplitude, T_L = T^_L (1 + A sin(omega_D t))
    omega_d: float = 100.0     # rad/s
    description: str = ""


#: The bundled scenarios: the motion as programmed, its velocity limits x20, its acceleration
#: limits x50.  A and omega_D are those of the SDT paper's runs, where their sources are
#: recorded (:data:`sdt_sym.paper.data.RUNS`; tests/report/test_report.py checks the two agree).
SCENARIOS = {
    "nominal": Scenario("nominal", 1.0, 1.0, 0.05, 100.0, "the motion as programmed"),
    "vel_x20": Scenario("vel_x20", 20.0, 1.0, 0.125, 100.0, "velocity limits x20"),
    "acc_x50": Scenario("acc_x50", 1.0, 50.0, 0.125, 100.0, "acceleration limits x50"),
}


@dataclass(frozen=True)
class Segment:
    target: float
    qd_max: float
    qdd_max: float
    jerk_max: float | None = None
    delay: float = 0.0
    dwell: float = 0.0
    profile: str = "trapezoidal"


@dataclass(frozen=True)
class Fourier:
    """A finite Fourier series of one joint (Swevers et al. 1997), played ``periods`` times from
    ``start`` at rest: with omega = 2 pi / period,

    q(t)  = start + sum_l [a_l / (l omega) sin(l omega t) + b_l / (l omega) (1 - cos(l omega t))]
    qd(t) = sum_l [a_l cos(l omega t) + b_l sin(l omega t)]

    ``sine`` holds a_l and ``cosine`` b_l (rad/s or m/s), l = 1 .. L; at rest at the start (and so
    at the end of every period) means sum_l a_l = 0 and sum_l l b_l = 0 (qd = qdd = 0).
    """

    period: float
    sine: tuple[float, ...]
    cosine: tuple[float, ...]
    periods: int = 1

    @property
    def duration(self) -> float:
        return self.period * self.periods

    def evaluate(self, t: np.ndarray, start: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at times ``t``; after the last period the joint holds ``start`` at rest."""
        t = np.asarray(t, dtype=float).reshape(-1)
        w = 2.0 * math.pi / self.period
        lw = w * np.arange(1, len(self.sine) + 1)
        a, b = np.asarray(self.sine), np.asarray(self.cosine)
        q, qd, qdd = (np.empty(t.shape) for _ in range(3))
        step = max(1, (1 << 20) // len(lw))            # bounded memory: at most 2^20 terms at once
        for k in range(0, t.size, step):
            tt = np.minimum(t[k:k + step], self.duration)[:, None]
            s, c = np.sin(lw * tt), np.cos(lw * tt)
            q[k:k + step] = start + (a / lw * s + b / lw * (1.0 - c)).sum(-1)
            qd[k:k + step] = (a * c + b * s).sum(-1)
            qdd[k:k + step] = (lw * (b * c - a * s)).sum(-1)
        done = t >= self.duration
        q[done], qd[done], qdd[done] = start, 0.0, 0.0
        return q, qd, qdd


@dataclass(frozen=True)
class JointProgram:
    name: str
    start: float
    segments: tuple[Segment, ...]
    fourier: Fourier | None = None


@dataclass(frozen=True)
class MotionProgram:
    name: str
    joints: tuple[JointProgram, ...]
    model: str | None = None
    title: str = ""
    interpolation_period: float = 0.001
    source: str = ""


# ----------------------------------------------------------------------------- profiles
# A piece is (duration, a0, jerk): over the piece, qdd = a0 + jerk * tau.

def trapezoid_pieces(distance: float, v: float, a: float) -> list[tuple[float, float, float]]:
    """Rest-to-rest trapezoidal velocity profile over ``distance >= 0``.

    Cruise at ``v`` if the move is long enough (``distance >= v^2 / a``), else a
    triangle with peak ``sqrt(distance a)``.
    """
    if distance <= 0:
        return []
    if distance >= v * v / a:
        ta, tv = v / a, distance / v - v / a
    else:
        ta, tv = math.sqrt(distance / a), 0.0
    return [(ta, a, 0.0), (tv, 0.0, 0.0), (ta, -a, 0.0)]


def scurve_pieces(distance: float, v: float, a: float, j: float) -> list[tuple[float, float, float]]:
    """Rest-to-rest double-S (jerk-limited) profile over ``distance >= 0``.

    Biagiotti and Melchiorri (2008), section 3.4, with zero boundary velocities:
    jerk phases of length Tj, acceleration phase Ta, cruise Tv; when ``v`` or
    ``a`` cannot be reached the phases shrink (cases 3.4.2).
    """
    if distance <= 0:
        return []
    if v * j >= a * a:
        tj, ta = a / j, a / j + v / a
    else:
        tj = math.sqrt(v / j)
        ta = 2 * tj
    tv = distance / v - ta
    if tv < 0:                                       # v is not reached
        tv = 0.0
        tj = a / j
        ta = tj / 2 + math.sqrt((tj / 2) ** 2 + distance / a)
        if ta < 2 * tj:                              # nor is a
            tj = (distance / (2 * j)) ** (1 / 3)
            ta = 2 * tj
    alim = j * tj
    tc = ta - 2 * tj
    return [(tj, 0.0, j), (tc, alim, 0.0), (tj, alim, -j), (tv, 0.0, 0.0),
            (tj, 0.0, -j), (tc, -alim, 0.0), (tj, -alim, j)]


@dataclass
class _Piecewise:
    """Exact piecewise-cubic joint motion: breakpoints with (q, qd, qdd) and jerk."""

    t0: list[float] = field(default_factory=list)
    q0: list[float] = field(default_factory=list)
    v0: list[float] = field(default_factory=list)
    a0: list[float] = field(default_factory=list)
    jerk: list[float] = field(default_factory=list)

    def add(self, t: float, q: float, v: float, a: float, j: float) -> None:
        self.t0.append(t)
        self.q0.append(q)
        self.v0.append(v)
        self.a0.append(a)
        self.jerk.append(j)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t0 = np.asarray(self.t0)
        k = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(t0) - 1)
        dt = t - t0[k]
        q0, v0, a0, j = (np.asarray(x)[k] for x in (self.q0, self.v0, self.a0, self.jerk))
        return (q0 + v0 * dt + a0 * dt**2 / 2 + j * dt**3 / 6,
                v0 + a0 * dt + j * dt**2 / 2,
                a0 + j * dt)


def joint_pieces(jp: JointProgram, vs: float, as_: float
                 ) -> tuple[_Piecewise, list[tuple[float, float]], float]:
    """Pieces of one joint, the (start, end) time of every segment's move, and its end time."""
    pw = _Piecewise()
    t, q = 0.0, jp.start
    spans = []
    if jp.fourier is not None:            # evaluated by sample; here its hold at the start and its end
        pw.add(0.0, q, 0.0, 0.0, 0.0)
        return pw, [(0.0, jp.fourier.duration)], jp.fourier.duration
    for seg in jp.segments:
        if seg.delay > 0:
            pw.add(t, q, 0.0, 0.0, 0.0)
            t += seg.delay
        dist = seg.target - q
        sign = 1.0 if dist >= 0 else -1.0
        v, a = seg.qd_max * vs, seg.qdd_max * as_
        if seg.profile == "scurve":
            pieces = scurve_pieces(abs(dist), v, a, seg.jerk_max * as_)
        else:
            pieces = trapezoid_pieces(abs(dist), v, a)
        start = t
        qq, vv = q, 0.0
        for dur, a0, jj in pieces:
            if dur <= 0:
                continue
            pw.add(t, qq, vv, sign * a0, sign * jj)
            qq += vv * dur + sign * (a0 * dur**2 / 2 + jj * dur**3 / 6)
            vv += sign * (a0 * dur + jj * dur**2 / 2)
            t += dur
        spans.append((start, t))
        q = seg.target                                # land exactly on the end point
        pw.add(t, q, 0.0, 0.0, 0.0)
        t += seg.dwell
    if not pw.t0:
        pw.add(0.0, q, 0.0, 0.0, 0.0)
    return pw, spans, t


@dataclass(frozen=True)
class Trajectory:
    """A sampled reference: ``t`` (K,), and ``q``, ``qd``, ``qdd`` (K, n), SI units."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joint_names: tuple[str, ...]
    period: float
    motion: str
    scenario: Scenario
    segment_times: tuple[tuple[tuple[float, float], ...], ...] = ()

    @property
    def duration(self) -> float:
        return float(self.t[-1])


def sample(program: MotionProgram, joint_names: tuple[str, ...], scenario: Scenario | str = "nominal",
           period: float | None = None) -> Trajectory:
    """Sample a motion program at the interpolation period into q_r, qd_r, qdd_r.

    Joints the program does not mention stay at 0.  The run lasts until the
    last joint has finished (its final dwell included); the others hold.
    """
    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    T = period or program.interpolation_period
    by_name = {jp.name: jp for jp in program.joints}
    motions, spans, ends = [], [], []
    for name in joint_names:
        jp = by_name.get(name, JointProgram(name, 0.0, ()))
        pw, sp, end = joint_pieces(jp, sc.velocity_scale, sc.acceleration_scale)
        motions.append(pw)
        spans.append(tuple(sp))
        ends.append(end)
    end = max(ends)
    if not (end / T + 1) * max(len(joint_names), 1) <= MAX_JOINT_SAMPLES:    # a period or scenario of the caller's
        raise MotionError([f"{program.source or program.name}: {end:.6g} s at {T:g} s for {len(joint_names)} "
                           f"joints is over the {MAX_JOINT_SAMPLES:.3g} joint samples a run may hold"])
    K = int(math.ceil(end / T - 1e-9)) + 1
    t = np.arange(K) * T
    q, qd, qdd = (np.empty((K, len(joint_names))) for _ in range(3))
    for i, (name, m) in enumerate(zip(joint_names, motions)):
        jp = by_name.get(name)
        if jp is not None and jp.fourier is not None:     # played as written in every scenario
            q[:, i], qd[:, i], qdd[:, i] = jp.fourier.evaluate(t, jp.start)
        else:
            q[:, i], qd[:, i], qdd[:, i] = m.evaluate(t)
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=tuple(joint_names), period=T, motion=program.name,
                      scenario=sc, segment_times=tuple(spans))


# ----------------------------------------------------------------------------- reading
_TOP = {"name", "title", "model", "interpolation_period", "profile", "joint"}

# Bounds on a motion file (docs/motion-format.md, "Limits").
#: Range of the interpolation period, s.
PERIOD_RANGE = (1e-6, 1.0)
#: Most segments per joint.
MAX_SEGMENTS = 1000
#: Largest |start| and |target| (rad or m; the model's q_limits apply too).
MAX_POSITION = 1e6
#: Range of qd_max, qdd_max and jerk_max (SI units).
RATE_RANGE = (1e-9, 1e6)
JERK_RANGE = (1e-9, 1e9)
#: Longest delay or dwell, s.
MAX_WAIT = 1e6
#: Most samples of a run times its joints: q, qd and qdd of the sampled run then take
#: at most 3 x 8 x 8e6 bytes = 192 MB.
MAX_JOINT_SAMPLES = 8_000_000
_JOINT = {"name", "start", "segment", "fourier"}
_FOURIER = {"period", "periods", "sine", "cosine"}
#: Most harmonics of a Fourier joint, and most periods it is played.
MAX_HARMONICS = 100
MAX_PERIODS = 1000
#: A Fourier joint is at rest at its start when |sum a_l| and |sum l b_l| are at most this
#: fraction of the sum of the |a_l| and of the |l b_l| (rounding of the file's decimals).
REST_TOLERANCE = 1e-9
#: Samples per period of the highest harmonic where a Fourier joint's q is checked against q_limits.
LIMIT_SAMPLES = 64


def _read_fourier(rd: Reader, where: str, tf: Any, start: float, lim: tuple[float, float]) -> Fourier | None:
    """A ``[joint.fourier]`` table, or None after its problems are recorded."""
    where = f"{where} fourier"
    if not isinstance(tf, dict):
        rd.err(where, "must be a table")
        return None
    for key in tf:
        if key not in _FOURIER:
            rd.err(where, f"unknown key {quoted_key(key)}{did_you_mean(key, sorted(_FOURIER))}")
    for key in ("period", "sine", "cosine"):
        if key not in tf:
            rd.err(where, f"missing key '{key}'")
    period = rd.bounded(tf, "period", where, positive=True, limit=MAX_WAIT, least=1e-3, unit=" s")
    periods = tf.get("periods", 1)
    if isinstance(periods, bool) or not isinstance(periods, int) or not 1 <= periods <= MAX_PERIODS:
        rd.err(where, f"periods must be a whole number from 1 to {MAX_PERIODS}, not {short(repr(periods))}")
        periods = None
    coeffs = []
    for key in ("sine", "cosine"):
        v = tf.get(key)
        if v is None:
            coeffs.append(None)
            continue
        if (not isinstance(v, list) or not 1 <= len(v) <= MAX_HARMONICS
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            rd.err(where, f"{key} must be a list of 1 to {MAX_HARMONICS} numbers")
            coeffs.append(None)
        elif not all(math.isfinite(x) and abs(x) <= RATE_RANGE[1] for x in v):
            rd.err(where, f"{key}: every coefficient must be finite and at most {RATE_RANGE[1]:g} in magnitude")
            coeffs.append(None)
        else:
            coeffs.append(tuple(float(x) for x in v))
    a, b = coeffs
    if a is not None and b is not None and len(a) != len(b):
        rd.err(where, f"sine has {len(a)} coefficients and cosine {len(b)}: one of each per harmonic")
        return None
    if None in (period, periods, a, b):
        return None
    ls = range(1, len(a) + 1)
    if abs(sum(a)) > REST_TOLERANCE * max(sum(abs(x) for x in a), 1e-300):
        rd.err(where, f"sine: the coefficients sum to {sum(a):.6g}, not 0: the joint would not start at rest (qd)")
        return None
    if abs(sum(l * x for l, x in zip(ls, b))) > REST_TOLERANCE * max(sum(l * abs(x) for l, x in zip(ls, b)), 1e-300):
        rd.err(where, "cosine: sum of l b_l is not 0: the joint would not start at rest (qdd)")
        return None
    f = Fourier(period, a, b, periods)
    problem = fourier_limit_problem(f, start, lim)
    if problem:
        rd.err(where, problem)
        return None
    return f


def fourier_limit_problem(f: Fourier, start: float, lim: tuple[float, float]) -> str | None:
    """Why the series may leave ``q_limits`` at some instant, or None.

    q is evaluated at :data:`LIMIT_SAMPLES` instants per period of the highest harmonic,
    h apart; between two of them it exceeds the larger by at most ``max|qdd| h^2 / 8``, with
    ``max|qdd| <= sum_l l omega (|a_l| + |b_l|)``, so every instant is within the limits when
    the samples are that far inside them.
    """
    if not (math.isfinite(lim[0]) or math.isfinite(lim[1])):
        return None
    L = len(f.sine)
    t = np.linspace(0.0, f.period, LIMIT_SAMPLES * L + 1)
    h = f.period / (LIMIT_SAMPLES * L)
    lw = 2.0 * math.pi / f.period * np.arange(1, L + 1)
    room = float(np.sum(lw * (np.abs(f.sine) + np.abs(f.cosine)))) * h * h / 8.0
    q = f.evaluate(t, start)[0]
    k = int(np.argmax(np.maximum(lim[0] - q, q - lim[1])))
    if not lim[0] + room <= q[k] <= lim[1] - room:
        return (f"q reaches {q[k]:.6g} at t = {t[k]:.6g} s, outside the joint's q_limits [{lim[0]}, {lim[1]}]"
                + (f" or within {room:.3g} of them (the bound between the {LIMIT_SAMPLES * L + 1} instants "
                   "checked)" if lim[0] <= q[k] <= lim[1] else ""))
    return None
_SEG = {"target", "qd_max", "qdd_max", "jerk_max", "delay", "dwell", "profile"}


def _read_segment(rd: Reader, sw: str, ts: Any, profile: str, lim: tuple[float, float]) -> Segment | None:
    """One ``[[joint.segment]]`` table, or None after its problems are recorded."""
    if not isinstance(ts, dict):
        rd.err(sw, "must be a table")
        return None
    for key in ts:
        if key not in _SEG:
            rd.err(sw, f"unknown key {quoted_key(key)}{did_you_mean(key, sorted(_SEG))}")
    for key in ("target", "qd_max", "qdd_max"):
        if key not in ts:
            rd.err(sw, f"missing key '{key}'")
    target = rd.bounded(ts, "target", sw, limit=MAX_POSITION)
    v = rd.bounded(ts, "qd_max", sw, positive=True, limit=RATE_RANGE[1], least=RATE_RANGE[0])
    a = rd.bounded(ts, "qdd_max", sw, positive=True, limit=RATE_RANGE[1], least=RATE_RANGE[0])
    jerk = rd.bounded(ts, "jerk_max", sw, positive=True, limit=JERK_RANGE[1], least=JERK_RANGE[0])
    delay = rd.bounded(ts, "delay", sw, default=0.0, nonneg=True, limit=MAX_WAIT, unit=" s")
    dwell = rd.bounded(ts, "dwell", sw, default=0.0, nonneg=True, limit=MAX_WAIT, unit=" s")
    prof = ts.get("profile", profile)
    if prof not in ("trapezoidal", "scurve"):
        rd.err(sw, f"profile must be \"trapezoidal\" or \"scurve\", not {short(repr(prof))}")
        return None
    if prof == "scurve" and "jerk_max" in ts and jerk is None:
        return None
    if prof == "scurve" and "jerk_max" not in ts:
        rd.err(sw, "an S-curve segment needs jerk_max")
        return None
    if target is not None and not lim[0] <= target <= lim[1]:
        rd.err(sw, f"target {target} is outside the joint's q_limits [{lim[0]}, {lim[1]}]")
        return None
    if None in (target, v, a, delay, dwell):
        return None
    return Segment(target, v, a, jerk, delay, dwell, prof)


def _read_joint_program(rd: Reader, k: int, tj: Any, profile: str, joint_names, q_limits,
                        seen: set[str]) -> JointProgram | None:
    """One ``[[joint]]`` table with its segments, or None after its problems are recorded."""
    if not isinstance(tj, dict):
        rd.err(f"joint {k + 1}", "must be a table")
        return None
    jname = tj.get("name")
    where = f"joint '{short(jname)}'" if isinstance(jname, str) else f"joint {k + 1}"
    for key in tj:
        if key not in _JOINT:
            rd.err(where, f"unknown key {quoted_key(key)}{did_you_mean(key, sorted(_JOINT))}")
    if not isinstance(jname, str):
        rd.err(where, "missing key 'name'" if jname is None else f"name must be a string, not {type(jname).__name__}")
        return None
    if joint_names is not None and jname not in joint_names:
        rd.err(where, f"not a joint of the model{did_you_mean(jname, sorted(joint_names))}")
    if jname in seen:
        rd.err(where, "listed twice")
    seen.add(jname)
    start = rd.bounded(tj, "start", where, default=0.0, limit=MAX_POSITION)
    lim = (q_limits or {}).get(jname, (-math.inf, math.inf))
    tss = tj.get("segment", [])
    if not isinstance(tss, list):
        rd.err(where, f"segment must be an array of [[joint.segment]] tables, not "
                      f"{'one table' if isinstance(tss, dict) else type(tss).__name__}")
        tss = []
    elif len(tss) > MAX_SEGMENTS:
        rd.err(where, f"{len(tss)} segments; at most {MAX_SEGMENTS} per joint")
        tss = []
    segs = [_read_segment(rd, f"{where} segment {s + 1}", ts, profile, lim) for s, ts in enumerate(tss)]
    if start is not None and not lim[0] <= start <= lim[1]:
        rd.err(where, f"start {start} is outside the joint's q_limits [{lim[0]}, {lim[1]}]")
    fourier = None
    if "fourier" in tj:
        if tss:
            rd.err(where, "has both segments and a fourier table: a joint follows one or the other")
        elif start is not None:
            fourier = _read_fourier(rd, where, tj["fourier"], start, lim)
    return JointProgram(jname, start or 0.0, tuple(s for s in segs if s is not None), fourier)


def parse_motion(data: dict, source: str, joint_names: tuple[str, ...] | None = None,
                 q_limits: dict[str, tuple[float, float]] | None = None) -> MotionProgram:
    """Validate a parsed motion document; raises :class:`MotionError`."""
    rd = Reader(source, MotionError)
    if not isinstance(data, dict):
        raise MotionError([f"{source}: not a table of keys"])
    for key in data:
        if key not in _TOP:
            rd.err("", f"unknown key {quoted_key(key)}{did_you_mean(key, sorted(_TOP))}")
    name = data.get("name")
    if name is None:
        rd.err("", "missing key 'name'")
    elif isinstance(name, str) and not name:
        rd.err("", "name must not be empty")
        name = None
    else:
        name = rd.text(data, "name", "")
    title = rd.text(data, "title", "")
    model = rd.text(data, "model", "")
    period = rd.bounded(data, "interpolation_period", "", default=0.001, positive=True, limit=PERIOD_RANGE[1],
                        least=PERIOD_RANGE[0], unit=" s")
    profile = data.get("profile", "trapezoidal")
    if profile not in ("trapezoidal", "scurve"):
        rd.err("", f"profile must be \"trapezoidal\" or \"scurve\", not {short(repr(profile))}")
        profile = "trapezoidal"
    tjs = data.get("joint", [])
    if not isinstance(tjs, list) or not tjs:
        rd.err("", "at least one [[joint]] table is needed" if isinstance(tjs, list) or "joint" not in data
               else "joint must be an array of [[joint]] tables")
        tjs = []
    elif len(tjs) > MAX_JOINTS:
        rd.err("", f"{len(tjs)} [[joint]] tables; at most {MAX_JOINTS}, as many as a model has joints")
        tjs = []
    seen: set[str] = set()
    joints = [_read_joint_program(rd, k, tj, profile, joint_names, q_limits, seen) for k, tj in enumerate(tjs)]
    rd.raise_if_any()
    joints = [jp for jp in joints if jp is not None]
    program = MotionProgram(name=name, joints=tuple(joints), model=model, title=title or "",
                            interpolation_period=period, source=source)
    # the nominal run is the longest: the bundled scenarios only raise the limits
    n_joints = len(joint_names) if joint_names is not None else len(joints)
    problem = _sample_count_problem(program, n_joints, period)
    if problem:
        raise MotionError([f"{source}: {problem}"])
    return program


def _sample_count_problem(program: MotionProgram, n_joints: int, period: float,
                          velocity_scale: float = 1.0, acceleration_scale: float = 1.0) -> str | None:
    """Why sampling ``program`` would take more than :data:`MAX_JOINT_SAMPLES`, or None."""
    ends = [(joint_pieces(jp, velocity_scale, acceleration_scale)[2], jp.name) for jp in program.joints]
    end, last = max(ends, default=(0.0, ""))
    samples = end / period + 1
    if not samples * max(n_joints, 1) <= MAX_JOINT_SAMPLES:
        return (f"interpolation_period: the motion lasts {end:.6g} s (joint '{short(last)}' ends last), "
                f"{samples:.3g} samples at {period:g} s for {n_joints} joints; at most {MAX_JOINT_SAMPLES:.3g} "
                "joint samples (samples x joints) are allowed: shorten the motion or lengthen the period")
    return None


def bundled_motions() -> list[str]:
    root = resources.files("sdt_sym") / "motions"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_motion(path_or_name: str | Path, joint_names: tuple[str, ...] | None = None,
                q_limits: dict[str, tuple[float, float]] | None = None) -> MotionProgram:
    """Read a motion file by path or bundled name (``"typical"``)."""
    text = str(path_or_name)
    p = Path(text)
    if not (p.suffix == ".toml" or p.exists() or "/" in text):
        bundled = resources.files("sdt_sym") / "motions" / f"{text}.toml"
        if not bundled.is_file():
            raise MotionError([f"{text}: no such bundled motion; bundled are {', '.join(bundled_motions())}"
                               f"{did_you_mean(text, sorted(bundled_motions()))}"])
        p, text = Path(str(bundled)), f"{text}.toml"
    try:
        data = parse_toml(read_limited(p, text, "motion file"), text)
    except ModelError as exc:
        raise MotionError(exc.problems) from None
    return parse_motion(data, text, joint_names, q_limits)
