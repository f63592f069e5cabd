"""Fit the SDT's link masses and inertias to the paper's Table 1 (J_eff,max).

The paper does not publish its CAD mass properties, only the effective
inertias they produce along its typical motion (Table 1).  This procedure picks
mass properties for the bundled ``sdt`` model that reproduce J_eff,max along the
bundled ``typical`` motion, as close to a plausible nominal design as possible:

* kept fixed (design choices, documented in ``sdt.toml``): the geometry, every
  centre of mass, the actuators;
* fitted: per link the mass and the principal moments of inertia about the centre
  of mass (tensor diagonal in the link frame);
* constraints: masses and moments within [0.3, 3] times the nominal design,
  the triangle inequalities ``I_a + I_b >= I_c`` with a 1 % margin for thickness
  (physical consistency), and for
  every joint ``max_t J_eff,k(q(t)) = J_eff,max`` of Table 1 (samples every 50 ms);
* objective: the squared relative deviation from the nominal design, plus a soft
  pull of the J_eff variation of joints 2 and 3 toward Table 1's (the variation
  of joint 1 follows from that of joint 2 for a balanced gondola, and joint 4's
  d_44 is constant, so both are reported, not fitted).

Everything d_kk depends on is linear in these parameters (the COMs being fixed),
so each step is a small QP; IPOPT (through CasADi) solves it.  The max over the
motion is an inequality at every sample plus an equality at the current argmax
sample, repeated until the max equals the target to 1e-6.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy as sp

from .dynamics import derive
from .model import RobotModel, load_model
from .runtime.trajectory import load_motion, sample
from .runtime.tuning import PAPER_TABLE1

__all__ = ["Calibration", "calibrate", "write_calibrated"]

_NAMES = ("mass", "xx", "yy", "zz")

#: The nominal SDT design the fit stays close to: masses [kg] and principal
#: moments about the COM [kg m^2] in each link's frame.  An arm with counterweight
#: of about 3 t and 3 m radius; a yaw ring, a roll ring and a cabin with seat,
#: displays and pilot, of the size the paper's torque motors (2380 and 1350 N m)
#: are chosen for.  The fit changes these; the file records the result.
NOMINAL_SDT = {
    "planetary": {"mass": 3000.0, "xx": 600.0, "yy": 5200.0, "zz": 5500.0},
    "yaw": {"mass": 700.0, "xx": 700.0, "yy": 1300.0, "zz": 700.0},
    "roll": {"mass": 450.0, "xx": 350.0, "yy": 500.0, "zz": 300.0},
    "pitch": {"mass": 420.0, "xx": 220.0, "yy": 190.0, "zz": 250.0},
}
#: A real body has thickness: I_a + I_b - I_c = 2 int c^2 dm > 0.  Keep it at least
#: this fraction of the moments' sum, so rounding cannot break the inequality.
TRIANGLE_MARGIN = 0.01


@dataclass(frozen=True)
class Calibration:
    params: dict[str, dict[str, float]]          # joint -> {"mass", "xx", "yy", "zz"} (rounded)
    nominal: dict[str, dict[str, float]]
    jeff_max: list[float]
    jeff_min: list[float]
    target_max: list[float]
    iterations: int

    def report(self) -> str:
        lines = ["joint        J_eff,max target   ours        rel. error   variation paper   ours"]
        for k, name in enumerate(self.params):
            var = (self.jeff_max[k] - self.jeff_min[k]) / self.jeff_max[k]
            lines.append(f"{name:12s} {self.target_max[k]:14.5g}  {self.jeff_max[k]:10.5g}  "
                         f"{self.jeff_max[k] / self.target_max[k] - 1:+10.2e}   "
                         f"{PAPER_TABLE1[k]['variation']:8.2f} %  {100 * var:7.2f} %")
        lines.append("")
        lines.append("joint        mass [kg]  xx [kg m^2]  yy [kg m^2]  zz [kg m^2]   (nominal in brackets)")
        for name, p in self.params.items():
            nom = self.nominal[name]
            lines.append(f"{name:12s} " + "  ".join(f"{p[x]:8.1f} [{nom[x]:g}]" for x in _NAMES))
        return "\n".join(lines)


def _linear_jeff(model: RobotModel):
    """J_eff,k(q) = b_k + a_k(q) . p for the fitted parameters p (4 per link)."""
    ds = derive(model, symbolic_inertia=True, closed_form=True)
    syms = ds.parameters
    p = sp.symbols(f"p0:{4 * model.n}", real=True)
    sub = {}
    for i, j in enumerate(model.joints):
        m, xx, yy, zz = p[4 * i: 4 * i + 4]
        c = np.array(j.link.com)
        Ic = sp.diag(xx, yy, zz)
        cc = sp.Matrix(c)
        Io = Ic + m * (cc.dot(cc) * sp.eye(3) - cc * cc.T)
        s = syms[10 * i: 10 * i + 10]
        vals = [m, m * c[0], m * c[1], m * c[2], Io[0, 0], Io[1, 1], Io[2, 2], Io[0, 1], Io[0, 2], Io[1, 2]]
        sub.update({sym: sp.nsimplify(v) if isinstance(v, float) else v for sym, v in zip(s, vals)})
    jeff = ds.effective_inertia.xreplace(sub)
    A = jeff.jacobian(sp.Matrix(p))
    b = jeff.xreplace({x: 0 for x in p})
    fA = sp.lambdify([list(ds.q)], A, "numpy", cse=True)
    fb = sp.lambdify([list(ds.q)], b, "numpy", cse=True)
    return fA, fb


def calibrate(model: RobotModel | str = "sdt", motion: str = "typical", max_iter: int = 20,
              nominal: dict[str, dict[str, float]] | None = None) -> Calibration:
    """Run the fit; deterministic for a given geometry, nominal design and motion.

    The model file supplies the geometry, the centres of mass and the actuators;
    its current masses and moments are not used, so re-running reproduces them.
    """
    import casadi as ca

    model = load_model(model) if isinstance(model, str) else model
    n = model.n
    traj = sample(load_motion(motion, model.joint_names), model.joint_names)
    Q = traj.q[::50]                                     # 50 ms: J_eff changes over seconds
    fA, fb = _linear_jeff(model)
    A = np.stack([np.asarray(fA(q), dtype=float) for q in Q])      # (K, n, 4n)
    b = np.stack([np.asarray(fb(q), dtype=float).ravel() for q in Q])   # (K, n)
    nominal = NOMINAL_SDT if nominal is None else nominal
    p0 = np.array([nominal[j.name][x] for j in model.joints for x in _NAMES])
    target = np.array([row["jeff_max"] for row in PAPER_TABLE1[:n]])
    var_target = np.array([row["variation"] / 100 for row in PAPER_TABLE1[:n]])

    K = Q.shape[0]
    x = ca.SX.sym("x", 4 * n)                            # p = p0 * x (scaled)
    p_of_x = p0 * x
    Jx = [ca.mtimes(ca.DM(A[:, k, :]), p_of_x) + b[:, k] for k in range(n)]    # every sample, linear in x
    tri = []
    for i in range(n):                                    # triangle inequalities on the moments
        xx, yy, zz = (p_of_x[4 * i + 1 + a] for a in range(3))
        margin = TRIANGLE_MARGIN * (xx + yy + zz)
        tri += [xx + yy - zz - margin, yy + zz - xx - margin, xx + zz - yy - margin]
    pk = p0.copy()
    for it in range(1, max_iter + 1):
        J = np.einsum("knp,p->kn", A, pk) + b
        if it > 1 and np.all(np.abs(J.max(axis=0) / target - 1) <= 1e-6):
            break
        imax, imin = J.argmax(axis=0), J.argmin(axis=0)
        g = [Jx[k] for k in range(n)] + [Jx[k][int(imax[k])] for k in range(n)] + tri
        lbg = np.concatenate([np.full(K * n, -np.inf), target, np.zeros(len(tri))])
        ubg = np.concatenate([np.repeat(target, K), target, np.full(len(tri), np.inf)])
        obj = ca.sumsqr(x - 1)
        for k in (1, 2):                                  # soft pull of joints 2, 3 variations
            if k < n:
                obj += 10.0 * (1 - Jx[k][int(imin[k])] / target[k] - var_target[k]) ** 2
        solver = ca.nlpsol("fit", "ipopt", {"x": x, "f": obj, "g": ca.vertcat(*g)},
                           {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                            "ipopt.tol": 1e-12})
        res = solver(x0=pk / p0, lbx=0.3, ubx=3.0, lbg=lbg, ubg=ubg)
        pk = p0 * np.array(res["x"]).ravel()
    params = {j.name: {x_: round(float(pk[4 * i + a]), 1) for a, x_ in enumerate(_NAMES)}
              for i, j in enumerate(model.joints)}
    # report on the full-rate motion with the rounded values
    pr = np.array([params[j.name][x_] for j in model.joints for x_ in _NAMES])
    Jfull = np.stack([np.asarray(fA(q), dtype=float) @ pr + np.asarray(fb(q), dtype=float).ravel()
                      for q in traj.q[::2]])
    return Calibration(params=params, nominal=nominal, jeff_max=list(Jfull.max(axis=0)),
                       jeff_min=list(Jfull.min(axis=0)), target_max=list(target), iterations=it)


def write_calibrated(path: Path, cal: Calibration) -> str:
    """Put the fitted values into a model file, keeping its comments and layout."""
    text = Path(path).read_text()
    for name, p in cal.params.items():
        block = re.search(rf'(\[\[joint\]\]\s*\nname = "{re.escape(name)}".*?)(?=\n\[\[|\n\[structure|\Z)', text,
                          re.S)
        if not block:
            raise ValueError(f"{path}: joint '{name}' not found")
        seg = block.group(1)
        seg2 = re.sub(r"(?m)^mass = [^\n#]*?(\s*#.*)?$", lambda m: f"mass = {p['mass']}" + (m.group(1) or ""),
                      seg, count=1)
        seg2 = re.sub(r"(?m)^inertia = \{[^}]*\}",
                      f"inertia = {{ xx = {p['xx']}, yy = {p['yy']}, zz = {p['zz']} }}", seg2, count=1)
        text = text.replace(seg, seg2)
    return text
