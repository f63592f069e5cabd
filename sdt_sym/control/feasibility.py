"""Feasibility of a sampled motion: joint limits and the motors' ratings along it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdt_sym.model.motion import Trajectory

__all__ = ["Violation", "check_limits"]


@dataclass(frozen=True)
class Violation:
    """One joint exceeding a limit or a rating during a motion."""

    joint: str
    kind: str            # "qd_max", "qdd_max", "rated_speed", "rated_torque"
    time: float          # first time it happens, s
    peak: float          # worst value over the motion
    limit: float
    unit: str

    def __str__(self) -> str:
        what = {"qd_max": "joint speed", "qdd_max": "joint acceleration",
                "rated_speed": "motor speed", "rated_torque": "motor torque"}[self.kind]
        return (f"joint '{self.joint}': {what} reaches {self.peak:.4g} {self.unit} (first above the limit at "
                f"t = {self.time:.3f} s), above the {self.kind.replace('_', ' ')} {self.limit:.4g} {self.unit}")


def check_limits(traj: Trajectory, model, dynamics) -> list[Violation]:
    """Joint speed and acceleration against the model's qd_max and qdd_max, and
    motor speed ``|r qd|`` and torque against the actuator ratings.

    The motor torque needed is eq. (2) without friction,
    ``tau_m = J_m r qdd + tau / r`` = ``J_eff qdd_m + T^_L`` (eq. 3), with tau from the
    inverse dynamics of the generated model.
    """
    out = []
    tau = dynamics.inverse_dynamics(traj.q, traj.qd, traj.qdd)
    for k, j in enumerate(model.joints):
        r, act = j.actuator.gear_ratio, j.actuator
        series = [("qd_max", np.abs(traj.qd[:, k]), j.qd_max, f"{j.unit}/s"),
                  ("qdd_max", np.abs(traj.qdd[:, k]), j.qdd_max, f"{j.unit}/s^2"),
                  ("rated_speed", np.abs(r * traj.qd[:, k]), act.rated_speed, "rad/s"),
                  ("rated_torque", np.abs(act.rotor_inertia * r * traj.qdd[:, k] + tau[:, k] / r),
                   act.rated_torque, "N m")]
        for kind, x, limit, unit in series:
            if limit is None:
                continue
            over = np.nonzero(x > limit * (1 + 1e-9))[0]
            if over.size:
                out.append(Violation(j.name, kind, float(traj.t[over[0]]), float(x.max()), float(limit), unit))
    return out
