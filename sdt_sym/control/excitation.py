"""Excitation trajectories for parameter identification.

Each joint follows a finite Fourier series (Swevers, Ganseman, Tukel, De Schutter and
Van Brussel 1997, "Optimal robot excitation and identification", IEEE Trans. Robot.
Autom. 13(5)) of base period the motion's duration, from rest to rest
(:class:`sdt_sym.model.motion.Fourier`).  Its coefficients and start positions are
chosen by IPOPT (through CasADi) to make the stacked base regressor
(``base_regressor``, docs/identification.md) well conditioned, within

* the joints' ``q_limits``, ``qd_max`` and ``qdd_max`` (model file),
* the motors' ``rated_speed`` (|r qd|) and ``rated_torque``: eq. (2), J_m r qdd + tau / r as
  :func:`sdt_sym.control.feasibility.motor_series` checks it, and with the viscous friction
  B r qd too,

each scaled by ``margin``, on a grid of ``points`` instants over the period.  The
objective is the condition number's smooth surrogate ``trace(M~^-1)`` of the
column-equilibrated information matrix ``M~ = D W_b^T W_b D`` (``D`` the inverse
column norms, so units do not weigh), whose condition number it bounds
(``cond(M~) <= trace(M~) trace(M~^-1) = p trace(M~^-1)``).  The result is checked at
the motion's interpolation period against every limit with
:func:`sdt_sym.control.feasibility.check_limits`; if a sample between grid points
exceeds one, the amplitudes shrink until none does.

A joint without ``qd_max`` or ``qdd_max`` in the model uses :data:`DEFAULT_SPEED` or
:data:`DEFAULT_ACCELERATION`, one without ``q_limits`` the range
:data:`DEFAULT_RANGE` about its middle position (0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdt_sym.model.motion import Fourier, JointProgram, MotionProgram, sample

__all__ = ["DEFAULT_HARMONICS", "Excitation", "ExcitationError", "condition_numbers", "excite", "motion_text"]

DEFAULT_HARMONICS = 5
#: Limits of a joint whose model has none (rad/s or m/s; rad/s^2 or m/s^2; rad or m either side).
DEFAULT_SPEED = 1.0
DEFAULT_ACCELERATION = 5.0
DEFAULT_RANGE = (math.pi, 0.5)
#: Share of every limit and rating the optimisation keeps to.
DEFAULT_MARGIN = 0.9
#: Longest motion and most harmonics ``excite`` takes.
MAX_DURATION = 3600.0
MAX_HARMONICS = 20


class ExcitationError(ValueError):
    """No excitation within the limits (one line)."""


@dataclass(frozen=True)
class Excitation:
    program: MotionProgram
    #: condition numbers of the stacked base regressor at the interpolation period: equilibrated
    #: columns, and as it is, for the optimised motion and for the starting guess
    cond: float
    cond_raw: float
    cond_start: float
    iterations: int
    status: str
    shrink: float          # the amplitudes' final scale after the check at the interpolation period


def _limits(model, margin: float):
    n = model.n
    qlo, qhi, vmax, amax, rs, rt = [], [], [], [], [], []
    for j in model.joints:
        lo, hi = j.q_limits if j.q_limits is not None else (-math.inf, math.inf)
        span = DEFAULT_RANGE[0] if j.type.rotates else DEFAULT_RANGE[1]
        lo, hi = (lo if math.isfinite(lo) else -span), (hi if math.isfinite(hi) else span)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * margin
        qlo.append(mid - half)
        qhi.append(mid + half)
        vmax.append(margin * (j.qd_max if j.qd_max is not None else DEFAULT_SPEED))
        amax.append(margin * (j.qdd_max if j.qdd_max is not None else DEFAULT_ACCELERATION))
        rs.append(margin * j.actuator.rated_speed if j.actuator.rated_speed is not None else None)
        rt.append(margin * j.actuator.rated_torque if j.actuator.rated_torque is not None else None)
    return np.array(qlo), np.array(qhi), np.array(vmax), np.array(amax), rs, rt, n


def _bases(duration: float, L: int, t: np.ndarray):
    """Matrices giving q - start, qd, qdd at ``t`` from one joint's (a_1..a_L, b_1..b_L)."""
    lw = 2 * math.pi / duration * np.arange(1, L + 1)
    s, c = np.sin(np.outer(t, lw)), np.cos(np.outer(t, lw))
    Bq = np.hstack([s / lw, (1 - c) / lw])
    Bv = np.hstack([c, s])
    Ba = np.hstack([-lw * s, lw * c])
    return Bq, Bv, Ba


def condition_numbers(Yb) -> tuple[float, float]:
    """Condition numbers of a stacked base regressor (rows x p): columns equilibrated, and raw."""
    W = np.asarray(Yb, dtype=float)
    norms = np.linalg.norm(W, axis=0)
    s = np.linalg.svd(W / np.where(norms > 0, norms, 1.0), compute_uv=False)
    r = np.linalg.svd(W, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf, float(r[0] / r[-1]) if r[-1] > 0 else math.inf


def _stacked(dynamics, traj) -> np.ndarray:
    Yb = np.asarray(dynamics.base_regressor(traj.q, traj.qd, traj.qdd))
    return Yb.reshape(-1, Yb.shape[-1])


def _program(model, name: str, duration: float, L: int, x: np.ndarray, period: float, source: str) -> MotionProgram:
    joints = []
    for i, j in enumerate(model.joints):
        a, b, q0 = x[i * (2 * L + 1):i * (2 * L + 1) + L], x[i * (2 * L + 1) + L:i * (2 * L + 1) + 2 * L], \
            x[i * (2 * L + 1) + 2 * L]
        a = a - a.mean()                                   # exactly at rest, to rounding
        lw = np.arange(1, L + 1)
        b = b - lw * (lw @ b) / (lw @ lw)
        joints.append(JointProgram(j.name, float(q0), (), Fourier(float(duration), tuple(map(float, a)),
                                                                  tuple(map(float, b)), 1)))
    return MotionProgram(name=name, joints=tuple(joints), model=model.name,
                         title=f"Excitation of {model.name}: Fourier series, {L} harmonics, {duration:g} s",
                         interpolation_period=period, source=source)


def excite(model, dynamics, duration: float, harmonics: int = DEFAULT_HARMONICS, points: int | None = None,
           margin: float = DEFAULT_MARGIN, period: float = 0.001, seed: int = 1997, max_iter: int = 200,
           source: str = "excitation.toml", name: str = "excitation") -> Excitation:
    """An optimised excitation motion of ``duration`` s (module docstring).

    ``dynamics``: the model's loaded functions (``dynamics_for``), used for the check at the
    interpolation period; the optimisation uses the model's CasADi regressors.
    """
    import casadi as ca

    from sdt_sym.codegen.casadi_export import regressor_functions
    from sdt_sym.codegen.regressor import standard_parameters
    from sdt_sym.control.feasibility import check_limits

    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0.1 <= duration <= MAX_DURATION):
        raise ExcitationError(f"duration must be from 0.1 to {MAX_DURATION:g} s, not {duration!r}")
    if not (isinstance(harmonics, int) and 1 <= harmonics <= MAX_HARMONICS):
        raise ExcitationError(f"harmonics must be a whole number from 1 to {MAX_HARMONICS}, not {harmonics!r}")
    L = harmonics
    qlo, qhi, vmax, amax, rs, rt, n = _limits(model, margin)
    r = np.array([j.actuator.gear_ratio for j in model.joints], dtype=float)
    specs = {}
    q_, qd_, qdd_ = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
    for s in regressor_functions(model, q_, qd_, qdd_):
        specs[s.key] = s
    Ybf, Ymf = specs["base_regressor"].function, specs["motor_regressor"].function
    p = specs["base_regressor"].outputs[0][1][1]
    N = points or max(12 * L, int(math.ceil(3 * p / n)), 40)
    t = np.arange(N) * duration / N
    Bq, Bv, Ba = _bases(duration, L, t)
    m = 2 * L + 1
    x = ca.MX.sym("x", n * m)
    Q, QD, QDD = [], [], []
    for i in range(n):
        xi = x[i * m:(i + 1) * m]
        Q.append(ca.mtimes(ca.DM(Bq), xi[:2 * L]) + xi[2 * L])
        QD.append(ca.mtimes(ca.DM(Bv), xi[:2 * L]))
        QDD.append(ca.mtimes(ca.DM(Ba), xi[:2 * L]))
    Q, QD, QDD = (ca.horzcat(*v).T for v in (Q, QD, QDD))          # n x N
    WT = ca.reshape(Ybf.map(N)(Q, QD, QDD), p, n * N)                # W^T, columns the stacked rows
    M = ca.mtimes(WT, WT.T)
    d = ca.diag(M)
    objective = ca.dot(ca.diag(ca.solve(M, ca.MX.eye(p))), d) / p
    pi = np.array(standard_parameters(model))
    pi_nob = pi.copy()
    pi_nob[10 * n + 1::3] = 0.0                                      # the rating check's torque: no friction
    Ym = ca.reshape(Ymf.map(N)(Q, QD, QDD), 13 * n, n * N)           # Y_m^T per sample
    tau_m = ca.reshape(ca.mtimes(Ym.T, ca.DM(pi)), n, N)
    tau_c = ca.reshape(ca.mtimes(Ym.T, ca.DM(pi_nob)), n, N)
    g, lbg, ubg = [], [], []

    def bound(expr, lo, hi):
        g.append(ca.vec(expr))
        lbg.append(np.asarray(lo, dtype=float).reshape(-1))
        ubg.append(np.asarray(hi, dtype=float).reshape(-1))

    lw = np.arange(1, L + 1, dtype=float)
    for i in range(n):                                               # at rest at t = 0 (and so at the end)
        xi = x[i * m:(i + 1) * m]
        bound(ca.sum1(xi[:L]), 0.0, 0.0)
        bound(ca.dot(ca.DM(lw), xi[L:2 * L]), 0.0, 0.0)
    ones = np.ones(N)
    for i in range(n):
        bound(Q[i, :], qlo[i] * ones, qhi[i] * ones)
        bound(QD[i, :], -vmax[i] * ones, vmax[i] * ones)
        bound(QDD[i, :], -amax[i] * ones, amax[i] * ones)
        if rs[i] is not None:
            bound(r[i] * QD[i, :], -rs[i] * ones, rs[i] * ones)
        if rt[i] is not None:
            bound(tau_m[i, :], -rt[i] * ones, rt[i] * ones)
            bound(tau_c[i, :], -rt[i] * ones, rt[i] * ones)
    # a feasible, exciting start: small random coefficients about the middle of the range
    rng = np.random.default_rng(seed)
    x0 = np.zeros(n * m)
    for i in range(n):
        w = 2 * math.pi / duration
        lo_amp = min(vmax[i], amax[i] / (w * L), (qhi[i] - qlo[i]) * w / 4) / (2 * L)
        a = rng.uniform(-1, 1, L) * lo_amp
        b = rng.uniform(-1, 1, L) * lo_amp
        a -= a.mean()
        b -= lw * (lw @ b) / (lw @ lw)
        x0[i * m:(i + 1) * m] = np.concatenate([a, b, [0.5 * (qlo[i] + qhi[i])]])
    nlp = {"x": x, "f": ca.log(objective), "g": ca.vertcat(*g)}
    solver = ca.nlpsol("excite", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": int(max_iter), "ipopt.tol": 1e-6,
        "ipopt.hessian_approximation": "limited-memory", "ipopt.sb": "yes", "ipopt.max_cpu_time": 600.0})
    sol = solver(x0=x0, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    stats = solver.stats()
    xs = np.asarray(sol["x"]).ravel()
    start_prog = _program(model, name, duration, L, x0, period, source)
    best = None
    for candidate in (xs, x0):           # the solution, or if IPOPT left the limits, the feasible start
        shrink = 1.0
        for _ in range(60):
            y = candidate.copy()
            for i in range(n):
                y[i * m:i * m + 2 * L] *= shrink
            prog = _program(model, name, duration, L, y, period, source)
            traj = sample(prog, model.joint_names)
            if not check_limits(traj, model, dynamics) and _inside(prog, model):
                best = (prog, traj, shrink)
                break
            shrink *= 0.97
        if best is not None:
            break
    if best is None:
        raise ExcitationError(f"{model.name}: no excitation of {duration:g} s within the joint limits and motor "
                              "ratings: the gravity torques alone may exceed a rating")
    prog, traj, shrink = best
    cond, raw = condition_numbers(_stacked(dynamics, traj))
    cond0, _ = condition_numbers(_stacked(dynamics, sample(start_prog, model.joint_names)))
    return Excitation(prog, cond, raw, cond0, int(stats.get("iter_count", 0)), str(stats.get("return_status", "")),
                      shrink)


def _inside(prog: MotionProgram, model) -> bool:
    """Every joint's series within its q_limits at every instant, as the motion reader checks it."""
    from sdt_sym.model.motion import fourier_limit_problem

    return all(fourier_limit_problem(jp.fourier, jp.start, j.q_limits) is None
               for jp, j in zip(prog.joints, model.joints))


def motion_text(ex: Excitation) -> str:
    """The motion file (docs/motion-format.md, "Fourier joints") of an excitation."""
    prog = ex.program
    lines = [
        "# Excitation motion for parameter identification (sdt-gen excite): per joint a finite Fourier",
        "# series from rest to rest, optimised for the condition number of the stacked base regressor",
        f"# (docs/identification.md). Condition number, equilibrated columns: {ex.cond:.6g} (start "
        f"{ex.cond_start:.6g}); raw: {ex.cond_raw:.6g}.",
        "# Units: start in rad (m for a prismatic joint), period in s, sine and cosine in rad/s (m/s).",
        f'name = "{prog.name}"',
        f'title = "{prog.title}"',
        f'model = "{prog.model}"',
        f"interpolation_period = {prog.interpolation_period!r}",
    ]
    for jp in prog.joints:
        f = jp.fourier
        lines += ["", "[[joint]]", f'name = "{jp.name}"', f"start = {jp.start!r}", "[joint.fourier]",
                  f"period = {f.period!r}", f"periods = {f.periods}",
                  "sine = [" + ", ".join(repr(v) for v in f.sine) + "]",
                  "cosine = [" + ", ".join(repr(v) for v in f.cosine) + "]"]
    return "\n".join(lines) + "\n"
