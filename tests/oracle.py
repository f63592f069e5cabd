"""The independent oracle of the compiled controller and engine, in plain numpy (slow).

The controller law of the generated real-time core, written again in numpy from
``<name>_controller.h``, run against the generated drive-train plant
(``motor_forward_dynamics``: eq. 1 with the rotors reflected) integrated by
classical RK4 written again here, the controller sampled once per interpolation
period with a zero-order hold.  A Python loop per step: the tests and the
engine's benchmark compare the C engine against it over short or medium horizons.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdt_sym.runtime.engine import SimulationResult

__all__ = ["ControllerConfig", "controller_step", "rk4", "simulate_nonlinear_reference"]


@dataclass(frozen=True)
class ControllerConfig:
    """Motor-side PD gains, saturation and the feedforward mode (per joint arrays).

    ``feedforward``: a :class:`~sdt_sym.model.options.Feedforward`, or the integer the
    C takes (3 and up: a bad mode, for checking that the C refuses it).
    """

    kp: np.ndarray
    kd: np.ndarray
    rated_torque: np.ndarray        # <= 0: no saturation
    gear_ratio: np.ndarray
    feedforward: int = 0

    @staticmethod
    def for_model(model, kp, kd, feedforward: int = 0) -> ControllerConfig:
        if isinstance(feedforward, bool):
            raise TypeError("feedforward is a Feedforward, not a bool")
        return ControllerConfig(np.asarray(kp, float), np.asarray(kd, float),
                                np.array([j.actuator.rated_torque or 0.0 for j in model.joints]),
                                np.array([j.actuator.gear_ratio for j in model.joints]), int(feedforward))


def controller_step(cfg: ControllerConfig, q_ref, qd_ref, qdd_ref, q, qd, load_torque=None,
                    effective_inertia=None) -> tuple[np.ndarray, int]:
    """The law of ``<name>_controller_step``: motor torques and the saturation mask of
    ``<name>_sim.h`` (bit k for joint k up to joint 30, bit 30 for any joint past it).

    .. math::  \\tau_{m,k} = K_{P,k} r_k (q_{r,k} - q_k) + K_{D,k} r_k (\\dot q_{r,k} - \\dot q_k)
               + \\text{ff}_k

    clipped to the rated torque; ff as :class:`ControllerConfig` says.  ``load_torque``
    and ``effective_inertia`` are the generated eqs. (3) and (4).
    """
    r = cfg.gear_ratio
    u = cfg.kp * r * (np.asarray(q_ref) - q) + cfg.kd * r * (np.asarray(qd_ref) - qd)
    if cfg.feedforward:
        u = u + load_torque(q_ref, qd_ref, qdd_ref)
    if cfg.feedforward == 2:
        u = u + effective_inertia(q_ref) * r * np.asarray(qdd_ref)
    lim = cfg.rated_torque
    hi, lo = (lim > 0) & (u > lim), (lim > 0) & (u < -lim)
    u = np.where(hi, lim, np.where(lo, -lim, u))
    mask = 0
    for k in np.nonzero(hi | lo)[0]:        # the C engine's mask: joints past the 30th share bit 30
        mask |= 1 << min(int(k), 30)
    return u, mask


def simulate_nonlinear_reference(dyn, traj, cfg: ControllerConfig, substeps: int = 1) -> SimulationResult:
    """Closed loop on the nonlinear plant, one Python iteration per period (RK4)."""
    n = traj.q.shape[1]
    q, qd = traj.q[0].copy(), traj.qd[0].copy()
    K = len(traj.t)
    err = np.empty((K - 1, n))
    taus = np.empty((K - 1, n))
    sat = np.empty(K - 1, dtype=int)
    f = dyn.motor_forward_dynamics
    for i in range(K - 1):
        u, sat[i] = controller_step(cfg, traj.q[i], traj.qd[i], traj.qdd[i], q, qd, dyn.load_torque,
                                    dyn.effective_inertia)
        h = (traj.t[i + 1] - traj.t[i]) / substeps
        for _ in range(substeps):
            k1q, k1v = qd, f(q, qd, u)
            k2q, k2v = qd + 0.5 * h * k1v, f(q + 0.5 * h * k1q, qd + 0.5 * h * k1v, u)
            k3q, k3v = qd + 0.5 * h * k2v, f(q + 0.5 * h * k2q, qd + 0.5 * h * k2v, u)
            k4q, k4v = qd + h * k3v, f(q + h * k3q, qd + h * k3v, u)
            q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
            qd = qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        err[i] = traj.q[i + 1] - q
        taus[i] = u
    return SimulationResult(traj.t[1:], err, taus, sat)


def rk4(f, t, x, h):
    """One classical Runge-Kutta step of x' = f(t, x)."""
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
