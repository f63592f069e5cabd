"""SymPy expressions -> CasADi SX functions with named inputs and outputs.

The conversion walks each expression DAG once (hash-consed, iterative), so
subexpressions that SymPy shares stay shared in CasADi; CasADi's own ``cse`` then
merges what is left.  Rationals become the correctly rounded double.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import sympy as sp

from ..dynamics import Dynamics

__all__ = ["API_FUNCTIONS", "FunctionSpec", "build_functions", "function_keys", "sympy_to_sx"]

#: The generated functions of every model, in order; ``point_<name>`` follow per point.
API_FUNCTIONS = ("inverse_dynamics", "mass_matrix", "coriolis_coefficients", "velocity_terms", "gravity_torques",
                 "forward_dynamics", "motor_forward_dynamics", "drive_terms", "load_torque", "effective_inertia")


def function_keys(model) -> list[str]:
    """API names of a model's generated functions: :data:`API_FUNCTIONS`, then one per point."""
    return list(API_FUNCTIONS) + [f"point_{p.name}" for p in model.points]


def sympy_to_sx(exprs: list[sp.Expr], symbols: dict[sp.Symbol, ca.SX]) -> list[ca.SX]:
    """Convert SymPy expressions to CasADi SX scalars over ``symbols``."""
    cache: dict[sp.Basic, ca.SX] = dict(symbols)

    def leaf(e: sp.Basic) -> ca.SX:
        if e.is_Rational:
            return ca.SX(e.p / e.q)          # int / int is correctly rounded in Python
        if e.is_Float:
            return ca.SX(float(e))
        if e is sp.pi:
            return ca.SX(float(sp.pi.evalf(20)))
        raise TypeError(f"cannot convert {e!r} ({type(e).__name__}) to CasADi")

    unary = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.exp: ca.exp, sp.log: ca.log,
             sp.Abs: ca.fabs, sp.sqrt: ca.sqrt}
    out = []
    for root in exprs:
        root = sp.sympify(root)
        stack = [(root, False)]
        while stack:
            e, ready = stack.pop()
            if e in cache:
                continue
            if not e.args:
                cache[e] = leaf(e)
                continue
            if not ready:
                stack.append((e, True))
                stack.extend((a, False) for a in e.args if a not in cache)
                continue
            args = [cache[a] for a in e.args]
            if e.is_Add:
                v = args[0]
                for a in args[1:]:
                    v = v + a
            elif e.is_Mul:
                v = args[0]
                for a in args[1:]:
                    v = v * a
            elif e.is_Pow:
                base, expo = e.args
                if expo == 2:
                    v = args[0] * args[0]
                elif expo.is_Integer:
                    v = ca.constpow(args[0], int(expo))
                else:
                    v = args[0] ** args[1]
            elif e.func in unary:
                v = unary[e.func](args[0])
            else:
                raise TypeError(f"cannot convert {e.func.__name__} to CasADi")
            cache[e] = v
        out.append(cache[root])
    return out


@dataclass(frozen=True)
class FunctionSpec:
    """One generated function: the CasADi Function and how the API presents it.

    ``inputs`` and ``outputs`` are ``(name, shape)``; C arrays are row-major.
    """

    key: str                      # API name, e.g. "inverse_dynamics"
    function: ca.Function         # named "<robot>_cs_<key>"
    inputs: tuple[tuple[str, tuple[int, ...]], ...]
    outputs: tuple[tuple[str, tuple[int, ...]], ...]
    doc: str

    @property
    def c_name(self) -> str:
        return self.function.name()


def _fn(prefix: str, key: str, ins: list[tuple[str, ca.SX]], outs: list[tuple[str, ca.SX, tuple[int, ...]]],
        doc: str) -> FunctionSpec:
    # densify: CasADi leaves structurally-zero entries of a sparse output unwritten
    f = ca.Function(f"{prefix}_cs_{key}", [x for _, x in ins], [ca.densify(ca.cse(y)) for _, y, _ in outs],
                    [nm for nm, _ in ins], [nm for nm, _, _ in outs])
    return FunctionSpec(key, f, tuple((nm, (x.numel(),)) for nm, x in ins),
                        tuple((nm, shape) for nm, _, shape in outs), doc)


def build_functions(dyn: Dynamics) -> list[FunctionSpec]:
    """The CasADi functions of the product API for one derived model.

    inverse_dynamics (eq. 1, Newton-Euler nested form), mass_matrix (d_jk),
    coriolis_coefficients (h_ijk), velocity_terms (sum h qd qd), gravity_torques
    (g_k), forward_dynamics (eq. 1 solved for qdd), load_torque (eq. 3, motor side),
    effective_inertia (eq. 4, motor side) and point_<name> kinematics.
    """
    n, name = dyn.n, dyn.model.name
    q, qd, qdd, tau = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd", "tau"))
    smap = {}
    for sy, cx in ((dyn.q, q), (dyn.qd, qd), (dyn.qdd, qdd)):
        for i in range(n):
            smap[sy[i]] = cx[i]

    def conv(exprs) -> ca.SX:
        return ca.vertcat(*sympy_to_sx(list(exprs), smap))

    tau_ne = conv(dyn.tau)
    vel_ne = conv(dyn.velocity_terms_ne)
    zero = ca.SX.zeros(n)

    def cheaper(closed: ca.SX, from_ne: ca.SX, ins: list[ca.SX]) -> ca.SX:
        """The expanded closed form or CasADi AD of the nested Newton-Euler pass,
        whichever takes fewer instructions (both exact; tests check both kinds)."""
        a = ca.Function("a", ins, [ca.cse(closed)]).n_instructions()
        b = ca.Function("b", ins, [ca.cse(from_ne)]).n_instructions()
        return closed if a <= b else from_ne

    M_ne = ca.jacobian(ca.substitute(tau_ne, ca.vertcat(qd), zero), qdd)
    M_ne = ca.substitute(M_ne, qdd, zero)
    M_ne = ca.vertcat(*[M_ne[r, c] for r in range(n) for c in range(n)])            # row-major
    M = cheaper(conv(dyn.mass_matrix[r, c] for r in range(n) for c in range(n)), M_ne, [q])
    g = cheaper(conv(dyn.gravity_torques), ca.substitute(tau_ne, ca.vertcat(qd, qdd), ca.SX.zeros(2 * n)), [q])
    h_ne = [ca.hessian(vel_ne[k], qd)[0] / 2 for k in range(n)]      # h_ijk = (1/2) d2 vel_k / dqd_i dqd_j
    h_ne_vec = ca.vertcat(*[h_ne[k][i, j] for i in range(n) for j in range(n) for k in range(n)])
    h = cheaper(conv(dyn.coriolis_coefficients[i, j, k] for i in range(n) for j in range(n) for k in range(n)),
                ca.substitute(h_ne_vec, qd, zero), [q])
    vel = vel_ne
    r = [j.actuator.gear_ratio for j in dyn.model.joints]
    jm = [j.actuator.rotor_inertia for j in dyn.model.joints]
    Mdiag = ca.vertcat(*[M[k * n + k] for k in range(n)])
    tl = ca.vertcat(*[(tau_ne[k] - Mdiag[k] * qdd[k]) / r[k] for k in range(n)])
    jeff = ca.vertcat(*[jm[k] + Mdiag[k] / r[k] ** 2 for k in range(n)])
    Mmat = ca.reshape(M, n, n).T          # column-major reshape of a row-major vector
    qdd_fd = ca.solve(Mmat, tau - vel - g)
    # The drive train's plant: eq. (1) with the rotors reflected, driven by motor torques.
    # (D + diag(J_m r^2)) qdd + h + g + diag(B r^2) qd = r tau_m
    bm = [j.actuator.viscous_friction for j in dyn.model.joints]
    taum = ca.SX.sym("tau_m", n)
    Mp = Mmat + ca.diag(ca.DM([jm[k] * r[k] ** 2 for k in range(n)]))
    rhs = ca.vertcat(*[r[k] * taum[k] - bm[k] * r[k] ** 2 * qd[k] for k in range(n)]) - vel - g
    qdd_motor = ca.solve(Mp, rhs)

    specs = [
        _fn(name, "inverse_dynamics", [("q", q), ("qd", qd), ("qdd", qdd)], [("tau", tau_ne, (n,))],
            "Joint torques of eq. (1), tau = D(q) qdd + sum_ij h_ijk qd_i qd_j + g(q) [N m]."),
        _fn(name, "mass_matrix", [("q", q)], [("M", M, (n, n))],
            "Inertia matrix D(q), d_jk, row-major n x n [kg m^2]."),
        _fn(name, "coriolis_coefficients", [("q", q)], [("h", h, (n, n, n))],
            "Coriolis/centrifugal coefficients h_ijk(q), row-major (i, j, k) [kg m^2]."),
        _fn(name, "velocity_terms", [("q", q), ("qd", qd)], [("h", vel, (n,))],
            "Velocity torques sum_ij h_ijk qd_i qd_j [N m]."),
        _fn(name, "gravity_torques", [("q", q)], [("g", g, (n,))], "Gravity torques g_k(q) [N m]."),
        _fn(name, "forward_dynamics", [("q", q), ("qd", qd), ("tau", tau)], [("qdd", qdd_fd, (n,))],
            "Joint accelerations from eq. (1): qdd = D^-1 (tau - h - g) [rad/s^2]."),
        _fn(name, "motor_forward_dynamics", [("q", q), ("qd", qd), ("tau_m", taum)], [("qdd", qdd_motor, (n,))],
            "Joint accelerations of the drive train driven by motor torques tau_m [N m], rotors reflected: "
            "(D + diag(J_m r^2)) qdd + h + g + diag(B r^2) qd = r tau_m [rad/s^2]."),
        _fn(name, "drive_terms", [("q", q), ("qd", qd)], [("M", M, (n, n)), ("bias", vel + g, (n,))],
            "Inertia matrix D(q), row-major [kg m^2], and bias torques h + g [N m], sharing one evaluation "
            "of the trigonometry: the terms a simulation's own solver needs."),
        _fn(name, "load_torque", [("q", q), ("qd", qd), ("qdd", qdd)], [("tl", tl, (n,))],
            "Load torque of eq. (3), motor side: (tau_k - d_kk qdd_k) / r_k [N m]."),
        _fn(name, "effective_inertia", [("q", q)], [("jeff", jeff, (n,))],
            "Effective inertia of eq. (4), motor side: J_m,k + d_kk / r_k^2 [kg m^2]."),
    ]
    for pname, pos_expr in dyn.points.items():
        p = conv(pos_expr)
        J = ca.jacobian(p, q)
        v = ca.mtimes(J, qd)
        a = ca.mtimes(J, qdd) + ca.mtimes(ca.jacobian(v, q), qd)
        specs.append(_fn(name, f"point_{pname}", [("q", q), ("qd", qd), ("qdd", qdd)],
                         [("pos", p, (3,)), ("vel", v, (3,)), ("acc", a, (3,))],
                         f"Position [m], velocity [m/s] and acceleration [m/s^2] of point "
                         f"'{pname}' in the base frame."))
    return specs
