"""SymPy expressions -> CasADi SX functions with named inputs and outputs.

The conversion walks each expression DAG once (hash-consed, iterative), so
subexpressions that SymPy shares stay shared in CasADi; CasADi's own ``cse`` then
merges what is left.  Rationals become the correctly rounded double.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca
import sympy as sp

from sdt_sym.symbolic.dynamics import joint_symbols as _joint_symbols
from sdt_sym.model.robot import RobotModel

__all__ = ["API_FUNCTIONS", "FunctionSpec", "PARAMETRIC_FUNCTIONS", "build_functions", "function_keys",
           "parametric_functions", "regressor_functions", "sympy_to_sx"]

#: The functions of a model's parametric library (:func:`parametric_functions`), built on demand.
PARAMETRIC_FUNCTIONS = ("parametric_motor_forward_dynamics",)

#: The generated functions of every model, in order; ``point_<name>`` follow per point.
API_FUNCTIONS = ("inverse_dynamics", "mass_matrix", "coriolis_coefficients", "velocity_terms", "gravity_torques",
                 "forward_dynamics", "motor_forward_dynamics", "drive_terms", "load_torque", "effective_inertia",
                 "inverse_dynamics_derivatives", "forward_dynamics_derivatives",
                 "motor_inverse_dynamics_derivatives", "motor_forward_dynamics_derivatives",
                 "regressor", "motor_regressor", "base_regressor")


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

    ``inputs`` and ``outputs`` are ``(name, shape)``, each input with its own length.
    Every output is a flat column in row-major order of its shape, in the CasADi
    function as in the C emitted from it (:func:`_fn` makes it so for any shape).
    """

    key: str                      # API name, e.g. "inverse_dynamics"
    function: ca.Function         # named "<robot>_cs_<key>"
    inputs: tuple[tuple[str, tuple[int, ...]], ...]
    outputs: tuple[tuple[str, tuple[int, ...]], ...]
    doc: str
    #: What the C is emitted from when it differs from ``function``: the same outputs
    #: followed by the ``L D L^T`` pivots, which the C wrapper checks (every pivot > 0,
    #: else the mass matrix is not positive definite) and does not return.  The
    #: serialized functions (the CasADi fallback) stay ``function``.
    c_function: ca.Function | None = None
    #: The C is the joint-lane kernel (:mod:`sdt_sym.codegen.joint_lanes`) instead of CasADi's
    #: code of ``c_function``, which stays what the kernel computes (with its pivots).
    kernel: object | None = None

    @property
    def c_name(self) -> str:
        return self.function.name()

    @property
    def emitted(self) -> ca.Function:
        return self.c_function if self.c_function is not None else self.function

    @property
    def n_pivots(self) -> int:
        return int(self.emitted.numel_out(self.emitted.n_out() - 1)) if self.c_function is not None else 0


def _row_major(y: ca.SX, shape: tuple[int, ...], what: str) -> ca.SX:
    """``y`` as one column in row-major order of ``shape``.

    CasADi stores (and its C writes) a matrix column by column; the API's arrays
    are row-major.  A matrix output is given in its own shape (rows x columns) and
    transposed before it is flattened, so the C buffer is row-major whatever the
    shape, symmetric or not; a vector is a column; an output of three or more
    dimensions (h_ijk) is given already flattened, row-major.
    """
    size = math.prod(shape)
    if len(shape) == 2:
        if tuple(y.shape) != tuple(shape):
            raise ValueError(f"{what}: a {shape[0]} x {shape[1]} output given as {y.shape[0]} x {y.shape[1]}")
        return ca.vec(y.T)
    if tuple(y.shape) != (size, 1):
        raise ValueError(f"{what}: an output of shape {shape} must be a column of {size}, not {y.shape}")
    return y


def _fn(prefix: str, key: str, ins: list[tuple[str, ca.SX]], outs: list[tuple[str, ca.SX, tuple[int, ...]]],
        doc: str, pivots=None) -> FunctionSpec:
    """The :class:`FunctionSpec` of one function: every output row-major (:func:`_row_major`),
    every input a column of its own length."""
    for nm, x in ins:
        if x.shape[1] != 1:
            raise ValueError(f"{key}: input {nm} must be a column, not {x.shape[0]} x {x.shape[1]}")
    outs = [(nm, _row_major(y, shape, f"{key}: {nm}"), shape) for nm, y, shape in outs]
    # densify: CasADi leaves structurally-zero entries of a sparse output unwritten
    name = f"{prefix}_cs_{key}"
    if len(outs) > 1:
        # one cse over every output, so what they share (a derivative's blocks) is computed once
        joint = ca.cse(ca.vertcat(*[y for _, y, _ in outs]))
        parts, at = [], 0
        for _, y, _ in outs:
            parts.append(joint[at:at + y.numel()])
            at += y.numel()
    else:
        parts = [ca.cse(y) for _, y, _ in outs]
    f = ca.Function(name, [x for _, x in ins], [ca.densify(p) for p in parts],
                    [nm for nm, _ in ins], [nm for nm, _, _ in outs])
    cf = None
    if pivots is not None:
        # one cse over outputs and pivots together, so the pivots are the solve's own nodes
        both = ca.cse(ca.vertcat(*[ca.vec(y) for _, y, _ in outs], _vec(pivots)))
        parts, at = [], 0
        for _, y, _ in outs:
            parts.append(both[at:at + y.numel()])
            at += y.numel()
        cf = ca.Function(name, [x for _, x in ins], [ca.densify(p) for p in parts] + [ca.densify(both[at:])],
                         [nm for nm, _ in ins], [nm for nm, _, _ in outs] + ["pivots"])
    return FunctionSpec(key, f, tuple((nm, (x.numel(),)) for nm, x in ins),
                        tuple((nm, shape) for nm, _, shape in outs), doc, cf)


def _instructions(ins: list[ca.SX], out: ca.SX) -> int:
    return ca.Function("candidate", ins, [ca.cse(out)]).n_instructions()


def _matrix(v: ca.SX, rows: int, cols: int) -> ca.SX:
    """The ``rows x cols`` matrix whose row-major entries are the column ``v``."""
    return ca.reshape(v, cols, rows).T


def _vec(xs) -> ca.SX:
    return ca.vertcat(*[ca.SX(x) if not isinstance(x, ca.SX) else x for x in xs])


def build_functions(model: RobotModel, closed=None, kernel_instructions: int | None = None
                    ) -> tuple[list[FunctionSpec], dict[str, str]]:
    """The CasADi functions of the product API for one model, and the form each took.

    Every function has a traced-recursion form (:mod:`sdt_sym.codegen.trace`:
    Newton-Euler, composite rigid bodies, ``L D L^T``).  Where ``closed`` holds the
    exact closed forms ``(D, h, g)`` (:func:`sdt_sym.symbolic.dynamics.closed_forms`), those
    are candidates too, and each function takes whichever form needs fewer
    instructions after common-subexpression elimination; the forms are returned
    by API name ("closed" or "recursive"; composed functions name their parts).

    inverse_dynamics (eq. 1), mass_matrix (d_jk), coriolis_coefficients (h_ijk),
    velocity_terms (tau_v = sum_ij h_ijk qd_i qd_j), gravity_torques (g_k),
    forward_dynamics (eq. 1 solved for qdd), motor_forward_dynamics (rotors
    reflected), drive_terms (D and the bias tau_v + g), load_torque (eq. 3, motor
    side), effective_inertia (eq. 4, motor side) and point_<name> kinematics.

    Keys of the candidate forms: ``M`` (D), ``h`` (h_ijk), ``tau_v`` (velocity
    terms), ``g``, ``bias`` (tau_v + g) and ``tau``.

    ``kernel_instructions``: a forward-dynamics derivative whose straight-line form has at least
    that many instructions is emitted as the joint-lane kernel in C (default
    :data:`sdt_sym.codegen.joint_lanes.KERNEL_INSTRUCTIONS`).
    """
    from sdt_sym.codegen.trace import Trace, christoffel, ldlt_solve

    n, name = model.n, model.name
    q, qd, qdd, tau = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd", "tau"))
    tr = Trace(model)
    T = tr.joint_transforms(q)
    rec = {
        "M": _vec(x for row in tr.crba(q, T=T) for x in row),
        "g": _vec(tr.rnea(q, None, None, T=T)),
        "tau_v": _vec(tr.rnea(q, qd, None, gravity=False, T=T)),
        "bias": _vec(tr.rnea(q, qd, None, T=T)),
        "tau": _vec(tr.rnea(q, qd, qdd, T=T)),
    }
    rec["h"] = christoffel(rec["M"], q, n)
    forms: dict[str, str] = {}
    chosen = dict(rec)
    if closed is not None:
        D, hc, gc = closed
        qs, _, _ = _joint_symbols(n)
        smap = {qs[i]: q[i] for i in range(n)}

        def conv(exprs) -> ca.SX:
            return ca.vertcat(*sympy_to_sx(list(exprs), smap))

        cl = {"M": conv(D[r, c] for r in range(n) for c in range(n)),
              "g": conv(gc),
              "h": conv(hc[i, j, k] for i in range(n) for j in range(n) for k in range(n))}
        hk = [ca.reshape(cl["h"][k::n], n, n) for k in range(n)]     # (i, j) of each k, symmetric
        cl["tau_v"] = _vec(ca.mtimes(qd.T, ca.mtimes(hk[k], qd)) for k in range(n))
        cl["bias"] = cl["tau_v"] + cl["g"]
        Mc = ca.reshape(cl["M"], n, n)
        cl["tau"] = ca.mtimes(Mc, qdd) + cl["bias"]
        ins = {"M": [q], "g": [q], "h": [q], "tau_v": [q, qd], "bias": [q, qd], "tau": [q, qd, qdd]}
        for key in cl:
            if _instructions(ins[key], cl[key]) < _instructions(ins[key], rec[key]):
                chosen[key] = cl[key]
                forms[key] = "closed"
    form = {key: forms.get(key, "recursive") for key in rec}

    M, bias = chosen["M"], chosen["bias"]
    Mrows = [[M[r * n + c] for c in range(n)] for r in range(n)]
    qdd_fd, piv_fd = ldlt_solve(Mrows, [tau[k] - bias[k] for k in range(n)], pivots=True)
    qdd_fd = _vec(qdd_fd)
    r = [j.actuator.gear_ratio for j in model.joints]
    jm = [j.actuator.rotor_inertia for j in model.joints]
    bm = [j.actuator.viscous_friction for j in model.joints]
    # The drive train's plant: eq. (1) with the rotors reflected, driven by motor torques.
    # (D + diag(J_m r^2)) qdd + tau_v + g + diag(B r^2) qd = r tau_m
    taum = ca.SX.sym("tau_m", n)
    Mp = [[Mrows[i][k] + (jm[i] * r[i] ** 2 if i == k else 0.0) for k in range(n)] for i in range(n)]
    qdd_motor, piv_motor = ldlt_solve(Mp, [r[k] * taum[k] - bm[k] * r[k] ** 2 * qd[k] - bias[k] for k in range(n)],
                                      pivots=True)
    qdd_motor = _vec(qdd_motor)
    tau_id = chosen["tau"]
    tl = _vec((tau_id[k] - M[k * n + k] * qdd[k]) / r[k] for k in range(n))
    jeff = _vec(jm[k] + M[k * n + k] / r[k] ** 2 for k in range(n))
    unit = " or ".join(sorted({j.type.force_unit for j in model.joints}, key=len, reverse=True))

    specs = [
        _fn(name, "inverse_dynamics", [("q", q), ("qd", qd), ("qdd", qdd)], [("tau", tau_id, (n,))],
            f"Joint torques of eq. (1), tau = D(q) qdd + sum_ij h_ijk qd_i qd_j + g(q) [{unit}]."),
        _fn(name, "mass_matrix", [("q", q)], [("M", _matrix(M, n, n), (n, n))],
            "Inertia matrix D(q), d_jk, row-major n x n [kg m^2, kg m, kg]."),
        _fn(name, "coriolis_coefficients", [("q", q)], [("h", chosen["h"], (n, n, n))],
            "Coriolis/centrifugal coefficients h_ijk(q), row-major (i, j, k) [kg m^2, kg m, kg]."),
        _fn(name, "velocity_terms", [("q", q), ("qd", qd)], [("tau_v", chosen["tau_v"], (n,))],
            f"Velocity torques tau_v = sum_ij h_ijk qd_i qd_j [{unit}]."),
        _fn(name, "gravity_torques", [("q", q)], [("g", chosen["g"], (n,))], f"Gravity torques g_k(q) [{unit}]."),
        _fn(name, "forward_dynamics", [("q", q), ("qd", qd), ("tau", tau)], [("qdd", qdd_fd, (n,))],
            "Joint accelerations from eq. (1): qdd = D^-1 (tau - tau_v - g) by L D L^T [rad/s^2 or m/s^2].",
            pivots=piv_fd),
        _fn(name, "motor_forward_dynamics", [("q", q), ("qd", qd), ("tau_m", taum)], [("qdd", qdd_motor, (n,))],
            "Joint accelerations of the drive train driven by motor torques tau_m [N m], rotors reflected: "
            "(D + diag(J_m r^2)) qdd + tau_v + g + diag(B r^2) qd = r tau_m [rad/s^2 or m/s^2].", pivots=piv_motor),
        _fn(name, "drive_terms", [("q", q), ("qd", qd)], [("M", _matrix(M, n, n), (n, n)), ("bias", bias, (n,))],
            f"Inertia matrix D(q), row-major, and bias torques tau_v + g [{unit}], sharing one evaluation "
            "of the trigonometry: the terms a simulation's own solver needs."),
        _fn(name, "load_torque", [("q", q), ("qd", qd), ("qdd", qdd)], [("tl", tl, (n,))],
            "Load torque of eq. (3), motor side: (tau_k - d_kk qdd_k) / r_k [N m]."),
        _fn(name, "effective_inertia", [("q", q)], [("jeff", jeff, (n,))],
            "Effective inertia of eq. (4), motor side: J_m,k + d_kk / r_k^2 [kg m^2]."),
    ]
    forms_out = {
        "inverse_dynamics": form["tau"], "mass_matrix": form["M"], "coriolis_coefficients": form["h"],
        "velocity_terms": form["tau_v"], "gravity_torques": form["g"],
        "forward_dynamics": f"ldlt({form['M']} D, {form['bias']} tau_v + g)",
        "motor_forward_dynamics": f"ldlt({form['M']} D, {form['bias']} tau_v + g)",
        "drive_terms": f"{form['M']} D, {form['bias']} tau_v + g",
        "load_torque": f"{form['tau']} tau, {form['M']} D", "effective_inertia": f"{form['M']} D",
    }
    dspecs, dforms = _derivative_functions(model, tr, T, q, qd, qdd, tau, taum, tau_id, rec["tau"], form["tau"], Mrows,
                                           qdd_fd, qdd_motor, r, jm, bm, unit, kernel_instructions)
    specs += dspecs
    forms_out.update(dforms)
    specs += regressor_functions(model, q, qd, qdd)
    forms_out.update({s.key: "recursive" for s in specs[-3:]})
    frames = tr.frames(q, T=T)
    for pt in model.points:
        R, o = frames[model.joint_index(pt.link)]
        p = _vec(o[r_] + sum(R[r_][c] * pt.position[c] for c in range(3)) for r_ in range(3))
        J = ca.jacobian(p, q)
        v = ca.mtimes(J, qd)
        a = ca.mtimes(J, qdd) + ca.mtimes(ca.jacobian(v, q), qd)
        specs.append(_fn(name, f"point_{pt.name}", [("q", q), ("qd", qd), ("qdd", qdd)],
                         [("pos", p, (3,)), ("vel", v, (3,)), ("acc", a, (3,))],
                         f"Position [m], velocity [m/s] and acceleration [m/s^2] of point "
                         f"'{pt.name}' in the base frame."))
        forms_out[f"point_{pt.name}"] = "recursive"
    return specs, forms_out


def _smallest(ins: list[ca.SX], candidates: dict[str, ca.SX]) -> tuple[str, ca.SX]:
    """The candidate (name, expression) with the fewest instructions after CSE."""
    counts = {nm: _instructions(ins, e) for nm, e in candidates.items()}
    best = min(counts, key=counts.get)
    return best, candidates[best]


def _rows(rows) -> ca.SX:
    """The SX matrix of nested lists of rows."""
    return ca.vertcat(*[ca.horzcat(*row) for row in rows])


def _derivative_functions(model, tr, T, q, qd, qdd, tau, taum, tau_id, tau_rec, tau_form, Mrows, qdd_fd, qdd_m, r, jm,
                          bm, unit, kernel_instructions=None):
    """The derivatives of the dynamics, each in the form of fewest instructions.

    dtau/dq and dtau/dqd are CasADi's derivatives of the inverse dynamics, both blocks
    in forward mode (``jacobian``) or reverse mode (one ``gradient`` per row), of
    the closed form (SymPy's expansion converted) and of the traced Newton-Euler
    pass, or the analytical recursion of Carpentier and Mansard traced the same way
    (:meth:`sdt_sym.codegen.trace.Trace.rnea_derivatives`), whichever needs the
    fewest instructions.  The forward dynamics' derivatives use the identity
    (Carpentier and Mansard 2018)

    .. math::  \\frac{\\partial \\ddot q}{\\partial x} = -D^{-1}
               \\frac{\\partial \\tau}{\\partial x}\\Big|_{\\ddot q = FD(q, \\dot q, \\tau)},
               \\qquad \\frac{\\partial \\ddot q}{\\partial \\tau} = D^{-1}

    with one ``L D L^T`` factorisation of D and two triangular solves per column;
    the whole jacobian of the traced solve is the other candidate.  The motor side
    (the drive train of ``motor_forward_dynamics``): ``D_m = D + diag(J_m r^2)``,
    ``r tau_m = D_m qdd + tau_v + g + diag(B r^2) qd``.
    """
    from sdt_sym.codegen.trace import ldlt_factor, ldlt_substitute

    n, name = model.n, model.name

    def blocks(t: ca.SX, ins) -> tuple[str, ca.SX, ca.SX]:
        cand = {}
        for label, expr in (("closed", t), ("recursive", tau_rec)) if t is not tau_rec else (("recursive", t),):
            for mode in ("forward", "reverse"):
                if mode == "forward":
                    jq, jqd = ca.jacobian(expr, q), ca.jacobian(expr, qd)
                else:
                    gr = [ca.gradient(expr[k], ca.vertcat(q, qd)) for k in range(n)]
                    jq = ca.vertcat(*[g_[:n].T for g_ in gr])
                    jqd = ca.vertcat(*[g_[n:].T for g_ in gr])
                cand[f"{label} {mode}"] = ca.vertcat(ca.vec(jq), ca.vec(jqd))
        # the analytical recursion of Carpentier and Mansard, traced like Newton-Euler
        aq, aqd = tr.rnea_derivatives(q, qd, qdd, T=T)
        cand["recursive analytical"] = ca.vertcat(ca.vec(_rows(aq)), ca.vec(_rows(aqd)))
        best, e = _smallest(ins, cand)
        return best, ca.reshape(e[:n * n], n, n), ca.reshape(e[n * n:], n, n)

    id_form, dq, dqd = blocks(tau_id, [q, qd, qdd])
    Mm = [[Mrows[i][k] for k in range(n)] for i in range(n)]

    def solved(Mx_rows, qdd_expr, extra_qd, scale):
        """``((dqdd/dq, dqdd/dqd, dqdd/du), pivots)`` of ``Mx qdd = diag(scale) u - bias - diag(extra_qd) qd``
        at ``qdd = qdd_expr``, by the identity with one factorisation of ``Mx``."""
        L, piv = ldlt_factor(Mx_rows)
        dq_at = ca.substitute(dq, qdd, qdd_expr)
        dqd_at = ca.substitute(dqd, qdd, qdd_expr) + ca.diag(ca.SX(extra_qd))

        def solve_cols(A, sign):
            return ca.horzcat(*[_vec(ldlt_substitute(L, piv, [sign * A[k, c] for k in range(n)])) for c in range(n)])
        ident = ca.SX(ca.DM.eye(n))
        du = solve_cols(ident, 1.0)
        du = ca.horzcat(*[du[:, c] * scale[c] for c in range(n)])
        identity = (solve_cols(dq_at, -1.0), solve_cols(dqd_at, -1.0), du)
        return identity, piv

    # forward dynamics, joint side
    (fq, fqd, ft), piv_fd = solved(Mm, qdd_fd, [0.0] * n, [1.0] * n)
    cand_fd = {"identity": ca.vertcat(ca.vec(fq), ca.vec(fqd), ca.vec(ft)),
               "jacobian": ca.vertcat(ca.vec(ca.jacobian(qdd_fd, q)), ca.vec(ca.jacobian(qdd_fd, qd)),
                                      ca.vec(ca.jacobian(qdd_fd, tau)))}
    # the same identity with D and tau_v + g from the analytical pass itself (d_ij = S_i^T I^C_j S_j)
    _, _, Dw, bw = tr.rnea_derivatives(q, qd, None, T=T, dynamics=True)
    qdd_w = _vec(ldlt_substitute(*ldlt_factor(Dw), [tau[k] - bw[k] for k in range(n)]))
    (wq, wqd, wt), piv_w = solved(Dw, qdd_w, [0.0] * n, [1.0] * n)
    cand_fd["identity, analytical D"] = ca.vertcat(ca.vec(wq), ca.vec(wqd), ca.vec(wt))
    fd_form, e = _smallest([q, qd, tau], cand_fd)
    if fd_form == "identity, analytical D":
        piv_fd = piv_w
    fq, fqd, ft = (ca.reshape(e[k * n * n:(k + 1) * n * n], n, n) for k in range(3))
    # motor side
    Mp = [[Mrows[i][k] + (jm[i] * r[i] ** 2 if i == k else 0.0) for k in range(n)] for i in range(n)]
    Mpmat = ca.vertcat(*[ca.horzcat(*row) for row in Mp])
    (mq, mqd, mt), piv_m = solved(Mp, qdd_m, [bm[k] * r[k] ** 2 for k in range(n)], r)
    Mpw = [[Dw[i][k] + (jm[i] * r[i] ** 2 if i == k else 0.0) for k in range(n)] for i in range(n)]
    qdd_mw = _vec(ldlt_substitute(*ldlt_factor(Mpw), [r[k] * taum[k] - bm[k] * r[k] ** 2 * qd[k] - bw[k]
                                                      for k in range(n)]))
    (mwq, mwqd, mwt), piv_mw = solved(Mpw, qdd_mw, [bm[k] * r[k] ** 2 for k in range(n)], r)
    m_form, e = _smallest([q, qd, taum], {"identity": ca.vertcat(ca.vec(mq), ca.vec(mqd), ca.vec(mt)),
                                          "identity, analytical D": ca.vertcat(ca.vec(mwq), ca.vec(mwqd),
                                                                               ca.vec(mwt))})
    mq, mqd, mt = (ca.reshape(e[k * n * n:(k + 1) * n * n], n, n) for k in range(3))
    if m_form == "identity, analytical D":
        piv_m = piv_mw
    rinv = ca.diag(ca.SX([1.0 / x for x in r]))
    tq, tqd = ca.mtimes(rinv, dq), ca.mtimes(rinv, dqd + ca.diag(ca.SX([bm[k] * r[k] ** 2 for k in range(n)])))
    tqdd = ca.mtimes(rinv, Mpmat)
    tqdd_w = ca.mtimes(rinv, _rows(Mpw))            # D from the analytical pass's composites
    mid_form, e = _smallest([q, qd, qdd], {"D": ca.vertcat(ca.vec(tq), ca.vec(tqd), ca.vec(tqdd)),
                                           "analytical D": ca.vertcat(ca.vec(tq), ca.vec(tqd), ca.vec(tqdd_w))})
    tqdd = tqdd if mid_form == "D" else tqdd_w
    jform = f"{id_form} derivatives of tau"
    specs = [
        _fn(name, "inverse_dynamics_derivatives", [("q", q), ("qd", qd), ("qdd", qdd)],
            [("dtau_dq", dq, (n, n)), ("dtau_dqd", dqd, (n, n))],
            f"Derivatives of the inverse dynamics, row-major n x n, entry (i, j) = d tau_i / d x_j: "
            f"dtau/dq [{unit} per rad or m], dtau/dqd [{unit} per rad/s or m/s]; dtau/dqdd is D "
            "(mass_matrix)."),
        _fn(name, "forward_dynamics_derivatives", [("q", q), ("qd", qd), ("tau", tau)],
            [("dqdd_dq", fq, (n, n)), ("dqdd_dqd", fqd, (n, n)), ("dqdd_dtau", ft, (n, n))],
            "Derivatives of forward_dynamics, row-major n x n, entry (i, j) = d qdd_i / d x_j: dqdd/dq [1/s^2], "
            "dqdd/dqd [1/s], dqdd/dtau = D^-1 [1/(kg m^2), 1/(kg m) or 1/kg].", pivots=piv_fd),
        _fn(name, "motor_inverse_dynamics_derivatives", [("q", q), ("qd", qd), ("qdd", qdd)],
            [("dtaum_dq", tq, (n, n)), ("dtaum_dqd", tqd, (n, n)), ("dtaum_dqdd", tqdd, (n, n))],
            "Derivatives of the motor torques that drive the train of motor_forward_dynamics, "
            "tau_m = ((D + diag(J_m r^2)) qdd + tau_v + g + diag(B r^2) qd) / r, row-major n x n, entry (i, j) = "
            "d tau_m,i / d x_j [N m per rad, per rad/s, per rad/s^2 (or per m, m/s, m/s^2)]."),
        _fn(name, "motor_forward_dynamics_derivatives", [("q", q), ("qd", qd), ("tau_m", taum)],
            [("dqdd_dq", mq, (n, n)), ("dqdd_dqd", mqd, (n, n)), ("dqdd_dtaum", mt, (n, n))],
            "Derivatives of motor_forward_dynamics, row-major n x n, entry (i, j) = d qdd_i / d x_j: dqdd/dq "
            "[1/s^2], dqdd/dqd [1/s], dqdd/dtau_m = (D + diag(J_m r^2))^-1 diag(r) [1/(kg m^2) or 1/(kg m)].",
            pivots=piv_m),
    ]
    forms = {"inverse_dynamics_derivatives": f"{tau_form} tau, {id_form}",
             "forward_dynamics_derivatives": "jacobian of ldlt" if fd_form == "jacobian" else f"{fd_form} ({jform})",
             "motor_inverse_dynamics_derivatives": f"{tau_form} tau, {id_form}"
                                                   + (", analytical D" if mid_form != "D" else ""),
             "motor_forward_dynamics_derivatives": f"{m_form} ({jform})"}
    # the C of a long chain's forward-dynamics derivatives: the joint-lane kernel (its straight-line
    # form, serialized for the CasADi fallback, outgrows the instruction cache)
    from sdt_sym.codegen.joint_lanes import KERNEL_INSTRUCTIONS, JointLanes, bodies_function, kernel_trace

    bodies = None
    threshold = KERNEL_INSTRUCTIONS if kernel_instructions is None else kernel_instructions
    for at, key, u in ((1, "forward_dynamics_derivatives", tau), (3, "motor_forward_dynamics_derivatives", taum)):
        # the straight-line form's instruction count, as the manifest gives it
        if specs[at].function.n_instructions() < threshold:
            continue
        bodies = bodies or bodies_function(model, tr, q, T)
        drive = ((tuple(jm[k] * r[k] ** 2 for k in range(n)), tuple(bm[k] * r[k] ** 2 for k in range(n)), tuple(r))
                 if u is taum else ())
        b = ca.SX.sym("bodies", bodies.numel_out(0))
        fq_, fqd_, fu_, piv_ = kernel_trace(n, b, qd, u, model.gravity, *drive)
        spec = specs[at]
        both = ca.cse(ca.vertcat(*[_vec(x for row in blk for x in row) for blk in (fq_, fqd_, fu_)], _vec(piv_)))
        parts = [ca.densify(both[k * n * n:(k + 1) * n * n]) for k in range(3)] + [ca.densify(both[3 * n * n:])]
        traced = ca.Function(f"{spec.c_name}_traced", [b, qd, u], parts, ["bodies", "qd", spec.inputs[2][0]],
                             [nm for nm, _ in spec.outputs] + ["pivots"])
        specs[at] = replace(spec, kernel=JointLanes(key, bodies, u is taum, *drive, traced=traced))
        forms[key] = f"joint lanes in C; CasADi: {forms[key]}"
    return specs, forms


def regressor_functions(model: RobotModel, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> list[FunctionSpec]:
    """The dynamics linear in the standard parameters pi (:mod:`sdt_sym.codegen.regressor`).

    ``regressor(q, qd, qdd) -> Y`` (n x 10n): tau = Y pi_L, eq. (1), pi_L the links'
    parameters; ``motor_regressor -> Y_m`` (n x 13n): tau_m = Y_m pi, eq. (2) with
    Coulomb friction; ``base_regressor -> Y_b`` (n x n_b): tau_m = Y_b pi_b, the
    independent columns of Y_m (:func:`sdt_sym.codegen.regressor.base_parameters`).
    All row-major (:func:`_row_major`), traced Newton-Euler.
    """
    from sdt_sym.codegen.regressor import base_parameters, regressors

    n, name = model.n, model.name
    Y, Ym = regressors(model, q, qd, qdd)
    Yf = ca.Function("Ym", [q, qd, qdd], [Y, Ym])
    bp = base_parameters(model, Yf)
    Yb = Ym[:, list(bp.independent)]
    unit = " or ".join(sorted({j.type.force_unit for j in model.joints}, key=len, reverse=True))
    ins = [("q", q), ("qd", qd), ("qdd", qdd)]
    return [
        _fn(name, "regressor", ins, [("Y", Y, (n, 10 * n))],
            f"Regressor of eq. (1), row-major n x 10n: tau = Y pi_L [{unit}], pi_L per link (m, m c_x, m c_y, "
            "m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz) in the link's own frame, inertia about its origin "
            "[kg, kg m, kg m^2]."),
        _fn(name, "motor_regressor", ins, [("Y_m", Ym, (n, 13 * n))],
            "Motor-side regressor of eq. (2) with Coulomb friction, row-major n x 13n: tau_m = Y_m pi [N m], "
            "pi = pi_L, then per joint rotor inertia J_m [kg m^2], viscous B [N m s/rad], Coulomb F_c [N m]."),
        _fn(name, "base_regressor", ins, [("Y_b", Yb, (n, bp.count))],
            f"Base regressor, row-major n x {bp.count}: tau_m = Y_b pi_b [N m], the independent columns of "
            "Y_m; pi_b = P pi as the manifest's base_parameters give."),
    ]


def parametric_functions(model: RobotModel) -> list[FunctionSpec]:
    """The model's plant with its links' inertial parameters as an input, for studies
    that vary them (the sweep, calibration, identification).

    ``parametric_motor_forward_dynamics(q, qd, tau_m, p)``: ``motor_forward_dynamics``
    with the bodies' ``(m, mc, I)`` about each joint frame's origin taken from ``p``
    (:data:`sdt_sym.codegen.trace.PARAMS_PER_LINK` per link, in
    :func:`sdt_sym.codegen.trace.body_vector`'s order) instead of the model's numbers;
    the drive train's numbers (gear ratios, rotor inertias, viscous friction) stay
    the model's.  Traced recursions (:meth:`sdt_sym.codegen.trace.Trace.parametric`),
    the ``L D L^T`` pivots checked in C as in the product's forward dynamics.
    """
    from sdt_sym.codegen.trace import Trace, ldlt_solve

    n, name = model.n, model.name
    tr, p = Trace.parametric(model)
    q, qd, taum = (ca.SX.sym(s, n) for s in ("q", "qd", "tau_m"))
    T = tr.joint_transforms(q)
    M = tr.crba(q, T=T)
    bias = tr.rnea(q, qd, None, T=T)
    r = [j.actuator.gear_ratio for j in model.joints]
    jm = [j.actuator.rotor_inertia for j in model.joints]
    bm = [j.actuator.viscous_friction for j in model.joints]
    # (D(q; p) + diag(J_m r^2)) qdd + tau_v(q, qd; p) + g(q; p) + diag(B r^2) qd = r tau_m
    Mp = [[M[i][k] + (jm[i] * r[i] ** 2 if i == k else 0.0) for k in range(n)] for i in range(n)]
    qdd, piv = ldlt_solve(Mp, [r[k] * taum[k] - bm[k] * r[k] ** 2 * qd[k] - bias[k] for k in range(n)], pivots=True)
    return [_fn(name, "parametric_motor_forward_dynamics", [("q", q), ("qd", qd), ("tau_m", taum), ("p", p)],
                [("qdd", _vec(qdd), (n,))],
                "Joint accelerations of the drive train as motor_forward_dynamics, with the links' inertial "
                "parameters p (m [kg], m c [kg m], I about the joint frame's origin [kg m^2], 10 per link, "
                "joint-frame axes) as an input [rad/s^2 or m/s^2].", pivots=piv)]
