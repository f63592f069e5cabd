"""The SDT's cabin-space planner: a cabin program in, joint trajectories out.

    from sdt_sym.model.cabin import load_cabin_program, CabinProgram, CabinError   # the file reader
    from sdt_sym.control.cabin import plan_cabin, CabinTrajectory
    traj = plan_cabin(model, program, dynamics=None, stretch=None, timing=None)
    # stretch: optional dict {segment index: time factor >= 1} lengthening segments in time;
    #   the index is the 0-based position in program.segments
    # timing: optional warp of the nominal time onto real time (sdt_sym.control.timing.SmoothTiming,
    #   from time_optimal_cabin), the path kept: see plan_cabin
    # traj: CabinTrajectory (a sdt_sym.model.motion.Trajectory) with .t (K,), .q/.qd/.qdd (K, n),
    #   .segments: list of (index, name, t_start, t_end, kind), .attitude (K, 3) commanded
    #   roll/pitch/heading [rad], .g_command (K,) commanded G level, .g_level (K,) the G level
    #   with the arm's tangential acceleration, .branch, .gimbal_lock: list of (t, attitude).

Structure (checked on the model's own joint frames, any other model refused in one line):
joint 1 turns the arm about the vertical (parallel to gravity); joints 2, 3, 4 are the
gimbals, whose axes at q = 0 are w1 (parallel to the arm's axis), w2 and w3, mutually
perpendicular and meeting at one point, the gimbal centre, where the point
``pilot_head`` is.  By the product of exponentials the cabin's rotation relative to the
arm is ``E(q) = exp(w1 q2) exp(w2 q3) exp(w3 q4)``; in the frame F = [w1, w2, s w3]
(s = det[w1 w2 w3] = +-1) that is ``Rx(q2) Ry(q3) Rz(s q4)``: the gimbals realise the
X-Y-Z Tait-Bryan sequence of F, which on the SDT is heading, then roll about the pilot's
fore-aft axis, then pitch about the lateral axis.

The pilot's head frame H (x forward, y right, z down, head to seat) is the cabin's frame
at q2 = q3 = q4 = 0 turned onto the level frame L of the arm: x_L the direction of travel
of the head for a positive arm rate, z_L along gravity, y_L = z_L x x_L (outward on the
SDT).  The commanded attitude is (roll phi, pitch theta, heading psi) of H relative to L
in the aerospace Z-Y-X sequence, ``H = L Rz(psi) Ry(theta) Rx(phi)``, so the gimbal angles
solve ``F^T L Rz Ry Rx L^T F = Rx(q2) Ry(q3) Rz(s q4)`` (X = that matrix):

    q3 = atan2(X02, b sqrt(X00^2 + X01^2))       b = +1 (branch 1, |q3| < 90 deg) or -1 (branch 2)
    q2 = atan2(-b X12, b X22),   q4 = s atan2(-b X01, b X00)

Branch 2 is branch 1 with q2 + pi, pi - q3, q4 + s pi.  The gimbals lock where
cos q3 = 0 (the pitch axis along the yaw axis: on the SDT a 90 deg roll at level pitch);
samples within ``lock_margin`` of it are reported, with the time and the commanded
attitude, as ``gimbal_lock`` events and left out of the forward-kinematics check.

The arm: with the head at radius R from the planetary axis and g0 = |gravity|, the
specific force at the head is f = a - g, of gravity, the centripetal w^2 R and the
tangential alpha R; G = |f| / g0 = sqrt(1 + (w^2 R / g0)^2 + (alpha R / g0)^2).  The G
command is the sustained G of the arm rate, ``G_c = sqrt(1 + (w^2 R / g0)^2)``, so
``w = sqrt(g0 sqrt(G_c^2 - 1) / R)``: in a hold it is the G level exactly; in a ramp
between levels above 1 G the profile shapes G_c, and from or to 1 G (the arm at rest,
where dw/dG is infinite) it shapes w.  ``g_level`` adds the tangential part.
A coordinated segment turns the cabin so that -f lies along the pilot's z (head to
seat) axis at every instant, tangential part included, heading as commanded:
with d = Rz(psi)^T L^T (-f), theta = atan2(d_x, d_z) and phi = -atan2(d_y, |(d_x, d_z)|).

Derivatives are exact: every quantity is carried as a truncated Taylor series in time
(the profile's own coefficients, pushed through sqrt, sin, cos and atan2 by their series
recurrences), so qd and qdd are the analytic derivatives of q.  The gimbal angles are
closed forms of the attitude; the arm angle is the integral of its rate, in closed form
where the rate is constant and otherwise by :func:`integrate` (adaptive Gauss-Kronrod,
to 1e-12 of the rate's peak times the time), segment by segment over the intervals
between consecutive samples and the segment's end, summed in extended precision: the
angle a segment ends at (where the next one starts) is the same sum as its samples.  The
planner then checks at every segment boundary that the attitude, its rate, the arm rate
and every joint's angle and rate are continuous (the arm angle each segment starts at
against one adaptive integral of the segment before, over its whole duration), and the
forward kinematics (numpy, from the model's DH frames) of every sample against the
commanded attitude to 1e-9.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sdt_sym.model.cabin import PROFILES, CabinError, CabinProgram
from sdt_sym.model.kinematics import chain_frames, link_transforms
from sdt_sym.model.motion import MAX_JOINT_SAMPLES, Scenario, Trajectory
from sdt_sym.model.robot import RobotModel
from sdt_sym.text import short as _short

__all__ = ["CABIN_COLUMNS", "CabinTrajectory", "GimbalChain", "arm_rate_series", "attitude_series", "forward_attitude", "gimbal_chain",
           "plan_cabin", "plan_segments", "solve_gimbals"]

#: Samples within this angle of gimbal lock (|cos q3| < sin(margin)) are lock events, rad.
LOCK_MARGIN = math.radians(1.0)
#: The cabin columns of a trajectory CSV after the joints': the commanded attitude of H relative to
#: the local level frame L (roll, pitch, heading) [rad], the arm's commanded sustained G and the G
#: level with its tangential part [g].
CABIN_COLUMNS = ("roll_L_rad", "pitch_L_rad", "heading_L_rad", "g_command_g", "g_level_g")
#: Largest forward-kinematics error of a sample the planner accepts (rotation matrix entries).
FK_TOLERANCE = 1e-9
#: Samples planned at a time (bounds the temporaries to some 100 MB).
CHUNK = 100_000
_ORDER = 3                 # Taylor order of the arm rate; attitude and joint angles are carried to 2
#: Relative accuracy of the arm angle's integral of its rate (adaptive quadrature).
QUAD_RTOL = 1e-12
#: Bisection rounds the adaptive quadrature may take before it gives up (each halves the worst interval).
QUAD_ROUNDS = 60
# The 15-point Gauss-Kronrod rule with its embedded 7-point Gauss rule on [-1, 1], the nodes >= 0
# (the negative ones mirror them): QUADPACK's dqk15 (Piessens, de Doncker-Kapenga, Ueberhuber and
# Kahaner, "QUADPACK", Springer 1983).  K15 integrates polynomials of degree 22 exactly, G7 of 13.
_XGK = np.array([0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
                 0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
                 0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
                 0.207784955007898467600689403773245, 0.0])
_WGK = np.array([0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
                 0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
                 0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
                 0.204432940075298892414161999234649, 0.209482141084727828012999174891714])
_WG = np.array([0.0, 0.129484966168869693270611432679082, 0.0, 0.279705391489276667901467771423780,
                0.0, 0.381830050505118944950369775488975, 0.0, 0.417959183673469387755102040816327])
#: The 15 nodes on [-1, 1] in increasing order, their Kronrod weights and their Gauss weights
#: (0 at the nodes only the Kronrod rule uses).
_GK_X = np.concatenate([-_XGK[:-1], _XGK[::-1]])
_GK_WK = np.concatenate([_WGK[:-1], _WGK[::-1]])
_GK_WG = np.concatenate([_WG[:-1], _WG[::-1]])
#: The scenario a planned cabin program carries: no limit scaling, the nominal run's load-torque error.
CABIN_SCENARIO = Scenario("cabin", 1.0, 1.0, 0.05, 100.0, "a cabin program as planned (nominal disturbance)")


# ----------------------------------------------------------------------------- Taylor series
# A series is an array (order + 1, ...) of coefficients c_k = x^(k) / k!.

def _const(v, shape, order=_ORDER):
    out = np.zeros((order + 1,) + shape)
    out[0] = v
    return out


def _mul(a, b):
    n = min(len(a), len(b))
    out = np.zeros((n,) + np.broadcast_shapes(a.shape[1:], b.shape[1:]))
    for k in range(n):
        for j in range(k + 1):
            out[k] = out[k] + a[j] * b[k - j]
    return out


def _div(a, b):
    n = min(len(a), len(b))
    out = np.zeros((n,) + np.broadcast_shapes(a.shape[1:], b.shape[1:]))
    for k in range(n):
        acc = a[k].copy() if np.ndim(a[k]) else a[k]
        for j in range(1, k + 1):
            acc = acc - b[j] * out[k - j]
        out[k] = acc / b[0]
    return out


def _sqrt(a):
    out = np.zeros_like(a)
    out[0] = np.sqrt(a[0])
    for k in range(1, len(a)):
        acc = a[k].copy()
        for j in range(1, k):
            acc = acc - out[j] * out[k - j]
        out[k] = acc / (2 * out[0])
    return out


def _sincos(a):
    s, c = np.zeros_like(a), np.zeros_like(a)
    s[0], c[0] = np.sin(a[0]), np.cos(a[0])
    for k in range(1, len(a)):
        for j in range(1, k + 1):
            s[k] = s[k] + j * a[j] * c[k - j] / k
            c[k] = c[k] - j * a[j] * s[k - j] / k
    return s, c


def _c(a, v):
    """The series a + v (v a constant)."""
    out = np.array(a, dtype=float, copy=True)
    out[0] = out[0] + v
    return out


def _deriv(a):
    k = np.arange(1, len(a)).reshape((-1,) + (1,) * (a.ndim - 1))
    return a[1:] * k


def _integral(d, c0):
    out = np.zeros((len(d) + 1,) + np.broadcast_shapes(d.shape[1:], np.shape(c0)))
    out[0] = c0
    for k in range(1, len(d) + 1):
        out[k] = d[k - 1] / k
    return out


def _atan2(y, x):
    n = min(len(y), len(x))
    y, x = y[:n], x[:n]
    w = _div(_mul(x, _deriv(y)) - _mul(y, _deriv(x)), _mul(x, x) + _mul(y, y))
    return _integral(w, np.arctan2(y[0], x[0]))


def _shape(tau, name: str):
    """Series of the profile s(tau) for a series tau."""
    if name == "cosine":
        return _c(-0.5 * _sincos(math.pi * tau)[1], 0.5)
    if name == "scurve":
        t2 = _mul(tau, tau)
        return _mul(_mul(t2, tau), _c(6.0 * t2 - 15.0 * tau, 10.0))
    return tau


def _shape_values(tau: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and ds/dtau on plain arrays."""
    if name == "cosine":
        return (1 - np.cos(np.pi * tau)) / 2, np.pi / 2 * np.sin(np.pi * tau)
    if name == "scurve":
        return tau**3 * (10 - 15 * tau + 6 * tau**2), 30 * tau**2 * (1 - tau) ** 2
    return tau, np.ones_like(tau)


# ----------------------------------------------------------------------------- the gimbal chain
@dataclass(frozen=True)
class GimbalChain:
    """The numbers of a planetary arm with a yaw-roll-pitch gimbal, from a model's frames."""

    radius: float                 # head to planetary axis, m
    g0: float                     # |gravity|, m/s^2
    axis: np.ndarray              # planetary axis (joint 1), base frame
    L: np.ndarray                 # level frame at q1 = 0, columns x_L, y_L, z_L in the base frame
    F: np.ndarray                 # [w1, w2, s w3]
    s: float
    C: np.ndarray                 # cabin frame -> head frame: H = R_04 C (rotation part)
    omega_max: float              # the arm's speed limit, rad/s (qd_max and rated_speed / r)
    omega_limit: str              # which limit it is


def _chain(model: RobotModel, q) -> list[np.ndarray]:
    """4x4 transforms of the frames before each joint's rotation, and of the last link
    (:func:`~sdt_sym.model.kinematics.chain_frames`' joint frames and its last link frame)."""
    frames = chain_frames(model, q)
    return [jf for jf, _ in frames] + [frames[-1][1]]


def gimbal_chain(model: RobotModel) -> GimbalChain:
    """Check the model is a planetary arm with a yaw-roll-pitch gimbal and a ``pilot_head``
    point at its centre, and read its numbers; :class:`CabinError` (one line) otherwise."""
    def refuse(why: str):
        raise CabinError([f"{_short(model.name)}: not a planetary arm with a yaw-roll-pitch gimbal (the SDT's "
                          f"structure): {why}"])

    if model.n != 4 or any(not j.type.rotates or j.type.lead != 0.0 for j in model.joints):
        refuse(f"{model.n} joints ({', '.join(model.kinds)}); four revolute joints are needed")
    head = next((p for p in model.points if p.name == "pilot_head"), None)
    if head is None:
        refuse("no [[point]] 'pilot_head'")
    gvec = np.asarray(model.gravity, dtype=float)
    g0 = float(np.linalg.norm(gvec))
    if not g0 > 0:
        refuse("gravity is zero: the G level needs it")
    frames = _chain(model, [0.0] * 4)
    axes = [f[:3, 2] for f in frames[:4]]
    origins = [f[:3, 3] for f in frames[:4]]
    u0, w1, w2, w3 = axes
    down = gvec / g0
    if np.linalg.norm(np.cross(u0, down)) > 1e-9:
        refuse("joint 1 does not turn about the vertical (its axis is not parallel to gravity)")
    if np.linalg.norm(np.cross(w1, u0)) > 1e-9:
        refuse("joint 2 (yaw) is not parallel to joint 1")
    if abs(w1 @ w2) > 1e-9 or abs(w2 @ w3) > 1e-9:
        refuse("the gimbal axes (joints 2, 3, 4) are not each perpendicular to the next")
    if abs(w1 @ w3) > 1e-9:
        refuse("the gimbals are in lock at q = 0 (joint 4 parallel to joint 2)")
    if head.link != model.joints[-1].name:
        refuse(f"pilot_head is on link '{_short(head.link)}', not on the last link (the cabin)")
    link = frames[4]
    p = (link @ np.append(np.asarray(head.position, dtype=float), 1.0))[:3]
    for w, o, name in ((w1, origins[1], "yaw"), (w2, origins[2], "roll"), (w3, origins[3], "pitch")):
        if np.linalg.norm(np.cross(p - o, w)) > 1e-9:
            refuse(f"pilot_head is not on the {name} axis (the head must be at the gimbal centre)")
    r = p - origins[0]
    r = r - (r @ u0) * u0
    radius = float(np.linalg.norm(r))
    if radius < 1e-6:
        refuse("pilot_head is on the planetary axis (no arm radius)")
    x = np.cross(u0, r / radius)
    L = np.column_stack([x, np.cross(down, x), down])
    s = float(np.sign(np.linalg.det(np.column_stack([w1, w2, w3]))))
    F = np.column_stack([w1, w2, s * w3])
    C = link[:3, :3].T @ L
    j1 = model.joints[0]
    limits = [(j1.qd_max, "the arm's qd_max")]
    if j1.actuator is not None and j1.actuator.rated_speed:
        limits.append((j1.actuator.rated_speed / j1.actuator.gear_ratio, "the motor's rated speed / gear ratio"))
    limits = [(v, w) for v, w in limits if v is not None and math.isfinite(v)]
    om, which = min(limits) if limits else (math.inf, "no limit")
    return GimbalChain(radius, g0, u0, L, F, s, C, float(om), which)


def _rzyx(att):
    """Series of the 3x3 entries of Rz(psi) Ry(theta) Rx(phi), att = (roll, pitch, heading) series."""
    (sf, cf), (st, ct), (sp, cp) = (_sincos(a) for a in att)
    m = _mul
    return [[m(cp, ct), m(m(cp, st), sf) - m(sp, cf), m(m(cp, st), cf) + m(sp, sf)],
            [m(sp, ct), m(m(sp, st), sf) + m(cp, cf), m(m(sp, st), cf) - m(cp, sf)],
            [-st, m(ct, sf), m(ct, cf)]]


def solve_gimbals(chain: GimbalChain, att, branch: int = 1):
    """Gimbal angles (q2, q3, q4) as series, and |cos q3| (values), for attitude series
    ``att`` = (roll, pitch, heading) [rad], on branch 1 or 2 (module docstring)."""
    R = _rzyx(att)
    P = chain.F.T @ chain.L
    n = min(len(a) for a in att)
    X = [[sum(P[i, j] * R[j][k][:n] * P[l, k] for j in range(3) for k in range(3)) for l in range(3)]
         for i in range(3)]
    b = 1.0 if branch == 1 else -1.0
    cb = _sqrt(_mul(X[0][0], X[0][0]) + _mul(X[0][1], X[0][1]))
    q3 = _atan2(X[0][2], b * cb)
    q2 = _atan2(-b * X[1][2], b * X[2][2])
    q4 = chain.s * _atan2(-b * X[0][1], b * X[0][0])
    return (q2, q3, q4), np.abs(cb[0])


def forward_attitude(model: RobotModel, chain: GimbalChain, q: np.ndarray) -> np.ndarray:
    """Head frame relative to the level frame L, (K, 3, 3), by an independent numpy forward
    kinematics of the model's DH frames: ``L^T Rot(u0, q1)^T R_04(q) C``."""
    q = np.atleast_2d(q)
    K = len(q)
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    for (pre, post), i in zip(link_transforms(model), range(4)):
        c, s = np.cos(q[:, i]), np.sin(q[:, i])
        Z = np.zeros((K, 3, 3))
        Z[:, 0, 0], Z[:, 0, 1], Z[:, 1, 0], Z[:, 1, 1], Z[:, 2, 2] = c, -s, s, c, 1.0
        R = R @ pre[:3, :3] @ Z @ post[:3, :3]
    u = chain.axis
    c, s = np.cos(q[:, 0]), np.sin(q[:, 0])
    ux = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    Rot = np.eye(3) + s[:, None, None] * ux + (1 - c)[:, None, None] * (ux @ ux)   # Rodrigues
    return chain.L.T @ np.transpose(Rot, (0, 2, 1)) @ R @ chain.C


def attitude_matrix(att: np.ndarray) -> np.ndarray:
    """Rz(psi) Ry(theta) Rx(phi), (K, 3, 3), for att (K, 3) = roll, pitch, heading."""
    series = [np.asarray(att)[None, :, i] for i in range(3)]
    R = _rzyx(series)
    return np.stack([np.stack([R[i][j][0] for j in range(3)], -1) for i in range(3)], -2)


# ----------------------------------------------------------------------------- planning
@dataclass
class _Seg:
    index: int
    name: str
    kind: str
    t0: float
    T: float
    profile: str
    g: tuple[float, float]
    omega: tuple[float, float]
    by_omega: bool                 # the profile shapes the arm rate (an end at 1 G)
    att: tuple[tuple[float, float], ...]      # (start, end) of roll, pitch, heading
    q1: float = 0.0                # arm angle at t0
    warp: object = None            # a timing: real time t -> nominal time s, sdot, sddot, sdddot (None: s = t)
    r0: float | None = None        # real time the segment starts at (None: t0)
    r1: float | None = None        # and ends at (None: t0 + T)

    @property
    def start(self) -> float:
        return self.t0 if self.r0 is None else self.r0

    @property
    def stop(self) -> float:
        return self.t0 + self.T if self.r1 is None else self.r1

    def nominal(self, t):
        """The nominal time at real times t (the plan's own time without a warp)."""
        return np.asarray(t, dtype=float) if self.warp is None else self.warp(np.asarray(t, dtype=float))[0]

    def tau(self, t):
        """The series of (s(t) - t0) / T in real time t: [tau, sdot / T, sddot / (2 T), sdddot / (6 T)]."""
        tau = np.zeros((_ORDER + 1,) + np.shape(t))
        if self.T == math.inf:
            return tau
        if self.warp is None:
            tau[0] = np.clip((np.asarray(t) - self.t0) / self.T, 0.0, 1.0)
            tau[1] = 1.0 / self.T
            return tau
        s, sd, sdd, sddd = self.warp(np.asarray(t, dtype=float))
        tau[0] = np.clip((s - self.t0) / self.T, 0.0, 1.0)
        for k, (d, f) in enumerate(((sd, 1.0), (sdd, 2.0), (sddd, 6.0))[:_ORDER], start=1):
            tau[k] = d / (f * self.T)
        return tau

    def s(self, t):
        if self.kind == "hold" or self.T == math.inf:
            return np.zeros((_ORDER + 1,) + np.shape(t))
        return _shape(self.tau(t), self.profile)


@dataclass(frozen=True)
class CabinTrajectory(Trajectory):
    """A planned cabin program: the joint trajectory and what was commanded (module docstring)."""

    segments: list[tuple[int, str, float, float, str]] = field(default_factory=list)
    attitude: np.ndarray = field(default=None)
    g_command: np.ndarray = field(default=None)
    g_level: np.ndarray = field(default=None)
    branch: int = 1
    gimbal_lock: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)
    fk_error: float = 0.0
    radius: float = 0.0


def _omega_of_g(chain: GimbalChain, g: float) -> float:
    return math.sqrt(chain.g0 * math.sqrt(max(g * g - 1.0, 0.0)) / chain.radius)


def _g_of_omega(chain: GimbalChain, w):
    return np.sqrt(1.0 + (w * w * chain.radius / chain.g0) ** 2)


def _onset_time(chain: GimbalChain, seg: _Seg, onset: float) -> float:
    """The shortest duration whose peak dG_c/dt is ``onset``."""
    (ga, gb), (wa, wb) = seg.g, seg.omega
    if not seg.by_omega:
        return PROFILES[seg.profile] * abs(gb - ga) / onset
    tau = np.linspace(0.0, 1.0, 4001)
    sv, ds = _shape_values(tau, seg.profile)
    w = wa + (wb - wa) * sv
    dg_dw = 2 * w * (chain.radius / chain.g0) ** 2 * w**2 / _g_of_omega(chain, w)
    return float(np.max(np.abs(dg_dw * (wb - wa) * ds))) / onset


def arm_rate_series(chain: GimbalChain, seg: _Seg, t):
    """Arm-rate series over t."""
    shape = np.shape(t)
    (ga, gb), (wa, wb) = seg.g, seg.omega
    if seg.by_omega or ga == gb:
        return _c((wb - wa) * seg.s(t), wa) if wb != wa else _const(wa, shape)
    G = _c((gb - ga) * seg.s(t), ga)
    return _sqrt(chain.g0 / chain.radius * _sqrt(_c(_mul(G, G), -1.0)))


def attitude_series(chain: GimbalChain, seg: _Seg, t, w=None):
    """(roll, pitch, heading) series (order 2) over t."""
    s = seg.s(t)[:3]
    (ra, rb), (pa, pb), (ha, hb) = seg.att
    heading = _c((hb - ha) * s, ha)
    if seg.kind != "coordinated":
        return _c((rb - ra) * s, ra), _c((pb - pa) * s, pa), heading
    w = arm_rate_series(chain, seg, t) if w is None else w
    alpha = _deriv(w)
    w2 = _mul(w, w)[:3]
    dx, dy, dz = -chain.radius * alpha, chain.radius * w2, _const(chain.g0, np.shape(t), 2)
    sh, ch = _sincos(heading)
    ex, ey = _mul(ch, dx) + _mul(sh, dy), _mul(ch, dy) - _mul(sh, dx)
    pitch = _atan2(ex, dz)
    roll = -_atan2(ey, _sqrt(_mul(ex, ex) + _mul(dz, dz)))
    return roll, pitch, heading


def integrate(f, edges: np.ndarray, scale: float, rtol: float = QUAD_RTOL, rounds: int = QUAD_ROUNDS) -> np.ndarray:
    """The integrals of ``f`` over the intervals ``[edges[i], edges[i + 1]]`` (sorted edges), (len - 1,).

    Adaptive composite Gauss-Kronrod: every interval gets the 15-point Kronrod rule, and each
    interval whose Kronrod-Gauss difference (the error of the 7-point Gauss rule, a bound far
    above the Kronrod rule's own) is over ``rtol * scale * length`` is halved and done again, up
    to ``rounds`` times; ``scale`` is the size of ``f`` (its peak), so each integral is within
    ``rtol`` of ``scale`` times its length, however small the interval or ``f`` on it.  ``f``
    maps an array of times to the rate there, elementwise.  Raises ``RuntimeError`` if the error
    is not met (a rate that is not smooth; none of the planner's), the work bounded by
    ``rounds`` and by a cap on the intervals."""
    edges = np.asarray(edges, dtype=float)
    n = len(edges) - 1
    out = np.zeros(max(n, 0), dtype=np.longdouble)
    a, b, owner = edges[:-1], edges[1:], np.arange(max(n, 0))
    density = rtol * abs(float(scale))
    for _ in range(rounds + 1):
        if not len(a):
            break
        mid, half = (a + b) / 2, (b - a) / 2
        fx = f((mid[:, None] + half[:, None] * _GK_X[None, :]).ravel()).reshape(len(a), len(_GK_X))
        kron, gauss = half * (fx @ _GK_WK), half * (fx @ _GK_WG)
        done = np.abs(kron - gauss) <= density * (b - a)
        np.add.at(out, owner[done], kron[done].astype(np.longdouble))
        a, b, owner = a[~done], b[~done], owner[~done]
        if len(a) > max(n, 1 << 16):
            break
        m = (a + b) / 2
        a, b, owner = np.concatenate([a, m]), np.concatenate([m, b]), np.concatenate([owner, owner])
    if len(a):
        raise RuntimeError(f"adaptive quadrature: {len(a)} intervals still over the error bound {rtol:g} x "
                           f"{scale:.3g} after halving (from t = {a.min():.6g} s)")
    return out.astype(float)


def _arm_rate(chain: GimbalChain, seg: _Seg):
    """The arm's rate over an array of times of one segment: the value of :func:`arm_rate_series`'s series,
    on plain arrays (the quadrature's nodes need no derivatives)."""
    (ga, gb), (wa, wb) = seg.g, seg.omega

    def rate(t):
        if seg.T == math.inf or seg.kind == "hold":
            sv = np.zeros(np.shape(t))
        else:
            sv = _shape_values(np.clip((seg.nominal(t) - seg.t0) / seg.T, 0.0, 1.0), seg.profile)[0]
        if seg.by_omega or ga == gb:
            return wa + (wb - wa) * sv
        G = ga + (gb - ga) * sv
        return np.sqrt(chain.g0 / chain.radius * np.sqrt(G * G - 1.0))
    return rate


def _q1(chain: GimbalChain, seg: _Seg, t: np.ndarray, start=None) -> tuple[np.ndarray, np.longdouble]:
    """Arm angle at the sorted times t of one segment, the integral of its rate from ``start`` =
    (time, angle) (default: the segment's start, ``seg.q1``), and the angle at the last time.

    A constant rate is integrated in closed form; any other by :func:`integrate` over the
    intervals between consecutive times, summed in extended precision: the angle at the
    segment's end, when ``t`` includes it, is the same sum as the samples before it."""
    t0, q0 = (seg.start, seg.q1) if start is None else start
    t = np.asarray(t, dtype=float)
    if seg.omega[0] == seg.omega[1]:
        q = np.longdouble(q0) + np.longdouble(seg.omega[0]) * (t.astype(np.longdouble) - np.longdouble(t0))
    else:
        rate = integrate(_arm_rate(chain, seg), np.concatenate([[t0], t]), max(map(abs, seg.omega)))
        q = np.longdouble(q0) + np.cumsum(rate.astype(np.longdouble))
    return q.astype(float), (q[-1] if len(q) else np.longdouble(q0))


def _where(index: int, name: str) -> str:
    """A segment as a message names it: its 1-based position, and its name if it has one."""
    return f"segment {index + 1}" + ("" if name == f"segment {index + 1}" else f" '{_short(name)}'")


def plan_segments(chain: GimbalChain, program: CabinProgram, stretch) -> list[_Seg]:
    src = program.source or program.name
    errs = []
    gmax = float(_g_of_omega(chain, chain.omega_max)) if math.isfinite(chain.omega_max) else math.inf

    def check_g(g: float, where: str) -> None:
        if g > gmax * (1 + 1e-12):
            errs.append(f"{src}: {where}: g: {g:g} G is above the {gmax:.4g} G the arm gives at {chain.omega_limit} "
                        f"({chain.omega_max:.4g} rad/s, arm radius {chain.radius:.4g} m)")

    stretch = dict(stretch or {})
    for key, f in stretch.items():
        if not (isinstance(key, int) and 0 <= key < len(program.segments)):
            errs.append(f"{src}: stretch: no segment {key!r} (0 to {len(program.segments) - 1})")
        elif isinstance(f, bool) or not isinstance(f, (int, float)) or not (1.0 <= f <= 1e3):
            errs.append(f"{src}: stretch: segment {key}: the factor must be a number from 1 to 1000, not {f!r}")
    check_g(program.start_g, "start")
    g, att, t = program.start_g, list(program.start_attitude), 0.0
    segs = []
    for i, cs in enumerate(program.segments):
        where = _where(i, cs.name)
        gb = g if cs.g is None else cs.g
        check_g(gb, where)
        wa, wb = _omega_of_g(chain, g), _omega_of_g(chain, gb)
        by_omega = gb != g and min(g, gb) == 1.0
        end = [att[0] if cs.roll is None else cs.roll, att[1] if cs.pitch is None else cs.pitch,
               att[2] if cs.heading is None else cs.heading]
        seg = _Seg(i, cs.name, cs.kind, t, 1.0, cs.profile, (g, gb), (wa, wb), by_omega,
                   tuple(zip(att, end)))
        T = cs.duration or 0.0
        if cs.onset is not None and gb != g:
            T = max(T, _onset_time(chain, seg, cs.onset))
        if T <= 0:
            errs.append(f"{src}: {where}: duration: needed, the segment changes no G level an onset rate could time")
            T = 1.0
        f = stretch.get(i, 1.0)
        seg.T = T * (float(f) if isinstance(f, (int, float)) and not isinstance(f, bool) else 1.0)
        if cs.kind == "coordinated":
            te = np.array([t + seg.T])
            r, p, _ = attitude_series(chain, seg, te)
            end[0], end[1] = float(r[0, 0]), float(p[0, 0])
            seg.att = tuple(zip(att, end))
        segs.append(seg)
        g, att, t = gb, end, t + seg.T
    if errs:
        raise CabinError(errs)
    last = segs[-1]
    tail = _Seg(len(segs), "end", "hold", t, math.inf, "cosine", (g, g), (last.omega[1],) * 2, False,
                tuple((a, a) for a in att))
    return segs + [tail]


_JOINT_FIELD = ("g", "heading", "roll", "pitch")     # the program's field that moves each joint


def _continuity(chain: GimbalChain, segs: list[_Seg], src: str, start: tuple[float, float, float],
                branch: int = 1, joint_names=("1", "2", "3", "4"), lock_margin: float = LOCK_MARGIN) -> None:
    """Attitude, its rate, the arm rate and every gimbal joint's angle and rate continuous at
    every segment boundary; a first coordinated segment starting from the program's start
    attitude.  (The arm angle's continuity is :func:`_arm_continuity`'s, once it is integrated.)"""
    errs = []
    first = segs[0]
    if first.kind == "coordinated":
        x = attitude_series(chain, first, np.array([0.0]))
        for name, v, want in zip(("roll", "pitch"), x, start):
            if abs(v[0, 0] - want) > 1e-9:
                errs.append(f"{src}: start: {name}: is {math.degrees(want):.6g} deg, but the coordinated "
                            f"{_where(first.index, first.name)} starts at {math.degrees(v[0, 0]):.6g} deg "
                            "(set start's roll and pitch to it, or start with a ramp)")
    for a, b in zip(segs[:-1], segs[1:]):
        te = np.array([b.t0])
        wa, wb = arm_rate_series(chain, a, te), arm_rate_series(chain, b, te)
        xa, xb = attitude_series(chain, a, te, wa), attitude_series(chain, b, te, wb)
        where = _where(b.index, b.name) if b.T != math.inf else f"{_where(a.index, a.name)} (its end)"
        here = len(errs)
        for name, u, v in zip(("roll", "pitch", "heading"), xa, xb):
            for k, what in ((0, ""), (1, " rate")):
                if abs(u[k, 0] - v[k, 0]) > 1e-9 * (1 + abs(u[k, 0])):
                    unit = "deg" if k == 0 else "deg/s"
                    hint = (" (ramp the attitude to it first)" if k == 0 else
                            " (a coordinated G ramp needs profile \"scurve\", whose onset rate and its rate "
                            "start and end at 0)")
                    errs.append(f"{src}: {where}: {name}: the commanded {name}{what} jumps from "
                                f"{math.degrees(u[k, 0]):.6g} to {math.degrees(v[k, 0]):.6g} {unit} at "
                                f"t = {b.t0:.6g} s{hint}")
        if abs(wa[0, 0] - wb[0, 0]) > 1e-9 * (1 + abs(wa[0, 0])):
            errs.append(f"{src}: {where}: g: the arm rate jumps at t = {b.t0:.6g} s")
        if len(errs) > here:
            continue
        # the gimbal joints: a continuous attitude gives continuous angles and rates on one branch
        # (angles compared modulo a turn, as the planner unwraps them), except near lock
        (ga, cb), (gb, _) = solve_gimbals(chain, xa, branch), solve_gimbals(chain, xb, branch)
        if cb[0] < math.sin(lock_margin):
            continue
        for j, (u, v) in enumerate(zip(ga, gb), start=1):
            dq = (u[0, 0] - v[0, 0] + math.pi) % (2 * math.pi) - math.pi
            for k, d, unit in ((0, dq, "rad"), (1, u[1, 0] - v[1, 0], "rad/s")):
                if abs(d) > 1e-9 * (1 + abs(u[k, 0])):
                    errs.append(f"{src}: {where}: {_JOINT_FIELD[j]}: joint '{joint_names[j]}' "
                                f"{'q' if k == 0 else 'qd'} jumps from {u[k, 0]:.9g} to {v[k, 0]:.9g} {unit} at "
                                f"t = {b.t0:.6g} s")
    if errs:
        raise CabinError(errs)


def _arm_angles(chain: GimbalChain, segs: list[_Seg], t: np.ndarray, which: np.ndarray) -> np.ndarray:
    """The arm angle at every sample: segment by segment the integral of its rate (:func:`_q1`),
    each segment starting (``seg.q1``, set here) at the previous one's end value of the same sum."""
    q1 = np.empty(len(t))
    carry = np.longdouble(0.0)
    for k, seg in enumerate(segs):
        seg.q1 = float(carry)
        at = (seg.start, carry)
        idx = np.nonzero(which == k)[0]
        for c0 in range(0, len(idx), CHUNK):
            ii = idx[c0:c0 + CHUNK]
            q1[ii], last = _q1(chain, seg, t[ii], at)
            at = (float(t[ii[-1]]), last)
        if seg.T != math.inf:
            carry = _q1(chain, seg, np.array([seg.stop]), at)[1]
    return q1


def _arm_continuity(chain: GimbalChain, segs: list[_Seg], src: str, joint_name: str = "1") -> None:
    """The arm angle each segment starts at (the sum over the samples before it) against one
    adaptive integral of the previous segment's rate over its whole duration: a step between
    them would be a jump of the arm within one sample."""
    errs = []
    for a, b in zip(segs[:-1], segs[1:]):
        if a.omega[0] == a.omega[1]:
            whole = np.longdouble(a.q1) + np.longdouble(a.omega[0]) * (np.longdouble(a.stop) - np.longdouble(a.start))
        else:
            whole = np.longdouble(a.q1) + np.longdouble(integrate(_arm_rate(chain, a), np.array([a.start, b.start]),
                                                                max(map(abs, a.omega)))[0])
        if abs(float(whole) - b.q1) > 1e-9 * (1 + abs(b.q1)):
            where = _where(b.index, b.name) if b.T != math.inf else f"{_where(a.index, a.name)} (its end)"
            errs.append(f"{src}: {where}: g: joint '{joint_name}' q jumps from {float(whole):.9g} to {b.q1:.9g} rad "
                        f"at t = {b.start:.6g} s")
    if errs:
        raise CabinError(errs)


def plan_cabin(model: RobotModel, program: CabinProgram, dynamics=None, stretch=None,
               lock_margin: float = LOCK_MARGIN, timing=None) -> CabinTrajectory:
    """Joint trajectory of a cabin program on a planetary arm with a yaw-roll-pitch gimbal.

    ``dynamics`` is accepted for the feasibility checks built on this planner and not
    used here.  Raises :class:`CabinError` (one line per problem naming the file, the
    segment and the field) for a model of another structure, a G level the arm cannot
    give, a stretch that is not one, a jump at a segment boundary, a run over the sample
    budget or a joint outside its ``q_limits``; gimbal lock is reported, not raised.

    ``timing``: a warp of the program's nominal time s onto real time t (an object with
    ``at3(t)`` giving s, sdot, sddot, sdddot at real times t, ``duration`` and ``time_of(s)``,
    as :class:`sdt_sym.control.timing.SmoothTiming`); the path (G level and attitude as functions
    of s) is kept and its Taylor series are composed with s(t): the series of a segment's
    (s - t0) / T is [(s - t0) / T, sdot / T, sddot / (2 T), sdddot / (6 T)], so the arm rate
    omega(s(t)), the coordinated tilt (its tangential part d omega / dt) and the gimbal angles,
    rates and accelerations follow exactly, and the arm angle is the integral of omega(s(t)) in
    real time.  The segments' times are then real times.
    """
    chain = gimbal_chain(model)
    src = program.source or program.name
    segs = plan_segments(chain, program, stretch)
    _continuity(chain, segs, src, program.start_attitude, program.branch, model.joint_names, lock_margin)
    end = segs[-1].t0
    if timing is not None:
        warp = timing.at3
        for seg in segs:
            seg.warp = warp
            seg.r0 = float(timing.time_of(seg.t0)) if seg.t0 > 0 else 0.0
        for a, b in zip(segs[:-1], segs[1:]):
            a.r1 = b.r0
        end = segs[-1].r0
    T = program.interpolation_period
    if not (end / T + 1) * model.n <= MAX_JOINT_SAMPLES:
        raise CabinError([f"{src}: interpolation_period: the program lasts {end:.6g} s, {end / T + 1:.3g} samples "
                          f"at {T:g} s for {model.n} joints; at most {MAX_JOINT_SAMPLES:.3g} joint samples are "
                          "allowed: shorten the program or lengthen the period"])
    K = int(math.ceil(end / T - 1e-9)) + 1
    t = np.arange(K) * T
    q, qd, qdd = (np.empty((K, 4)) for _ in range(3))
    att, gc, gl, cosb = np.empty((K, 3)), np.empty(K), np.empty(K), np.empty(K)
    starts = np.array([s.start for s in segs])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(segs) - 1)
    q[:, 0] = _arm_angles(chain, segs, t, which)
    _arm_continuity(chain, segs, src, model.joint_names[0])
    with np.errstate(all="ignore"):
        for k, seg in enumerate(segs):
            idx = np.nonzero(which == k)[0]
            for c0 in range(0, len(idx), CHUNK):
                ii = idx[c0:c0 + CHUNK]
                tt = t[ii]
                w = arm_rate_series(chain, seg, tt)
                a = attitude_series(chain, seg, tt, w)
                (q2, q3, q4), cb = solve_gimbals(chain, a, program.branch)
                qd[ii, 0], qdd[ii, 0] = w[0], w[1]
                for j, x in enumerate((q2, q3, q4), start=1):
                    q[ii, j], qd[ii, j], qdd[ii, j] = x[0], x[1], 2 * x[2]
                att[ii] = np.column_stack([x[0] for x in a])
                gc[ii] = _g_of_omega(chain, w[0])
                gl[ii] = np.sqrt(gc[ii] ** 2 + (w[1] * chain.radius / chain.g0) ** 2)
                cosb[ii] = cb
    for j in range(1, 4):
        q[:, j] = np.unwrap(q[:, j])
    locked = cosb < math.sin(lock_margin)
    events = []
    for i in np.nonzero(locked & ~np.concatenate([[False], locked[:-1]]))[0]:
        events.append((float(t[i]), tuple(float(x) for x in att[i])))
    fine = ~locked
    err = 0.0
    for c0 in range(0, K, CHUNK):
        sl = slice(c0, c0 + CHUNK)
        ok = fine[sl]
        if ok.any():
            d = np.abs(forward_attitude(model, chain, q[sl][ok]) - attitude_matrix(att[sl][ok]))
            e = d.reshape(len(d), -1).max(axis=1)
            err = max(err, float(e.max()))
            if not e.max() <= FK_TOLERANCE:
                bad = np.nonzero(ok)[0][int(np.argmax(e))] + c0
                raise RuntimeError(f"{src}: inverse kinematics: forward kinematics misses the commanded attitude by "
                                   f"{e.max():.3g} at t = {t[bad]:.6g} s (tolerance {FK_TOLERANCE:g})")
    problems = []
    for j, joint in enumerate(model.joints):
        lo, hi = joint.q_limits
        out = np.nonzero(fine & ((q[:, j] < lo) | (q[:, j] > hi)))[0]
        if out.size:
            i = out[0]
            seg = segs[which[i]]
            field_ = {0: "g", 1: "heading", 2: "roll", 3: "pitch"}[j]
            problems.append(f"{src}: {_where(seg.index, seg.name)}: {field_}: unreachable attitude: "
                            f"joint '{joint.name}' would need q = {q[i, j]:.6g} rad at t = {t[i]:.6g} s, outside "
                            f"its q_limits [{lo}, {hi}]")
    if problems:
        raise CabinError(problems)
    listed = tuple((s.index, s.name, s.start, s.stop, s.kind) for s in segs[:-1])
    return CabinTrajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=model.joint_names, period=T, motion=program.name,
                           scenario=CABIN_SCENARIO,
                           segment_times=tuple(tuple((s[2], s[3]) for s in listed) for _ in range(model.n)),
                           segments=list(listed), attitude=att, g_command=gc, g_level=gl, branch=program.branch,
                           gimbal_lock=events, fk_error=err, radius=chain.radius)
