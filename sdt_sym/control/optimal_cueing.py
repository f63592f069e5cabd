"""Optimal motion cueing for the SDT: the joint trajectory whose perceived motion is nearest a flight's.

    from sdt_sym.control.optimal_cueing import optimal_cue, mpc_cue, CueOptions, CueWeights, perception_error
    res = optimal_cue(model, dynamics, flight, CueOptions())     # the whole profile at once
    res = mpc_cue(model, dynamics, flight, CueOptions())         # receding horizon, one solve per period
    # flight: a sdt_sym.model.flight.Flight (t (N,) s, f_H (N, 3) specific force in the head frame H in g,
    #   (0, 0, -1) at rest, omega_H (N, 3) roll, pitch, yaw rates about x, y, z of H in rad/s)
    # res: OptimalCueResult, a sdt_sym.control.cueing.CueResult: .traj (CabinTrajectory from t = -prerun
    #   at options.sample: q, qd, qdd, the attitude of H in the arm's level frame, G command and level; the
    #   pre-run from the boarding pose at rest, the flight from t = 0, then a run-out to rest), .notes (one
    #   line each), .plan (the solver's grid: t, states, jerks), .stats (status, iterations, seconds; MPC:
    #   step_seconds, the solve time of every period)

docs/cueing.md documents the problem, the options and the weights.

The perception model is :mod:`sdt_sym.control.perception`'s (docs/perception.md): per head axis the
canal filter ``tau_i s / (tau_i s + 1) * tau_a s / (tau_a s + 1)`` (two first-order low-pass states
per axis by partial fractions), unity otoliths, and the perceived-vertical observer
``dv/dt = -w_p x v + (-f - v) / tau_t``.  Inside the optimiser it is discretised exactly as
:func:`~sdt_sym.control.perception.perceive` discretises it on the same samples (first-order hold
of each low-pass section, the exact rotation of the step's mean perceived rate and the relaxation
``exp(-h / tau_t)`` of the observer): :func:`perception_step` is that recursion in CasADi, and the
tests check it against ``perceive`` to round-off.

The SDT's cues at the head, as CasADi expressions of the joint state (:class:`CueFunctions`): the
head point's acceleration from the model's generated ``point_pilot_head`` and its inverse dynamics
from the generated ``inverse_dynamics`` (the serialized CasADi functions of the generated folder,
``<name>_functions.casadi``, loaded through :class:`sdt_sym.runtime.loader.CasadiFunctions`, not
re-derived), and the head frame's rotation ``R_H = R_cabin(q) A`` (A the point's ``axes``), which
the generated API has no function for: it comes from :meth:`sdt_sym.codegen.trace.Trace.frames`,
the same chain traced in SX.  ``f_H = R_H^T (a - gravity) / g0``, ``omega_H = R_H^T sum qd_i z_i``
as :func:`sdt_sym.control.cues.pilot_cues` computes them numerically.

The optimal control problem, on a grid of nodes ``t_k`` (step ``options.step``):

* state per node: q, qd, qdd (the joints) and the nine perception states (six canal low-pass
  states, the perceived vertical v); control: the joints' jerk, constant over each interval, so
  q is a cubic between nodes and the joints' recursion is exact; the perception states follow
  :func:`perception_step` (direct multiple shooting: every node's state is a variable and each
  interval's recursion an equality constraint);
* cost: the mean over the nodes (trapezoid weights) of the weighted squares of the differences
  between the SDT's and the flight's perceived angular velocity (per axis, over the axis' rotation
  threshold), perceived vertical (unit vectors, over the tilt threshold) and specific force (the
  otoliths', over ``CueWeights.force_scale``), plus a small weight on the jerk (:class:`CueWeights`);
* constraints at every node: joint speed within qd_max and the motor's rated speed / r, joint
  acceleration within qdd_max, the joint-angle limits, the motor torque of eq. (2)
  ``tau_m = J_m r qdd + tau(q, qd, qdd) / r + B r qd`` within the rated torque (tau of the generated
  inverse dynamics), each reduced by ``options.margin`` (room for the closed loop's PD and for the
  torque between nodes), and the gimbal-lock distance ``cos q3 >= sin(lock_margin)``, q3 the middle
  gimbal (:mod:`sdt_sym.control.cabin`), cos q3 = (w_yaw x w_roll) . w_pitch of the joint axes: signed,
  so that the gimbals stay on one branch and cannot cross lock between nodes;
* a pre-run before the flight (``options.prerun`` s at ``options.prerun_step``, t from -prerun to 0),
  as centrifuge-based disorientation trainers run one: it starts at the boarding pose
  (:func:`boarding_pose`, every joint at 0) at rest, the perception states adapted to it (canals 0,
  v = -f, as ``perceive`` starts), and the perception model runs through it, so the flight's t = 0
  state (the arm may already turn) and its perception state are whatever the pre-run leaves; its
  cost is the flight's perception cost against the flight's first sample held, weighted
  ``CueWeights.prerun``; every joint, motor, torque and lock constraint holds in it, and the
  perceived angular velocity stays within :data:`PRERUN_SHARE` of the rotation threshold per head
  axis at its nodes and at sub-steps of at most :data:`PRERUN_SUBSTEP` s within its intervals
  (where its perception recursion runs too, :func:`_substeps`); with ``prerun = 0`` the flight
  starts at rest at angles the optimiser chooses, the perception adapted to them; after the flight a
  run-out (``options.runout``, perception unweighted, a weight on the joints' speed) that ends at rest.

IPOPT solves it, with the exact Hessian of the expanded SX problem; the constraint Jacobians are
CasADi's derivatives of the generated functions.  :func:`mpc_cue` solves the same problem over a
receding horizon (``options.horizon``), the flight known over it (preview), once per control
period (``options.period``): its first interval is one period, the rest ``options.mpc_step``
long; each solve is warm-started from the previous one shifted by a period, with an iteration
cap, and the first period of its plan is applied (with a pre-run, the first from the state at t = 0
of the offline optimum's pre-run, planned before the run).  A solve that returns no usable plan keeps the
previous one's next period (counted as a fallback); a step with no plan left raises
:class:`CueingError`.  After the flight one offline-style solve plans the run-out to rest.

An infeasible or diverging solve raises :class:`CueingError`, one line with IPOPT's return status.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from sdt_sym.control.cueing import CueingError, CueResult
from sdt_sym.control.perception import PerceptionParameters, perceive
from sdt_sym.model.kinematics import chain_frames, link_transforms

__all__ = ["CueFunctions", "CueOptions", "CueWeights", "CueingError", "OptimalCueResult", "boarding_pose",
           "flight_reference",
           "mpc_cue", "optimal_cue", "perception_casadi", "perception_error", "perception_start", "perception_step"]

_DEG = math.pi / 180.0
#: The most nodes an offline problem may have (bounds its memory and time; coarsen ``step`` beyond it).
MAX_NODES = 4000
#: The longest flight :func:`mpc_cue` runs, in control periods.
MAX_PERIODS = 100_000
#: The longest pre-run, s (ten minutes: bounds the output's samples).
MAX_PRERUN = 600.0
#: The pre-run's perception sub-step, s: its recursion and rate bound every this long within its intervals.
PRERUN_SUBSTEP = 0.25
#: The pre-run's perceived angular velocity bound: this share of the rotation threshold per head axis.
PRERUN_SHARE = 0.9
#: The default weight of the pre-run's mean perception error against the flight's (CueWeights.prerun).
PRERUN_WEIGHT = 0.1


@dataclass(frozen=True)
class CueWeights:
    """Weights of the cost (every value finite and >= 0; the scales > 0).

    Each error is divided by a scale before it is squared, so a weight of 1 puts one just-noticeable
    difference of each channel on the same footing: ``rate`` on the perceived angular velocity over
    the perception model's ``rotation_threshold`` per axis (2 deg/s); ``tilt`` on the perceived
    vertical (the difference of the unit vectors, about the angle between them) over its
    ``tilt_threshold`` (1.66 deg); ``force`` on the specific force (what the unity otoliths sense)
    over ``force_scale`` g; ``jerk`` on the joints' jerk over 1 rad/s^3 (a regulariser that keeps
    the plan smooth); ``rest`` on the joints' speed and acceleration (over their limits) after the
    flight, in the run-out to rest; ``prerun`` on the pre-run's perception error (the same channels and
    scales, against the flight's first sample held): the pre-run's mean counts ``prerun`` times as much as
    the flight's (:data:`PRERUN_WEIGHT`)."""

    rate: float = 1.0
    tilt: float = 1.0
    force: float = 1.0
    force_scale: float = 0.1
    jerk: float = 1e-4
    rest: float = 1.0
    prerun: float = PRERUN_WEIGHT

    def __post_init__(self):
        for name in ("rate", "tilt", "force", "force_scale", "jerk", "rest", "prerun"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (
                    name == "force_scale" and v == 0):
                bound = "> 0" if name == "force_scale" else ">= 0"
                raise ValueError(f"cueing weight {name} must be a finite number {bound}, not {v!r}")


@dataclass(frozen=True)
class CueOptions:
    """The optimiser's settings (s, rad; every value finite and > 0 unless said).

    ``step``: the offline grid's node spacing (0.1 s); ``sample``: the output trajectory's sample
    spacing (1 ms, the closed loop's period); ``margin``: every limit and rating reduced by this share
    (0.1); ``lock_margin``: the least angle from gimbal lock (10 deg); ``max_iter``: IPOPT's
    iteration cap offline (300; a feasible point at the cap is kept); ``tol``: its tolerance (1e-6).
    MPC: ``horizon`` (3 s), ``period`` (the control period, 0.05 s = 20 Hz), ``mpc_step`` (the horizon's steps after the
    first period, 0.25 s), ``mpc_max_iter`` (IPOPT's cap per step, 30), ``mpc_tol`` (its tolerance per
    step, 1e-4: on a 15 s stretch of ``level_turn`` 3.7 iterations a step instead of 5.3 at 1e-6, the
    perception error the same to three digits).  Both, ``runout`` (30 s)
    after the flight at ``runout_step`` (0.5 s) brings the machine to rest (0: the plan ends with the
    flight, moving).  ``start``: the offline solve's initial guess, ``"rest"`` (the default: the
    machine at rest throughout), ``"best"`` (two solves, the lower cost kept: from rest, and the
    homotopy, the force weighted :data:`HOMOTOPY_FORCE` times from rest, then the given weights from
    its optimum; the problem is not convex) or ``"washout"`` (the classical washout's trajectory of the
    same flight, :func:`sdt_sym.control.cueing.washout`; from rest where it has none).  ``prerun``
    (120 s, in [0, :data:`MAX_PRERUN`]; 0: none) before the flight at ``prerun_step`` (2 s): the pre-run
    from the boarding pose at rest (module docstring); the trajectory then starts at t = -prerun, the
    flight at t = 0.  MPC starts from the offline optimum's pre-run (:func:`mpc_cue`)."""

    step: float = 0.1
    sample: float = 0.001
    margin: float = 0.1
    lock_margin: float = 10.0 * _DEG
    max_iter: int = 300
    tol: float = 1e-6
    horizon: float = 3.0
    period: float = 0.05
    mpc_step: float = 0.25
    mpc_max_iter: int = 30
    mpc_tol: float = 1e-4
    runout: float = 30.0
    runout_step: float = 0.5
    prerun: float = 120.0
    prerun_step: float = 2.0
    start: str = "rest"
    weights: CueWeights = field(default_factory=CueWeights)
    perception: PerceptionParameters = field(default_factory=PerceptionParameters)

    def __post_init__(self):
        for name in ("step", "sample", "lock_margin", "tol", "horizon", "period", "mpc_step", "mpc_tol", "runout_step",
                     "prerun_step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"cueing option {name} must be a finite number > 0, not {v!r}")
        if isinstance(self.margin, bool) or not (0 <= self.margin < 0.5):
            raise ValueError(f"cueing option margin must be in [0, 0.5), not {self.margin!r}")
        if self.start not in ("washout", "rest", "best"):
            raise ValueError(f"cueing option start must be 'best', 'rest' or 'washout', not {self.start!r}")
        if isinstance(self.runout, bool) or not isinstance(self.runout, (int, float)) or not (
                math.isfinite(self.runout) and self.runout >= 0):
            raise ValueError(f"cueing option runout must be a finite number >= 0, not {self.runout!r}")
        if isinstance(self.prerun, bool) or not isinstance(self.prerun, (int, float)) or not (
                math.isfinite(self.prerun) and 0 <= self.prerun <= MAX_PRERUN):
            raise ValueError(f"cueing option prerun must be a number of seconds in [0, {MAX_PRERUN:g}], "
                             f"not {self.prerun!r}")
        if not self.lock_margin < math.pi / 2:
            raise ValueError(f"cueing option lock_margin must be below 90 deg, not {self.lock_margin!r} rad")
        for name in ("max_iter", "mpc_max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"cueing option {name} must be an integer >= 1, not {v!r}")
        if self.sample > self.step or self.sample > self.period:
            raise ValueError(f"cueing option sample ({self.sample:g} s) must not exceed step and period")
        if self.period > self.horizon:
            raise ValueError(f"cueing option period ({self.period:g} s) must not exceed the horizon "
                             f"({self.horizon:g} s)")


# ----------------------------------------------------------------------------- CasADi model

class CueFunctions:
    """The SDT's cues and limits as CasADi SX functions of the joint state (module docstring).

    ``cues(q, qd, qdd) -> (f_H [g], omega_H [rad/s])``; ``motor_torque(q, qd, qdd) -> tau_m`` (eq. 2,
    motor side, N m); ``lock(q) -> cos q3`` (the middle gimbal's angle: 0 at lock, 1 at home)."""

    def __init__(self, model, dynamics):
        import casadi as ca

        from sdt_sym.codegen.trace import Trace
        from sdt_sym.control.cabin import gimbal_chain
        from sdt_sym.control.cues import STANDARD_GRAVITY, head_frame
        from sdt_sym.runtime.loader import CasadiFunctions

        gimbal_chain(model)                         # the SDT's structure, else CabinError (one line)
        self.model = model
        self.n = n = model.n
        generated = CasadiFunctions(dynamics.directory, dynamics.manifest)
        pt, axes = head_frame(model)
        point = generated.functions[f"point_{pt.name}"]
        inverse = generated.functions["inverse_dynamics"]
        q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
        frames = Trace(model).frames(q)
        # each joint's axis is fixed in its link's frame: z of the joint frame = R_link post^T e_z
        fixed_axes = [post[:3, :3].T @ np.array([0.0, 0.0, 1.0]) for _, post in link_transforms(model)]
        R = [ca.SX(ca.vertcat(*[ca.horzcat(*row) for row in Rl])) for Rl, _ in frames]
        z = [R[i] @ ca.DM(fixed_axes[i]) for i in range(n)]
        omega = sum((qd[i] * z[i] for i in range(n) if model.joints[i].type.rotates), ca.SX.zeros(3))
        link = model.joint_index(pt.link)
        RH = R[link] @ ca.DM(axes)
        gravity = np.asarray(model.gravity, dtype=float)
        g0 = float(np.linalg.norm(gravity)) or STANDARD_GRAVITY
        acc = point(q, qd, qdd)[point.name_out().index("acc")]
        f_H = RH.T @ (acc - ca.DM(gravity)) / g0
        w_H = RH.T @ omega
        self.cues = ca.Function("cues", [q, qd, qdd], [f_H, w_H], ["q", "qd", "qdd"], ["f_H", "omega_H"])
        r = np.array([j.actuator.gear_ratio for j in model.joints])
        jm = np.array([j.actuator.rotor_inertia for j in model.joints])
        b = np.array([j.actuator.viscous_friction or 0.0 for j in model.joints])
        tau = inverse(q, qd, qdd)
        tau_m = ca.DM(jm * r) * qdd + tau / ca.DM(r) + ca.DM(b * r) * qd
        self.motor_torque = ca.Function("motor_torque", [q, qd, qdd], [tau_m], ["q", "qd", "qdd"], ["tau_m"])
        # cos q3 of the middle gimbal, signed: the pitch axis' component along w_yaw x w_roll, which is
        # +-1 at q = 0 (its sign there taken as +); it is 0 at gimbal lock, so keeping it above
        # sin(lock_margin) at the nodes also keeps the gimbals on one branch (no crossing of lock between them)
        home = chain_frames(model, np.zeros(n))
        s0 = float(np.sign(np.cross(home[1][0][:3, 2], home[2][0][:3, 2]) @ home[3][0][:3, 2]))
        self.lock = ca.Function("lock", [q], [s0 * ca.dot(ca.cross(z[1], z[2]), z[3])], ["q"], ["cos_q3"])
        self.rating = np.array([j.actuator.rated_torque if j.actuator.rated_torque else math.inf
                                for j in model.joints])
        speed = []
        for j in model.joints:
            lim = [x for x in (j.qd_max, (j.actuator.rated_speed / j.actuator.gear_ratio)
                               if j.actuator.rated_speed else None) if x is not None]
            speed.append(min(lim) if lim else math.inf)
        self.speed = np.array(speed)
        self.accel = np.array([j.qdd_max if j.qdd_max is not None else math.inf for j in model.joints])
        self.q_limits = np.array([j.q_limits for j in model.joints], dtype=float)


def _lowpass_coeffs(h, tau):
    """e, 1 - e and the first-order-hold weight c1 of the step h for the low-pass of time constant tau
    (perception.py's ``_lowpass``), as CasADi or numpy expressions."""
    import casadi as ca

    r = h / tau
    e = ca.exp(-r)
    one_minus = 1 - e
    c1 = 1 - one_minus / r
    return e, one_minus, c1


def _rotation(theta):
    """exp(skew(theta)) by Rodrigues, smooth at theta = 0 (SX, 3x3)."""
    import casadi as ca

    a2 = ca.sumsqr(theta)
    a = ca.sqrt(a2 + 1e-30)
    small = a2 < 1e-8
    s = ca.if_else(small, 1 - a2 / 6 + a2 * a2 / 120, ca.sin(a) / a)
    c = ca.if_else(small, 0.5 - a2 / 24 + a2 * a2 / 720, (1 - ca.cos(a)) / a2)
    K = ca.skew(theta)
    return ca.SX.eye(3) + s * K + c * (K @ K)


def _perception_pieces(p: PerceptionParameters):
    """Per axis the canal's output weights: w_p = u + ka L_tau(u) - kb L_a(u)."""
    ka = np.array([p.adaptation / (tau - p.adaptation) for tau in p.time_constant])
    kb = np.array([tau / (tau - p.adaptation) for tau in p.time_constant])
    return ka, kb


def perception_step(params: PerceptionParameters):
    """The perception recursion over one step, CasADi: ``(s, w0, w1, f0, f1, h) -> s1`` with s the nine
    states (L_tau per axis, L_a per axis, the perceived vertical v, in g), w the head's angular velocity
    and f its specific force at the step's start and end; and ``output(s, w) -> (w_p, d)``: the perceived
    angular velocity and the unit perceived down.  Exactly perception.py's discretisation."""
    import casadi as ca

    s = ca.SX.sym("s", 9)
    w0, w1, f0, f1 = (ca.SX.sym(nm, 3) for nm in ("w0", "w1", "f0", "f1"))
    h = ca.SX.sym("h")
    ka, kb = _perception_pieces(params)
    lt, la, v = s[0:3], s[3:6], s[6:9]
    nxt = []
    for i in range(3):
        e, om, c1 = _lowpass_coeffs(h, params.time_constant[i])
        nxt.append(e * lt[i] + om * w0[i] + c1 * (w1[i] - w0[i]))
    ea, oma, c1a = _lowpass_coeffs(h, params.adaptation)
    for i in range(3):
        nxt.append(ea * la[i] + oma * w0[i] + c1a * (w1[i] - w0[i]))
    lt1, la1 = ca.vertcat(*nxt[:3]), ca.vertcat(*nxt[3:])
    wp0 = w0 + ca.DM(ka) * lt - ca.DM(kb) * la
    wp1 = w1 + ca.DM(ka) * lt1 - ca.DM(kb) * la1
    R = _rotation(-0.5 * (wp0 + wp1) * h)
    lam = 1 - ca.exp(-h / params.tilt)
    v1 = (1 - lam) * (R @ v) + lam * 0.5 * (R @ (-f0) + (-f1))
    step = ca.Function("perception_step", [s, w0, w1, f0, f1, h], [ca.vertcat(lt1, la1, v1)],
                       ["s", "w0", "w1", "f0", "f1", "h"], ["s1"])
    w = ca.SX.sym("w", 3)
    wp = w + ca.DM(ka) * lt - ca.DM(kb) * la
    output = ca.Function("perception_output", [s, w], [wp, v / ca.norm_2(v)], ["s", "w"], ["w_p", "d"])
    return step, output


def perception_start(w, f) -> np.ndarray:
    """The nine perception states adapted to a constant motion (w, f) (as ``perceive`` starts: every
    low-pass at its input, v = -f)."""
    w = np.asarray(w, dtype=float)
    return np.concatenate([w, w, -np.asarray(f, dtype=float)])


def perception_casadi(t, angular_velocity, specific_force, params: PerceptionParameters | None = None):
    """The CasADi recursion (:func:`perception_step`) along sampled cues: (perceived velocity (K, 3),
    unit perceived down (K, 3)); the same arrays as ``perceive``'s ``perceived_velocity`` and
    ``perceived_down``."""
    p = params or PerceptionParameters()
    t = np.asarray(t, dtype=float)
    w = np.asarray(angular_velocity, dtype=float)
    f = np.asarray(specific_force, dtype=float)
    step, output = perception_step(p)
    K = len(t)
    s = perception_start(w[0], f[0])
    wp, d = np.empty((K, 3)), np.empty((K, 3))
    for k in range(K):
        if k:
            s = np.asarray(step(s, w[k - 1], w[k], f[k - 1], f[k], t[k] - t[k - 1])).ravel()
        a, b = output(s, w[k])
        wp[k], d[k] = np.asarray(a).ravel(), np.asarray(b).ravel()
    return wp, d


# ----------------------------------------------------------------------------- the flight's perception

def _flight_arrays(flight):
    """t (N,), f_H (N, 3), omega_H (N, 3) of a flight (an object with those attributes), checked."""
    try:
        t, f, w = (np.asarray(getattr(flight, a), dtype=float) for a in ("t", "f_H", "omega_H"))
    except AttributeError as exc:
        raise CueingError(f"optimal cueing: the flight has no {exc.name}") from None
    if t.ndim != 1 or t.size < 2 or f.shape != (t.size, 3) or w.shape != (t.size, 3):
        raise CueingError(f"optimal cueing: the flight's t, f_H and omega_H must have shapes (N,), (N, 3), (N, 3) "
                          f"with N >= 2, not {t.shape}, {f.shape}, {w.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f)) and np.all(np.isfinite(w))):
        raise CueingError("optimal cueing: the flight holds a value that is not finite")
    if not np.all(np.diff(t) > 0):
        raise CueingError("optimal cueing: the flight's t must increase strictly")
    return t, f, w


def flight_reference(flight, params: PerceptionParameters):
    """The flight's perceived motion (``perceive`` on its own samples): t, w_p (N, 3), d (N, 3), f (N, 3)."""
    t, f, w = _flight_arrays(flight)
    try:
        per = perceive(t, w, f, params)
    except ValueError as exc:
        raise CueingError(f"optimal cueing: the flight: {exc}") from None
    return t, per.perceived_velocity, per.perceived_down, f


def _interp(t_ref, y, t):
    """Linear interpolation of the columns of y at t, held at the ends."""
    return np.column_stack([np.interp(t, t_ref, y[:, i]) for i in range(y.shape[1])])


# ----------------------------------------------------------------------------- the transcription

NX_JOINT = 3  # q, qd, qdd per joint
NS = 9        # perception states
NP = 11       # parameters per node: the flight's w_p, d, f; the weight of perception and of rest


class _Problem:
    """The multiple-shooting NLP on a grid of interval lengths ``h`` (M - 1,), the references at the M
    nodes a parameter (9 x M: w_p, d, f), built once (MPC solves it again with new bounds and
    references)."""

    def __init__(self, fns: CueFunctions, options: CueOptions, h: np.ndarray, max_iter: int, mpc: bool,
                 end_at_rest: bool = False, prerun: int = 0, board: np.ndarray | None = None):
        """``prerun``: the pre-run's intervals at the grid's start (0: none); over its nodes (0 to ``prerun``,
        the flight's t = 0 included) the perceived angular velocity stays within :data:`PRERUN_SHARE` of the
        rotation threshold per head axis; ``board``: the joint angles node 0 is fixed at (None: free but the
        arm's)."""
        import casadi as ca

        self.fns, self.options = fns, options
        n = fns.n
        self.n = n
        self.h = np.asarray(h, dtype=float)
        M = len(self.h) + 1
        self.M = M
        nx = NX_JOINT * n + NS
        self.nx = nx
        X = ca.MX.sym("X", nx, M)
        U = ca.MX.sym("U", n, M - 1)
        P = ca.MX.sym("P", NP, M)
        q, qd, a = X[0:n, :], X[n:2 * n, :], X[2 * n:3 * n, :]
        S = X[3 * n:, :]
        f_H, w_H = fns.cues.map(M)(q, qd, a)
        step, output = perception_step(options.perception)
        H = ca.DM(self.h).T
        S1 = step.map(M - 1)(S[:, :-1], w_H[:, :-1], w_H[:, 1:], f_H[:, :-1], f_H[:, 1:], H)
        self.substeps = 0
        if prerun:
            # the pre-run's longer intervals: the perception recursion in sub-steps of at most PRERUN_SUBSTEP
            # along the joints' cubic (its cues at each sub-step), the perceived rate bounded at each one
            subs = max(1, int(math.ceil(float(np.max(self.h[:prerun])) / PRERUN_SUBSTEP - 1e-9)))
            sub = _substeps(fns, step, output, subs).map(prerun)
            S1_pre, wp_sub = sub(X[:, :prerun], U[:, :prerun], H[:, :prerun])
            S1 = ca.horzcat(S1_pre, S1[:, prerun:])
            self.substeps = subs
        hh = ca.repmat(H, n, 1)
        j = U
        g_joint = ca.vertcat(q[:, 1:] - (q[:, :-1] + hh * qd[:, :-1] + hh ** 2 / 2 * a[:, :-1] + hh ** 3 / 6 * j),
                             qd[:, 1:] - (qd[:, :-1] + hh * a[:, :-1] + hh ** 2 / 2 * j),
                             a[:, 1:] - (a[:, :-1] + hh * j))
        g_perc = S[:, 1:] - S1
        tau_m = fns.motor_torque.map(M)(q, qd, a)
        rating = np.where(np.isfinite(fns.rating), fns.rating, 1e12)
        g_tau = tau_m / ca.repmat(ca.DM(rating), 1, M)
        g_lock = fns.lock.map(M)(q)
        wp, d = output.map(M)(S, w_H)
        opts_w = options.weights
        p = options.perception
        th = ca.repmat(ca.DM(np.asarray(p.rotation_threshold)), 1, M)
        ew = (wp - P[0:3, :]) / th
        ed = (d - P[3:6, :]) / p.tilt_threshold
        ef = (f_H - P[6:9, :]) / opts_w.force_scale
        tw = np.zeros(M)
        tw[:-1] += self.h / 2
        tw[1:] += self.h / 2
        tw /= tw.sum()
        W = ca.DM(tw).T
        perc = opts_w.rate * ca.sum1(ew ** 2) + opts_w.tilt * ca.sum1(ed ** 2) + opts_w.force * ca.sum1(ef ** 2)
        sp = np.where(np.isfinite(fns.speed), fns.speed, 1.0)
        ac = np.where(np.isfinite(fns.accel), fns.accel, 1.0)
        rest = ca.sum1((qd / ca.repmat(ca.DM(sp), 1, M)) ** 2) + ca.sum1((a / ca.repmat(ca.DM(ac), 1, M)) ** 2)
        J = ca.sum2(W * (P[9, :] * perc + opts_w.rest * P[10, :] * rest))
        J += opts_w.jerk * ca.sum2(ca.DM(self.h / self.h.sum()).T * ca.sum1(U ** 2))
        # the start: perception adapted to the joints' state at node 0 (qd = qdd = 0 there: canals 0, v = -f)
        g_start = S[6:9, 0] + f_H[:, 0]
        # the pre-run goes unnoticed: the perceived angular velocity within a share of its threshold per axis
        if prerun:
            thr = ca.DM(np.asarray(p.rotation_threshold))
            g_pre = ca.vertcat(ca.vec(wp[:, :prerun + 1] / th[:, :prerun + 1]),
                               ca.vec(wp_sub / ca.repmat(thr, 1, wp_sub.shape[1])))
        else:
            g_pre = ca.MX(0, 1)
        g = ca.vertcat(ca.vec(g_joint), ca.vec(g_perc), ca.vec(g_tau), ca.vec(g_lock), ca.vec(g_pre), g_start)
        self.ng = {"joint": g_joint.numel(), "perc": g_perc.numel(), "tau": g_tau.numel(), "lock": g_lock.numel(),
                   "prerun": g_pre.numel(), "start": 3}
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        self.nw = w.numel()
        nlp = {"x": w, "f": J, "g": g, "p": ca.vec(P)}
        ipopt = {"max_iter": max_iter, "tol": options.tol, "print_level": 0, "sb": "yes",
                 "acceptable_tol": 1e-4, "acceptable_iter": 5, "mu_strategy": "adaptive",
                 "nlp_scaling_method": "gradient-based", "linear_solver": "mumps"}
        if mpc:
            ipopt.update({"tol": options.mpc_tol, "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                          "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-3})
            ipopt.update(MPC_IPOPT)
        # expanded to SX for the small MPC problem (fastest per solve); offline the MX graph of mapped SX
        # functions (its set-up grows far less with the number of nodes than the expanded Hessian's)
        self.solver = ca.nlpsol("cueing", "ipopt", nlp, {"ipopt": ipopt, "print_time": False, "expand": mpc,
                                                          "error_on_fail": False})
        self.cost = ca.Function("cost", [w, ca.vec(P)], [J])
        # bounds
        m = options.margin
        lo = np.full((nx, M), -np.inf)
        hi = np.full((nx, M), np.inf)
        ql = fns.q_limits
        lo[0:n], hi[0:n] = ql[:, :1], ql[:, 1:]
        lo[n:2 * n], hi[n:2 * n] = -(1 - m) * fns.speed[:, None], (1 - m) * fns.speed[:, None]
        lo[2 * n:3 * n], hi[2 * n:3 * n] = -(1 - m) * fns.accel[:, None], (1 - m) * fns.accel[:, None]
        lo[n:3 * n, 0] = hi[n:3 * n, 0] = 0.0                 # start at rest
        # the arm's angle about the vertical changes no cue: its start is fixed (a flat direction otherwise)
        lo[0, 0] = hi[0, 0] = float(np.clip(0.0, ql[0, 0], ql[0, 1]))
        if board is not None:                                 # the pre-run starts at the boarding pose
            lo[0:n, 0] = hi[0:n, 0] = board
        if end_at_rest:
            lo[n:3 * n, -1] = hi[n:3 * n, -1] = 0.0
        lo[3 * n:3 * n + 6, 0] = hi[3 * n:3 * n + 6, 0] = 0.0    # canals adapted to rest
        self.lbx_x, self.ubx_x = lo, hi
        nU = n * (M - 1)
        self.lbx = np.concatenate([lo.ravel(order="F"), np.full(nU, -np.inf)])
        self.ubx = np.concatenate([hi.ravel(order="F"), np.full(nU, np.inf)])
        ng_eq = self.ng["joint"] + self.ng["perc"]
        lock = math.sin(options.lock_margin)
        npre = self.ng["prerun"]
        self.lbg = np.concatenate([np.zeros(ng_eq), np.full(self.ng["tau"], -(1 - m)), np.full(self.ng["lock"], lock),
                                   np.full(npre, -PRERUN_SHARE), np.zeros(3)])
        self.ubg = np.concatenate([np.zeros(ng_eq), np.full(self.ng["tau"], 1 - m), np.full(self.ng["lock"], np.inf),
                                   np.full(npre, PRERUN_SHARE), np.zeros(3)])

    def unpack(self, w):
        w = np.asarray(w, dtype=float).ravel()
        nxM = self.nx * self.M
        return w[:nxM].reshape((self.M, self.nx)), w[nxM:].reshape((self.M - 1, self.n))

    def pack(self, X, U):
        return np.concatenate([np.asarray(X).ravel(), np.asarray(U).ravel()])

    def solve(self, x0, ref, lbx=None, ubx=None, lam_x=None, lam_g=None, fixed_start=False):
        """One solve from the guess x0; ``fixed_start``: node 0's state is fixed by lbx = ubx (the start
        constraint v = -f, which holds only at rest, is dropped)."""
        lbg, ubg = self.lbg, self.ubg
        if fixed_start:
            # node 0 is given: its torque and lock rows constrain nothing the solver can change (and a state
            # reached within the previous solve's tolerance may sit a hair outside them), nor does the start row
            lbg, ubg = lbg.copy(), ubg.copy()
            lbg[-3:], ubg[-3:] = -np.inf, np.inf
            tau0 = self.ng["joint"] + self.ng["perc"]
            lock0 = tau0 + self.ng["tau"]
            lbg[tau0:tau0 + self.n], ubg[tau0:tau0 + self.n] = -np.inf, np.inf
            lbg[lock0], ubg[lock0] = -np.inf, np.inf
        args = dict(x0=x0, p=np.asarray(ref, dtype=float).ravel(order="F"), lbx=self.lbx if lbx is None else lbx,
                    ubx=self.ubx if ubx is None else ubx, lbg=lbg, ubg=ubg)
        if lam_x is not None:
            args.update(lam_x0=lam_x, lam_g0=lam_g)
        t0, c0 = time.perf_counter(), time.process_time()
        sol = self.solver(**args)
        seconds = time.perf_counter() - t0
        st = dict(self.solver.stats())
        st["cpu_seconds"] = time.process_time() - c0
        return sol, st, seconds


def _substeps(fns: CueFunctions, step, output, subs: int):
    """One interval's perception recursion in ``subs`` equal sub-steps along the joints' cubic:
    ``(x, j, h) -> (s1, w_p)``, the perception states at the interval's end and the perceived angular
    velocity at its ``subs - 1`` inner sub-steps (3 x (subs - 1); its ends are nodes)."""
    import casadi as ca

    n = fns.n
    x = ca.SX.sym("x", NX_JOINT * n + NS)
    j = ca.SX.sym("j", n)
    h = ca.SX.sym("h")
    q, v, a, s = x[0:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    f0, w0 = fns.cues(q, v, a)
    inner = []
    for i in range(1, subs + 1):
        tau = h * i / subs
        fi, wi = fns.cues(q + v * tau + a * tau ** 2 / 2 + j * tau ** 3 / 6, v + a * tau + j * tau ** 2 / 2,
                          a + j * tau)
        s = step(s, w0, wi, f0, fi, h / subs)
        if i < subs:
            inner.append(output(s, wi)[0])
        f0, w0 = fi, wi
    wp = ca.horzcat(*inner) if inner else ca.SX(3, 0)
    return ca.Function("prerun_interval", [x, j, h], [s, wp], ["x", "j", "h"], ["s1", "w_p"])


def _initial_guess(prob: _Problem, fns: CueFunctions):
    """At rest at q = 0 (clipped to the limits), perception adapted to it."""
    n, M = prob.n, prob.M
    q0 = np.clip(np.zeros(n), fns.q_limits[:, 0], fns.q_limits[:, 1])
    f0, _ = fns.cues(q0, np.zeros(n), np.zeros(n))
    x = np.concatenate([q0, np.zeros(2 * n), perception_start(np.zeros(3), np.asarray(f0).ravel())])
    return np.tile(x, (M, 1)), np.zeros((M - 1, n))


def _guess_from(traj, prob: _Problem, fns: CueFunctions, options: CueOptions, t_nodes):
    """The nodes' states along another trajectory (the washout's): q, qd, qdd interpolated at the nodes
    (held past its end), the perception states by :func:`perception_step` on their cues, the jerks the
    differences of qdd."""
    n = prob.n
    cols = [_interp(traj.t, y, t_nodes) for y in (traj.q, traj.qd, traj.qdd)]
    q, qd, qdd = cols
    qdd[0] = qd[0] = 0.0
    f, w = (np.asarray(y).T for y in fns.cues.map(len(t_nodes))(q.T, qd.T, qdd.T))
    step, _ = perception_step(options.perception)
    S = np.empty((len(t_nodes), NS))
    S[0] = perception_start(w[0], f[0])
    for k in range(1, len(t_nodes)):
        S[k] = np.asarray(step(S[k - 1], w[k - 1], w[k], f[k - 1], f[k], t_nodes[k] - t_nodes[k - 1])).ravel()
    U = np.diff(qdd, axis=0) / np.diff(t_nodes)[:, None]
    return np.column_stack([q, qd, qdd, S]), U.reshape(-1, n)


#: IPOPT options added for the receding horizon, after its warm start (empty: IPOPT's defaults).
MPC_IPOPT: dict = {}

#: The largest constraint violation of a solve stopped at its iteration cap that is still taken as a plan.
FEASIBLE = 1e-6
#: IPOPT's return statuses that give a solution.
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: ``start = "best"``: the force weight's factor in the homotopy's first solve.
HOMOTOPY_FORCE = 5.0


def _usable(status: str, violation: float) -> bool:
    """A solution, or a stop at the iteration cap at a feasible point."""
    return status in SOLVED or (status == "Maximum_Iterations_Exceeded" and violation < FEASIBLE)


@dataclass(frozen=True)
class OptimalCueResult(CueResult):
    """:class:`sdt_sym.control.cueing.CueResult` (``method``, ``traj``, ``notes``) with the solver's grid
    ``plan`` (``t`` (M,) s from 0; ``x`` (M, 21): q, qd, qdd, the six canal states and v; ``u`` (M-1, n)
    jerks) and its statistics ``stats`` (status, iterations, seconds; MPC: ``step_seconds`` per period)."""

    plan: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)


def _sample_plan(t_nodes, X, U, n: int, t):
    """q, qd, qdd at times t of the plan (cubic q between nodes, jerk U constant over each interval)."""
    k = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, len(t_nodes) - 2)
    s = (t - t_nodes[k])[:, None]
    q0, v0, a0, j = X[k, 0:n], X[k, n:2 * n], X[k, 2 * n:3 * n], U[k]
    q = q0 + v0 * s + a0 * s ** 2 / 2 + j * s ** 3 / 6
    qd = v0 + a0 * s + j * s ** 2 / 2
    qdd = a0 + j * s
    return q, qd, qdd


def _output_times(t0: float, t1: float, dt: float) -> np.ndarray:
    """Samples every dt from t0 to t1 (both ends included); with t0 < 0 (a pre-run) on the multiples of dt,
    so that the flight's t = 0 is a sample, t0 the first."""
    if t0 < 0:
        k0 = int(math.floor(-t0 / dt * (1 + 1e-12)))
        k1 = int(math.floor(t1 / dt * (1 + 1e-12)))
        t = dt * np.arange(-k0, k1 + 1)
        if t[0] - t0 > 1e-9 * dt:
            t = np.insert(t, 0, t0)
    else:
        K = int(math.floor((t1 - t0) / dt * (1 + 1e-12))) + 1
        t = t0 + dt * np.arange(K)
    if t1 - t[-1] > 1e-9 * dt:
        t = np.append(t, t1)
    return t


def _grid(t0: float, t1: float, step: float) -> np.ndarray:
    N = max(1, int(math.ceil((t1 - t0) / step - 1e-9)))
    return np.linspace(t0, t1, N + 1)


def _name(flight) -> str:
    return str(getattr(flight, "name", None) or getattr(flight, "source", None) or "the flight")


def _zyx_angles(R: np.ndarray) -> np.ndarray:
    """(K, 3) roll, pitch, heading of rotations R (K, 3, 3) = Rz(heading) Ry(pitch) Rx(roll), heading unwrapped."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    heading = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    return np.column_stack([roll, pitch, heading])


def _finish(method, model, options, t_nodes, X, U, stats, flight_end: float, name: str, notes) -> OptimalCueResult:
    """The plan sampled at ``options.sample`` as a CabinTrajectory: the attitude of H relative to the arm's
    level frame L from the joints (cabin.forward_attitude), the arm's sustained G and the G level."""
    from sdt_sym.control.cabin import CABIN_SCENARIO, CabinTrajectory, forward_attitude, gimbal_chain

    chain = gimbal_chain(model)
    t = _output_times(t_nodes[0], t_nodes[-1], options.sample)
    q, qd, qdd = _sample_plan(t_nodes, X, U, model.n, t)
    att = _zyx_angles(forward_attitude(model, chain, q))
    R, g0 = chain.radius, chain.g0
    g_cmd = np.sqrt(1.0 + (qd[:, 0] ** 2 * R / g0) ** 2)
    g_lev = np.sqrt(g_cmd ** 2 + (qdd[:, 0] * R / g0) ** 2)
    traj = CabinTrajectory(t=t, q=q, qd=qd, qdd=qdd, joint_names=model.joint_names, period=options.sample,
                           motion=name, scenario=CABIN_SCENARIO,
                           segments=([(0, "pre-run", float(t[0]), 0.0, "cue")] if t[0] < 0 else [])
                           + [(int(t[0] < 0), "flight", 0.0, flight_end, "cue"),
                              (1 + int(t[0] < 0), "run-out", flight_end, float(t[-1]), "cue")],
                           attitude=att, g_command=g_cmd, g_level=g_lev, branch=1, radius=R)
    return OptimalCueResult(method, traj, tuple(notes), {"t": t_nodes, "x": X, "u": U}, stats)


def _references(ref, t_nodes, flight_end: float, prerun_weight: float = 0.0) -> np.ndarray:
    """The parameter rows at the nodes: the flight's perceived rate, vertical and specific force (its first
    sample held before it, its last past its end), perception weight 1 within the flight, in the pre-run
    (t < 0) ``prerun_weight`` times the flight's duration over the pre-run's (so that the pre-run's mean
    counts ``prerun_weight`` times the flight's mean), rest weight 1 after the flight."""
    ref_t, ref_wp, ref_d, ref_f = ref
    tt = np.clip(t_nodes, ref_t[0], ref_t[-1])
    inside = t_nodes <= flight_end + 1e-9
    before = t_nodes < -1e-9
    perc = inside.astype(float)
    if before.any():
        perc[before] = prerun_weight * flight_end / -float(t_nodes[0])
    return np.vstack([_interp(ref_t, y, tt).T for y in (ref_wp, ref_d, ref_f)]
                     + [perc[None, :], (~inside).astype(float)[None, :]])


def boarding_pose(fns: CueFunctions) -> np.ndarray:
    """The joint angles the pre-run starts from: the model's zero pose (every joint at 0, clipped to its
    limits; on the SDT the arm at its reference angle and the gondola's gimbals at home, the pilot upright,
    f_H = (0, 0, -1)), where the pilot boards."""
    return np.clip(np.zeros(fns.n), fns.q_limits[:, 0], fns.q_limits[:, 1])


def _flight_from_zero(flight):
    t, f, w = _flight_arrays(flight)
    return SimpleNamespace(t=t - t[0], f_H=f, omega_H=w)


def optimal_cue(model, dynamics, flight, params: CueOptions | None = None) -> OptimalCueResult:
    """The offline optimum over the whole flight and a run-out to rest (module docstring);
    :class:`CueingError` when IPOPT finds none (its return status in the one line)."""
    opt = params or CueOptions()
    name = _name(flight)
    fl = _flight_from_zero(flight)
    ref = flight_reference(fl, opt.perception)
    T = float(fl.t[-1])
    t_nodes = _grid(0.0, T, opt.step)
    n_pre = 0
    if opt.prerun > 0:
        pre = _grid(-float(opt.prerun), 0.0, opt.prerun_step)
        n_pre = len(pre) - 1
        t_nodes = np.concatenate([pre[:-1], t_nodes])
    if opt.runout > 0:
        t_nodes = np.concatenate([t_nodes, _grid(T, T + opt.runout, opt.runout_step)[1:]])
    if len(t_nodes) > MAX_NODES:
        raise CueingError(f"optimal cueing of {name}: {len(t_nodes)} nodes at step {opt.step:g} s, more than "
                          f"{MAX_NODES}: take a longer step")
    fns = CueFunctions(model, dynamics)
    board = boarding_pose(fns) if n_pre else None
    t_build = time.perf_counter()
    prob = _Problem(fns, opt, np.diff(t_nodes), opt.max_iter, mpc=False, end_at_rest=opt.runout > 0,
                    prerun=n_pre, board=board)
    build = time.perf_counter() - t_build
    start = "rest"
    X0, U0 = _initial_guess(prob, fns)
    if opt.start == "washout":
        from sdt_sym.control.cueing import washout

        try:
            X0, U0 = _guess_from(washout(model, dynamics, flight).traj, prob, fns, opt, t_nodes)
            start = "washout"
        except CueingError:                  # no washout of this flight: start from rest
            pass
    P = _references(ref, t_nodes, T, opt.weights.prerun)
    sol, st, seconds = prob.solve(prob.pack(X0, U0), P)
    status = st.get("return_status", "unknown")
    violation = _max_violation(prob, sol, False)
    # a solve stopped at the iteration cap at a feasible point (constraint violation below FEASIBLE) is kept:
    # the cost creeps down in flat valleys long after the plan is good; anything else is an error
    if not _usable(status, violation):
        raise CueingError(f"optimal cueing of {name}: IPOPT returned {status} after {st.get('iter_count', '?')} "
                          f"iterations (constraint violation {violation:.3g}): no trajectory within the limits found")
    costs = {start: float(sol["f"])}
    if opt.start == "best":
        # the problem is not convex: a second start by homotopy (the force weighted HOMOTOPY_FORCE times, which
        # leads the solver to the arm's G; then the given weights from that optimum); the lower cost is kept,
        # and a homotopy that fails leaves the first solution
        import dataclasses

        strong = dataclasses.replace(opt, weights=dataclasses.replace(opt.weights,
                                                                      force=opt.weights.force * HOMOTOPY_FORCE))
        t_b = time.perf_counter()
        prob_h = _Problem(fns, strong, np.diff(t_nodes), opt.max_iter, mpc=False, end_at_rest=opt.runout > 0,
                          prerun=n_pre, board=board)
        build += time.perf_counter() - t_b
        sol_h, st_h, sec_h = prob_h.solve(prob_h.pack(X0, U0), P)
        seconds += sec_h
        iters_h = int(st_h.get("iter_count", 0))
        if _usable(st_h.get("return_status", "unknown"), _max_violation(prob_h, sol_h, False)):
            sol2, st2, sec2 = prob.solve(sol_h["x"], P)
            seconds += sec2
            iters_h += int(st2.get("iter_count", 0))
            status2, violation2 = st2.get("return_status", "unknown"), _max_violation(prob, sol2, False)
            if _usable(status2, violation2):
                costs["homotopy"] = float(sol2["f"])
                if costs["homotopy"] < costs[start]:
                    sol, status, violation, start = sol2, status2, violation2, "homotopy"
                    st = dict(st2, iter_count=int(st.get("iter_count", 0)) + iters_h)
        if start != "homotopy":
            st = dict(st, iter_count=int(st.get("iter_count", 0)) + iters_h)
    X, U = prob.unpack(sol["x"])
    stats = {"solver": "ipopt", "status": status, "iterations": int(st.get("iter_count", 0)),
             "solve_seconds": seconds, "build_seconds": build, "nodes": prob.M, "variables": prob.nw,
             "cost": float(sol["f"]), "start": start, "constraint_violation": violation, "costs": costs,
             "prerun_nodes": n_pre + 1 if n_pre else 0, "prerun_substeps": prob.substeps}
    tried = "" if len(costs) < 2 else " (the lower cost of " + " and ".join(
        f"{k} {v:.4g}" for k, v in costs.items()) + ")"
    notes = (f"optimal cueing (IPOPT, exact Hessian, started from {start}{tried}): {status} in {stats['iterations']} "
             f"iterations, {seconds:.3g} s solve + {build:.3g} s set-up; {prob.M} nodes (step {opt.step:g} s, run-out "
             f"{opt.runout:g} s at {opt.runout_step:g} s"
             + (f", pre-run {opt.prerun:g} s from the boarding pose at rest in {n_pre + 1} nodes at {opt.prerun_step:g} "
                f"s, perception in {stats['prerun_substeps']} sub-steps each" if n_pre else "")
             + f"), cost {stats['cost']:.4g}",)
    return _finish("optimal", model, opt, t_nodes, X, U, stats, T, name, notes)


def _advance(fns: CueFunctions, step, x, j, h: float):
    """The state after h s of constant jerk j from x: the joints in closed form, the perception states
    by :func:`perception_step` with the cues at both ends."""
    n = fns.n
    q, v, a = x[0:n], x[n:2 * n], x[2 * n:3 * n]
    q1 = q + v * h + a * h ** 2 / 2 + j * h ** 3 / 6
    v1 = v + a * h + j * h ** 2 / 2
    a1 = a + j * h
    f0, w0 = (np.asarray(y).ravel() for y in fns.cues(q, v, a))
    f1, w1 = (np.asarray(y).ravel() for y in fns.cues(q1, v1, a1))
    s1 = np.asarray(step(x[3 * n:], w0, w1, f0, f1, h)).ravel()
    return np.concatenate([q1, v1, a1, s1])


def _plan_at(plan, t):
    """The states (linear between nodes) and jerks (constant over intervals) of a plan at times t, held
    past its end."""
    tn, X, U = plan
    Xs = _interp(tn, X, t)
    k = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, len(tn) - 2)
    return Xs, U[k]


def _max_violation(prob: _Problem, sol, fixed_start: bool) -> float:
    """The largest constraint violation of a solution, node 0's rows left out when it was given."""
    g = np.asarray(sol["g"]).ravel()
    lbg, ubg = prob.lbg.copy(), prob.ubg.copy()
    if fixed_start:
        tau0 = prob.ng["joint"] + prob.ng["perc"]
        lock0 = tau0 + prob.ng["tau"]
        for lo, hi in ((tau0, tau0 + prob.n), (lock0, lock0 + 1), (g.size - 3, g.size)):
            lbg[lo:hi], ubg[lo:hi] = -np.inf, np.inf
    return float(max(np.max(lbg - g, initial=0.0), np.max(g - ubg, initial=0.0)))


def mpc_cue(model, dynamics, flight, params: CueOptions | None = None, progress=None) -> OptimalCueResult:
    """Receding-horizon cueing (module docstring): with ``options.prerun`` > 0 the offline optimum
    (:func:`optimal_cue`) first, whose pre-run the trajectory keeps and whose state at t = 0 the first step
    starts from (``stats['prerun_seconds']``, its set-up and solve); one warm-started IPOPT solve per control
    period over the flight, then one solve of the run-out to rest (``options.runout`` s, perception unweighted, at rest at
    its end); ``stats['step_seconds']`` holds every period's solve time.  :class:`CueingError` (IPOPT's
    status in the line) when a period has no plan (its own solve failed and the previous plan's horizon
    is used up) or the run-out finds none."""
    opt = params or CueOptions()
    name = _name(flight)
    fl = _flight_from_zero(flight)
    ref = flight_reference(fl, opt.perception)
    T = float(fl.t[-1])
    Tp = opt.period
    periods = max(1, int(math.ceil(T / Tp - 1e-9)))
    if periods > MAX_PERIODS:
        raise CueingError(f"MPC cueing of {name}: {periods} control periods, more than {MAX_PERIODS}")
    rest = max(0, int(round((opt.horizon - Tp) / opt.mpc_step)))
    h = np.array([Tp] + [opt.mpc_step] * rest)
    offsets = np.concatenate([[0.0], np.cumsum(h)])
    fns = CueFunctions(model, dynamics)
    t_build = time.perf_counter()
    prob = _Problem(fns, opt, h, opt.mpc_max_iter, mpc=True)
    step, _ = perception_step(opt.perception)
    build = time.perf_counter() - t_build
    n, nx = prob.n, prob.nx
    X0, U0 = _initial_guess(prob, fns)
    guess = prob.pack(X0, U0)
    Xs, Us, t_nodes = [], [], [0.0]
    x = None
    plan = None
    pre = {}
    if opt.prerun > 0:
        # the pre-run is planned before the run, as the offline optimum's (a receding horizon through minutes
        # of pre-run would see a few seconds of the flight it prepares for): the first solve starts from the
        # state it leaves at t = 0 and is warm-started from the offline plan of the flight
        off = optimal_cue(model, dynamics, flight, opt)
        tn, Xo, Uo = off.plan["t"], off.plan["x"], off.plan["u"]
        k0 = int(np.argmin(np.abs(tn)))
        Xs, Us, t_nodes = list(Xo[:k0 + 1]), list(Uo[:k0]), [float(v) for v in tn[:k0 + 1]]
        t_nodes[-1] = 0.0
        x = Xo[k0].copy()
        plan = (tn[k0:], Xo[k0:], Uo[k0:])
        pre = {"prerun_status": off.stats["status"], "prerun_seconds": off.stats["solve_seconds"]
               + off.stats["build_seconds"], "prerun_nodes": k0 + 1}
    times, cpu, iters, statuses = [], [], [], {}
    fallbacks = 0
    while t_nodes[-1] < T - 1e-9:
        ti = t_nodes[-1]
        tau = ti + offsets
        lbx, ubx = prob.lbx.copy(), prob.ubx.copy()
        if x is not None:                                  # node 0 is the state reached
            lbx[:nx], ubx[:nx] = x, x
        if plan is not None:
            Xg, Ug = _plan_at(plan, tau)
            Xg[0] = x
            guess = prob.pack(Xg, Ug[:-1])
        sol, st, seconds = prob.solve(guess, _references(ref, tau, T), lbx, ubx, fixed_start=x is not None)
        status = st.get("return_status", "unknown")
        statuses[status] = statuses.get(status, 0) + 1
        times.append(seconds)
        cpu.append(st["cpu_seconds"])
        iters.append(int(st.get("iter_count", 0)))
        usable = status in SOLVED or (status == "Maximum_Iterations_Exceeded"
                                      and _max_violation(prob, sol, x is not None) < FEASIBLE)
        if usable:
            X, U = prob.unpack(sol["x"])
            plan = (tau, X, U)
        else:
            fallbacks += 1
            if plan is None or ti + Tp > plan[0][-1] + 1e-9:
                raise CueingError(f"MPC cueing of {name}: IPOPT returned {status} at t = {ti:.3f} s and no earlier "
                                  "plan covers the next period: no trajectory within the limits found")
        if x is None:
            x = plan[1][0].copy()
            Xs.append(x)
        hi = min(Tp, T - ti)
        _, j = _plan_at(plan, np.array([ti]))
        Us.append(j[0])
        x = _advance(fns, step, x, j[0], hi)
        Xs.append(x)
        t_nodes.append(ti + hi)
        if progress is not None:
            progress(min(1.0, (ti + hi) / T))
    tail = {}
    runout = opt.runout
    while runout > 0:                   # one solve plans the run-out to rest (twice as long, up to 4 times, if none)
        tt = _grid(T, T + runout, opt.runout_step)
        stop = _Problem(fns, opt, np.diff(tt), opt.max_iter, mpc=False, end_at_rest=True)
        lbx, ubx = stop.lbx.copy(), stop.ubx.copy()
        lbx[:nx], ubx[:nx] = x, x
        guess = stop.pack(np.tile(x, (stop.M, 1)), np.zeros((stop.M - 1, n)))
        sol, st, seconds = stop.solve(guess, _references(ref, tt, T), lbx, ubx, fixed_start=True)
        status = st.get("return_status", "unknown")
        if status in SOLVED or (status == "Maximum_Iterations_Exceeded" and _max_violation(stop, sol, True) < FEASIBLE):
            break
        if runout >= 4 * opt.runout:
            raise CueingError(f"MPC cueing of {name}: the run-out to rest: IPOPT returned {status} after "
                              f"{st.get('iter_count', '?')} iterations: the machine cannot stop within "
                              f"{runout:g} s (raise the run-out)")
        runout *= 2
    if runout > 0:
        X, U = stop.unpack(sol["x"])
        Xs.extend(X[1:])
        Us.extend(U)
        t_nodes.extend(tt[1:])
        tail = {"runout_status": status, "runout_seconds": seconds, "runout_iterations": int(st.get("iter_count", 0)),
                "runout": runout}
    times_a = np.asarray(times)
    stats = {"solver": "ipopt", "steps": len(times), "period": Tp,
             "horizon": float(offsets[-1]), "nodes": prob.M, "step_seconds": times_a,
             "median_seconds": float(np.median(times_a)), "p99_seconds": float(np.percentile(times_a, 99)),
             "max_seconds": float(times_a.max()), "step_cpu_seconds": np.asarray(cpu),
             "iterations": np.asarray(iters), "statuses": statuses,
             "fallbacks": fallbacks, "build_seconds": build, **pre, **tail}
    notes = (f"MPC cueing (IPOPT, exact Hessian, warm-started, at most {opt.mpc_max_iter} iterations a step): "
             f"{len(times)} steps at {1 / Tp:.4g} Hz over a {offsets[-1]:.3g} s horizon ({prob.M} nodes); step "
             f"solve time median {1e3 * stats['median_seconds']:.3g} ms, 99th percentile "
             f"{1e3 * stats['p99_seconds']:.3g} ms, max {1e3 * stats['max_seconds']:.3g} ms against the "
             f"{1e3 * Tp:.3g} ms period; {fallbacks} steps kept the previous plan; statuses "
             + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())),)
    if pre:
        notes += (f"MPC pre-run: the offline optimum's ({opt.prerun:g} s, {pre['prerun_nodes']} nodes at "
                  f"{opt.prerun_step:g} s, {pre['prerun_status']}, planned in {pre['prerun_seconds']:.3g} s before "
                  "the run); the first step starts from its state at t = 0",)
    return _finish("mpc", model, opt, np.asarray(t_nodes), np.asarray(Xs), np.asarray(Us), stats, T, name, notes)


def perception_error(score, weights: CueWeights | None = None, params: PerceptionParameters | None = None) -> float:
    """One number for a :class:`sdt_sym.control.cueing.Score`: the cost's weighting of its channels' RMS,
    ``sqrt(rate sum_i (rms_i / rotation_threshold_i)^2 + tilt sum_j (rms_j / tilt_threshold)^2
    + force sum_k (rms_k / force_scale)^2)`` over the perceived roll, pitch and yaw rates, the perceived
    roll and pitch of the vertical and Gx, Gy, Gz (:class:`CueWeights`; in just-noticeable differences
    for the perceived channels).  The offline optimum minimises (the mean square of) the same channels on
    its grid; this is computed from the score, on the trajectory sampled at 1 ms, through
    ``pilot_cues`` and ``perceive``."""
    w = weights or CueWeights()
    p = params or PerceptionParameters()
    rms = {c.key: c.rms for c in score.channels}
    total = 0.0
    for i, a in enumerate(("roll", "pitch", "yaw")):
        total += w.rate * (math.radians(rms[f"perceived_{a}_rate"]) / p.rotation_threshold[i]) ** 2
    for a in ("roll", "pitch"):
        total += w.tilt * (math.radians(rms[f"perceived_{a}"]) / p.tilt_threshold) ** 2
    for a in ("Gx", "Gy", "Gz"):
        total += w.force * (rms[a] / w.force_scale) ** 2
    return math.sqrt(total)
