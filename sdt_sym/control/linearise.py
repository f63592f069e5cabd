"""Linear models of the motor-side plant about a point of a trajectory, with and without the controller.

The plant is the drive train of ``motor_forward_dynamics`` (the coupled chain, rotors
reflected, driven by motor torques tau_m [N m]):

.. math::  (D(q) + \\mathrm{diag}(J_m r^2))\\,\\ddot q + \\tau_v(q, \\dot q) + g(q)
           + \\mathrm{diag}(B r^2)\\,\\dot q = r\\,\\tau_m

About a point (q*, qd*, qdd*) of a trajectory, with the motor torque tau_m* that
gives qdd* there, the deviations x = (q - q*, qd - qd*) (states ``q_k`` then ``qd_k``,
rad and rad/s or m and m/s) and u = tau_m - tau_m* obey, to first order,

.. math::  \\dot x = A x + B u, \\quad
           A = \\begin{pmatrix} 0 & I \\\\ \\partial\\ddot q/\\partial q & \\partial\\ddot q/\\partial\\dot q
           \\end{pmatrix}, \\quad B = \\begin{pmatrix} 0 \\\\ \\partial\\ddot q/\\partial\\tau_m \\end{pmatrix}

from the generated ``motor_forward_dynamics_derivatives``.  Along a moving
trajectory this is the linear time-varying model frozen at that instant (not an
equilibrium), which is what a gain-scheduled or MPC design uses.

With the generated controller (``<name>_controller_step``: tau_m = K_P r (q_r - q)
+ K_D r (qd_r - qd) + ff(q_r, qd_r, qdd_r), motor-side gains of eqs. (7), (8); the
feedforward depends on the reference only, so it drops out of the deviations) the
loop is closed by u = K (x_r - x), K = [diag(K_P r), diag(K_D r)], inputs the
reference's deviations (q_r, qd_r): ``A_cl = A - B K``, ``B_cl = B K``.

The discrete models hold the torque over the controller's period T (zero-order
hold, python-control's ``sample_system``), and the discrete loop applies the
controller at the sampling instants: ``A_d - B_d K``, as the generated engine's
discrete controller does (without saturation).

:func:`compare_with_per_joint` sets the coupled loop's poles beside the paper's
per-joint design (eq. 6 at J_eff(q*) of eq. 4, :func:`sdt_sym.control.tuning.closed_loop_check`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdt_sym.version import require

__all__ = ["Linearisation", "compare_with_per_joint", "linearise", "operating_torque"]


def _drive(model):
    r = np.array([j.actuator.gear_ratio for j in model.joints], dtype=float)
    jm = np.array([j.actuator.rotor_inertia for j in model.joints], dtype=float)
    bm = np.array([j.actuator.viscous_friction for j in model.joints], dtype=float)
    return r, jm, bm


def _point(dyn, q, qd, qdd):
    out = []
    for nm, a in (("q", q), ("qd", qd), ("qdd", qdd)):
        a = np.asarray(a, dtype=float)
        if a.shape != (dyn.n,):
            raise ValueError(f"{dyn.name}: linearise: {nm} must have shape ({dyn.n},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{dyn.name}: linearise: {nm} is not finite")
        out.append(a)
    return out


def operating_torque(model, dyn, q, qd, qdd) -> np.ndarray:
    """The motor torques tau_m* [N m] that give ``qdd`` at (``q``, ``qd``) in the drive train:
    ``(tau + J_m r^2 qdd + B r^2 qd) / r`` with tau the generated inverse dynamics."""
    q, qd, qdd = _point(dyn, q, qd, qdd)
    r, jm, bm = _drive(model)
    return (dyn.inverse_dynamics(q, qd, qdd) + jm * r ** 2 * qdd + bm * r ** 2 * qd) / r


@dataclass(frozen=True)
class Linearisation:
    """The linear models about one point; ``python-control`` state-space objects.

    States ``q_1 .. q_n, qd_1 .. qd_n`` (deviations from the point; rad and rad/s, or m
    and m/s for a prismatic joint), outputs the states.  ``plant``: inputs the motor
    torques' deviations ``tau_m_k`` [N m].  ``closed`` (with gains): inputs the
    reference's deviations ``q_r_k``, ``qd_r_k``.  The ``*_discrete`` models have ``dt =
    period`` [s] (zero-order hold); None without a period.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau_m: np.ndarray                   # the operating motor torques [N m]
    A: np.ndarray                       # (2n, 2n)
    B: np.ndarray                       # (2n, n)
    K: np.ndarray | None                # (n, 2n) the controller's feedback, [N m per rad, per rad/s]
    period: float | None
    plant: object
    plant_discrete: object | None
    closed: object | None
    closed_discrete: object | None


def linearise(model, dyn, q, qd, qdd, period: float | None = None, kp=None, kd=None) -> Linearisation:
    """The continuous (and, with ``period`` [s], discrete) linear models of the motor-side
    plant about (``q``, ``qd``, ``qdd``), and, with the gains ``kp``, ``kd`` (motor side,
    per joint, as :func:`sdt_sym.control.tuning.tune` gives them), the closed loops.

    ``dyn``: the model's loaded generated dynamics (``dynamics_for(model)``).  Raises
    ValueError (one line) for points or gains of the wrong shape or not finite, a period
    that is not positive, or gains given without the other.
    """
    require("control", "control", needed_for="linear models as state-space objects")
    import control

    if dyn.n != model.n:
        raise ValueError(f"{model.name}: linearise: the dynamics have {dyn.n} joints, the model {model.n}")
    q, qd, qdd = _point(dyn, q, qd, qdd)
    n = model.n
    r, _, _ = _drive(model)
    tau_m = operating_torque(model, dyn, q, qd, qdd)
    fq, fqd, ft = dyn.motor_forward_dynamics_derivatives(q, qd, tau_m)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [fq, fqd]])
    B = np.vstack([np.zeros((n, n)), ft])
    if period is not None and not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise ValueError(f"{model.name}: linearise: period must be a positive number of seconds, not {period!r}")
    if (kp is None) != (kd is None):
        raise ValueError(f"{model.name}: linearise: give both kp and kd, or neither")
    K = None
    if kp is not None:
        gains = []
        for nm, g in (("kp", kp), ("kd", kd)):
            g = np.asarray(g, dtype=float)
            if g.shape != (n,) or not np.all(np.isfinite(g)):
                raise ValueError(f"{model.name}: linearise: {nm} must be {n} finite numbers, got shape {g.shape}")
            gains.append(g)
        K = np.hstack([np.diag(gains[0] * r), np.diag(gains[1] * r)])
    names = [f"q_{j}" for j in model.joint_names] + [f"qd_{j}" for j in model.joint_names]
    u_names = [f"tau_m_{j}" for j in model.joint_names]
    r_names = [f"q_r_{j}" for j in model.joint_names] + [f"qd_r_{j}" for j in model.joint_names]
    C, D = np.eye(2 * n), np.zeros((2 * n, n))
    plant = control.ss(A, B, C, D, inputs=u_names, outputs=names, states=names)
    plant_d = None if period is None else control.sample_system(plant, period, method="zoh")
    closed = closed_d = None
    if K is not None:
        closed = control.ss(A - B @ K, B @ K, C, np.zeros((2 * n, 2 * n)), inputs=r_names, outputs=names,
                            states=names)
        if plant_d is not None:
            Ad, Bd = np.asarray(plant_d.A), np.asarray(plant_d.B)
            closed_d = control.ss(Ad - Bd @ K, Bd @ K, C, np.zeros((2 * n, 2 * n)), period, inputs=r_names,
                                  outputs=names, states=names)
    return Linearisation(q, qd, qdd, tau_m, A, B, K, period, plant, plant_d, closed, closed_d)


def _mode(p: complex) -> tuple[float, float]:
    wn = abs(p)
    return wn, (-p.real / wn if wn > 0 else 1.0)


def compare_with_per_joint(model, dyn, lin: Linearisation, kp, kd) -> dict:
    """The coupled closed loop's poles beside the paper's per-joint design at the same point.

    Per joint k (eq. 6): ``J_eff,k(q*) s^2 + K_D,k s + K_P,k`` with J_eff of eq. (4)
    (``effective_inertia``), from :func:`sdt_sym.control.tuning.closed_loop_check`.
    Coupled: the eigenvalues of ``lin.closed``'s A, each with |p| and -Re p / |p| (for a
    real pole its rate, not a natural frequency: an overdamped mode has two real poles whose
    product is its omega_n^2), and the loop's undamped natural frequencies, the square roots
    of the eigenvalues of the stiffness ``-A_cl[n:, :n]`` (``(D + diag(J_m r^2))^-1 (diag(K_P
    r^2) + dtau/dq)``, which are the per-joint omega_n when the chain is decoupled).
    Returns ``{"per_joint": [(omega_n [rad/s], zeta), ...] per joint, "coupled": [(pole,
    |pole|, zeta), ...] sorted by |pole|, "natural_frequencies": [rad/s, ascending],
    "spectral_radius": of the discrete loop or None, "coupling": max |d_jk / (r_j r_k)| /
    sqrt(J_eff,j J_eff,k), j != k, at q*}``.
    """
    from sdt_sym.control.tuning import closed_loop_check

    if lin.closed is None:
        raise ValueError(f"{model.name}: compare_with_per_joint needs a linearisation with gains")
    jeff = dyn.effective_inertia(lin.q)
    per = []
    for k in range(model.n):
        c = closed_loop_check(float(kp[k]), float(kd[k]), float(jeff[k]))
        per.append((c.omega_n, c.zeta))
    poles = np.linalg.eigvals(np.asarray(lin.closed.A))
    coupled = sorted(((complex(p), *_mode(complex(p))) for p in poles), key=lambda x: (x[1], x[0].imag))
    n = model.n
    stiff = np.linalg.eigvals(-np.asarray(lin.closed.A)[n:, :n])
    natural = sorted(float(np.sqrt(abs(x))) * (1.0 if x.real >= 0 else -1.0) for x in stiff)
    rho = None
    if lin.closed_discrete is not None:
        rho = float(np.max(np.abs(np.linalg.eigvals(np.asarray(lin.closed_discrete.A)))))
    r, jm, _ = _drive(model)
    Dm = dyn.mass_matrix(lin.q) / np.outer(r, r) + np.diag(jm)
    off = np.abs(Dm - np.diag(np.diag(Dm)))
    coupling = float(np.max(off / np.sqrt(np.outer(np.diag(Dm), np.diag(Dm))))) if model.n > 1 else 0.0
    return {"per_joint": per, "coupled": coupled, "natural_frequencies": natural, "spectral_radius": rho,
            "coupling": coupling}
