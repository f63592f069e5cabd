"""PD gains from effective inertia and the structural-resonance rule (eqs. 4, 6-8).

For joint k, motor side, with ``J_eff,k(q) = J_mk + d_kk(q) / r_k^2`` (eq. 4):

.. math::

    W(s) = \\frac{K_P + K_D s}{J_{eff} s^2 + K_D s + K_P}           \\quad (6)

    K_D = 2 \\sqrt{K_P J_{eff,max}}                                  \\quad (7)

    K_{P,max} = J_{eff,max}\\, \\omega_r^2 / 4                       \\quad (8)

(8) puts the closed loop's natural frequency at J_eff,max exactly at omega_r / 2;
(7) makes it critically damped there and overdamped at every smaller inertia.
At smaller inertia the natural frequency ``sqrt(K_P / J_eff)`` rises, so with
(8) the rule ``omega_n <= omega_r / 2`` holds at J_eff,max only.  ``rule =
"everywhere"`` takes K_P from J_eff,min instead, which keeps omega_n <= omega_r / 2
at every inertia along the motion (and K_D from (7) keeps zeta >= 1).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sdt_sym.version import require

__all__ = ["JointTuning", "closed_loop_check", "gains", "tune", "tuning_result", "worst_case_inertia"]

def gains(jeff_max: float, omega_r: float, jeff_for_kp: float | None = None) -> tuple[float, float]:
    """``(K_P, K_D)`` from eqs. (8) and (7); K_P from ``jeff_for_kp`` if given."""
    kp = (jeff_max if jeff_for_kp is None else jeff_for_kp) * omega_r**2 / 4
    kd = 2 * math.sqrt(kp * jeff_max)
    return kp, kd


@dataclass(frozen=True)
class LoopCheck:
    """Closed loop (6) at one inertia, from python-control's poles."""

    jeff: float
    poles: tuple[complex, complex]
    omega_n: float          # sqrt(p1 p2) = sqrt(K_P / J)
    zeta: float             # -(p1 + p2) / (2 omega_n) = K_D / (2 sqrt(K_P J))
    oscillatory: bool       # complex poles


def closed_loop_check(kp: float, kd: float, jeff: float) -> LoopCheck:
    """W(s) of eq. (6) built with python-control; omega_n and zeta from its poles."""
    require("control", "control", needed_for="checking the closed loop")
    import control

    W = control.tf([kd, kp], [jeff, kd, kp])
    p = np.sort_complex(control.poles(W))
    wn = math.sqrt(abs(p[0] * p[1]))
    zeta = float(-(p[0] + p[1]).real / (2 * wn))
    oscillatory = bool(abs(p[0].imag) > 1e-9 * wn)
    return LoopCheck(jeff, (complex(p[0]), complex(p[1])), wn, zeta, oscillatory)


@dataclass(frozen=True)
class JointTuning:
    name: str
    jeff_max: float
    jeff_min: float
    variation: float        # (max - min) / max, a fraction
    kp: float
    kd: float
    omega_n_max: float      # at jeff_min, rad/s
    omega_n_at_jmax: float  # at jeff_max, rad/s
    zeta_min: float         # at jeff_max
    t_jmax: float           # time of the maximum along the motion, s
    t_jmin: float

    def as_dict(self) -> dict:
        return asdict(self)


def tune(jeff: np.ndarray, t: np.ndarray, joint_names, omega_r: float, rule: str = "paper") -> list[JointTuning]:
    """Tuning of every joint from J_eff sampled along a motion, shape (K, n).

    ``rule``: ``"paper"`` (K_P from J_eff,max, eq. 8, the paper's Table 1) or
    ``"everywhere"`` (K_P from J_eff,min, so omega_n <= omega_r / 2 at every inertia).
    """
    if rule not in ("paper", "everywhere"):
        raise ValueError(f"rule must be 'paper' or 'everywhere', not {rule!r}")
    jeff = np.asarray(jeff, dtype=float)
    if not np.all(np.isfinite(jeff)) or np.any(jeff <= 0):
        raise ValueError("effective inertia must be finite and positive along the motion")
    out = []
    for k, name in enumerate(joint_names):
        col = jeff[:, k]
        imax, imin = int(np.argmax(col)), int(np.argmin(col))
        jmax, jmin = float(col[imax]), float(col[imin])
        kp, kd = gains(jmax, omega_r, jmin if rule == "everywhere" else None)
        at_min, at_max = closed_loop_check(kp, kd, jmin), closed_loop_check(kp, kd, jmax)
        out.append(JointTuning(name, jmax, jmin, (jmax - jmin) / jmax, kp, kd, at_min.omega_n, at_max.omega_n,
                               min(at_min.zeta, at_max.zeta), float(t[imax]), float(t[imin])))
    return out


def worst_case_inertia(dynamics, q_limits, samples: int = 200_000, seed: int = 1, polish: bool = True
                       ) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """Max and min of every J_eff,k over the whole joint range, and where they occur.

    Dense seeded sampling of the configuration space (angles of unlimited joints
    in [-pi, pi]), batch-evaluated once in the compiled C for all joints, then
    each extreme polished by IPOPT (CasADi) on the serialized effective-inertia
    function within the limits.  Returns ``(jmax, jmin, q_at_max, q_at_min)``
    per joint, in model order.
    """
    n = dynamics.n
    rng = np.random.default_rng(seed)
    lo = np.array([max(a, -math.pi) for a, _ in q_limits])
    hi = np.array([min(b, math.pi) for _, b in q_limits])
    Q = lo + (hi - lo) * rng.random((samples, n))
    J = dynamics.effective_inertia(Q)
    if polish:
        require("control", "casadi", needed_for="the worst case over the joint range (IPOPT)")
        import casadi as ca

        from sdt_sym.runtime.loader import CasadiFunctions

        f = CasadiFunctions(dynamics.directory, dynamics.manifest).functions["effective_inertia"]
        x = ca.MX.sym("q", n)
        jx = f(x)
        lbx = [a if math.isfinite(a) else -1e19 for a, _ in q_limits]
        ubx = [b if math.isfinite(b) else 1e19 for _, b in q_limits]
    out = []
    for k in range(n):
        qmax, qmin = Q[np.argmax(J[:, k])].copy(), Q[np.argmin(J[:, k])].copy()
        if polish:
            for sign, start in ((-1.0, "max"), (1.0, "min")):
                x0 = qmax if start == "max" else qmin
                solver = ca.nlpsol("s", "ipopt", {"x": x, "f": sign * jx[k]},
                                   {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
                xs = np.array(solver(x0=x0, lbx=lbx, ubx=ubx)["x"]).ravel()
                val = float(dynamics.effective_inertia(xs)[k])
                if start == "max" and val >= dynamics.effective_inertia(qmax)[k]:
                    qmax = xs
                if start == "min" and val <= dynamics.effective_inertia(qmin)[k]:
                    qmin = xs
        out.append((float(dynamics.effective_inertia(qmax)[k]), float(dynamics.effective_inertia(qmin)[k]),
                    qmax, qmin))
    return out


def tuning_result(model, traj, dyn, rule: str, worst_case: bool) -> dict:
    """The tuning of a motion as the JSON document `sdt-gen tune --json` writes: what was
    computed for this model, nothing else (:mod:`sdt_sym.paper.report` adds the paper's
    Table 1 beside it for the paper's machine)."""
    if model.lowest_natural_frequency is None:
        raise ValueError(f"{model.source}: [structure] lowest_natural_frequency is needed for tuning")
    omega_r = model.lowest_natural_frequency
    jeff = dyn.effective_inertia(traj.q)
    rows = tune(jeff, traj.t, model.joint_names, omega_r, rule)
    doc = {"model": model.name, "motion": traj.motion, "scenario": traj.scenario.name, "rule": rule,
           "omega_r": omega_r, "joints": []}
    whole = worst_case_inertia(dyn, [j.q_limits for j in model.joints]) if worst_case else None
    for k, r in enumerate(rows):
        d = {"name": r.name, "jeff_max": r.jeff_max, "jeff_min": r.jeff_min, "variation": r.variation,
             "kp": r.kp, "kd": r.kd, "omega_n_max": r.omega_n_max, "zeta_min": r.zeta_min,
             "omega_n_at_jeff_max": r.omega_n_at_jmax, "t_jeff_max": r.t_jmax, "t_jeff_min": r.t_jmin}
        if whole:
            jmax, jmin, qmax, qmin = whole[k]
            d["whole_range"] = {"jeff_max": jmax, "jeff_min": jmin, "variation": (jmax - jmin) / jmax,
                                "q_at_max": list(qmax), "q_at_min": list(qmin)}
        doc["joints"].append(d)
    return doc
