"""Numeric-structure dynamics: Newton-Euler, CRBA and LDL^T traced in CasADi SX.

For chains whose closed forms are not compact (fixed angles that are not
multiples of pi/2, joint offsets, many joints) expanding SymPy polynomials costs
minutes and yields more operations than the recursion it came from.  Here the
recursive algorithms run once on CasADi SX symbols instead, with the model's
numbers as constants: the result is the same function (to rounding) with the
operation count of the recursion, built in a fraction of a second.

Frames and conventions are those of :mod:`sdt_sym.symbolic.kinematics`: joint i moves its
rotated frame J_i by its type's motion (``Rz(q_i)`` revolute, ``Tz(q_i)`` prismatic,
``Rz(q_i) Tz(pitch q_i)`` helical: :class:`sdt_sym.model.joints.JointType`) after the
fixed placement ``X_i`` from J_{i-1}; bodies carry ``(m, mc = m c, I)`` (mass, first
moment of mass, inertia) about the J_i origin in J_i axes.  Exact multiples of pi/2 stay exact (0 and +/-1), so
CasADi drops the terms they cancel.

* inverse dynamics: recursive Newton-Euler (Luh, Walker and Paul 1980; Craig
  eqs. 6.45-6.53), extended to any motion about and along z;
* mass matrix: composite rigid body algorithm (Walker and Orin 1982, method 3;
  Featherstone 2008, ch. 6);
* forward dynamics: the mass matrix factored as ``L D L^T`` (Featherstone 2008,
  sec. 6.5), then two triangular solves;
* Coriolis coefficients h_ijk: Christoffel symbols of the first kind of D by
  CasADi's forward-mode derivatives of the CRBA trace.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from sdt_sym.symbolic.dynamics import newton_euler
from sdt_sym.model.kinematics import inertia_about, placement_matrix, shift_body
from sdt_sym.model.robot import Angle, RobotModel, joint_placements
from sdt_sym.symbolic.vec3 import Rotation, add as _add, cross as _cross, mtv as _mtv, mv as _mv

__all__ = ["PARAMS_PER_LINK", "Trace", "body_vector", "christoffel", "ldlt_factor", "ldlt_solve", "ldlt_substitute"]

#: Inertial parameters of one link in a parametric :class:`Trace`, in this order:
#: m, mc_x, mc_y, mc_z (the first moment of mass), I_xx, I_yy, I_zz, I_xy, I_xz, I_yz
#: (about the joint frame J_i's origin, in its axes).
PARAMS_PER_LINK = 10


def _compose(ops) -> tuple[list[list[float]], list[float]]:
    """``x_parent = R x_child + p`` of a product of elementary placements, as nested lists
    (:func:`sdt_sym.model.kinematics.placement_matrix`, exact 0 and +/-1 at multiples of pi/2)."""
    T = placement_matrix(ops)
    return T[:3, :3].tolist(), T[:3, 3].tolist()


@dataclass(frozen=True)
class Body:
    """Inertial parameters about the J_i origin in J_i axes (numbers)."""

    m: float
    mc: list[float]          # first moment of mass m c
    I: list[list[float]]


def bodies(model: RobotModel, posts) -> list[Body]:
    out = []
    for j, (R, p) in zip(model.joints, posts):
        m = j.link.mass
        c = list(j.link.com)
        I_L = inertia_about(m, c, [list(r) for r in j.link.inertia])        # about the link frame's origin
        out.append(Body(*shift_body(m, [m * x for x in c], I_L, R, p)))
    return out


def body_vector(b: Body) -> list:
    """A body's :data:`PARAMS_PER_LINK` parameters in the order a parametric :class:`Trace` reads them."""
    I = b.I
    return [b.m, *b.mc, I[0][0], I[1][1], I[2][2], I[0][1], I[0][2], I[1][2]]


def _parametric_bodies(p, n: int) -> list[Body]:
    """Bodies whose parameters are the entries of ``p`` (:data:`PARAMS_PER_LINK` per link)."""
    bs = []
    for k in range(n):
        v = [p[PARAMS_PER_LINK * k + i] for i in range(PARAMS_PER_LINK)]
        bs.append(Body(v[0], [v[1], v[2], v[3]], [[v[4], v[7], v[8]], [v[7], v[5], v[9]], [v[8], v[9], v[6]]]))
    return bs


def canonical(jtype, pre, post) -> tuple[tuple, tuple, Angle]:
    """The same joint with as much as possible moved into its motion.

    ``Rz`` and ``Tz`` commute with a motion along or about z, so trailing ones of
    ``pre`` move to the front of ``post``; for a joint that rotates the leading ``Rz``
    of ``post`` then become an offset of the joint angle (``Rz(q) Rz(t) = Rz(q + t)``).
    What is left between two motions of a DH chain is then ``Tz Tx Rx`` (standard)
    or ``Tz Rx Tx`` (modified): a rotation about x alone, whose products cost
    less than a full rotation's.
    """
    pre, post = list(pre), list(post)
    while pre and pre[-1][0] in ("rz", "tz"):
        post.insert(0, pre.pop())
    offset = Angle()
    if jtype.rotates:
        lead = []
        while post and post[0][0] in ("rz", "tz"):
            op = post.pop(0)
            if op[0] == "rz":
                offset = Angle(offset.pi_coeff + op[1].pi_coeff, offset.const + op[1].const)
            else:
                lead.append(op)
        post = lead + post
    return tuple(pre), tuple(post), offset


class _Rotation(Rotation):
    """``R = R_X Rz(q)`` of one joint (``R_X`` alone for a joint that does not rotate).

    Products with a vector go through the constant ``R_X`` and the 2x2 turn
    separately when ``R_X`` is sparse (a DH twist), else through ``R`` formed once.
    """

    def __init__(self, RX, cs):
        self.RX, self.cs = RX, cs
        self.split = cs is not None and sum(1 for row in RX for x in row if x != 0.0) <= 5
        if cs is None:
            super().__init__([list(r) for r in RX])
        else:
            c, s = cs
            super().__init__([[row[0] * c + row[1] * s, row[1] * c - row[0] * s, row[2]] for row in RX])

    def mv(self, v):
        if not self.split:
            return super().mv(v)
        c, s = self.cs
        return _mv(self.RX, [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

    def mtv(self, v):
        if not self.split:
            return super().mtv(v)
        c, s = self.cs
        u = _mtv(self.RX, v)
        return [c * u[0] + s * u[1], c * u[1] - s * u[0], u[2]]


def _turn(q, offset: Angle):
    """cos and sin of ``q + offset``; a quarter-turn offset permutes them exactly."""
    if offset.const == 0 and (offset.pi_coeff * 2).denominator == 1:
        c, s = ca.cos(q), ca.sin(q)
        return [(c, s), (-s, c), (-c, -s), (s, -c)][int(offset.pi_coeff * 2) % 4]
    a = q + offset.value
    return ca.cos(a), ca.sin(a)


class Trace:
    """The chain's fixed numbers and the traced recursions over SX arguments.

    ``parameters``: the links' inertial parameters instead of the model's numbers,
    :data:`PARAMS_PER_LINK` per link (:func:`body_vector`'s order), any entries that
    index as ``p[i]`` (CasADi SX symbols or expressions of them, numbers): the
    recursions are then functions of them too (:meth:`parametric`).
    """

    def __init__(self, model: RobotModel, parameters=None):
        self.model = model
        self.n = model.n
        self.types = [j.type for j in model.joints]
        pres, posts, self.offsets = zip(*(canonical(jt, pre, post) for jt, (pre, post)
                                          in zip(self.types, joint_placements(model))))
        self.post = [_compose(ops) for ops in posts]
        pre = [_compose(ops) for ops in pres]
        # X_i = post_{i-1} pre_i
        self.X = [pre[0]] + [_compose(tuple(posts[i - 1]) + tuple(pres[i])) for i in range(1, self.n)]
        if parameters is None:
            self.bodies = bodies(model, self.post)
        else:
            size = parameters.numel() if isinstance(parameters, (ca.SX, ca.MX, ca.DM)) else len(parameters)
            if size != PARAMS_PER_LINK * self.n:
                raise ValueError(f"{model.name}: a parametric trace needs {PARAMS_PER_LINK * self.n} "
                                 f"inertial parameters ({PARAMS_PER_LINK} per link), not {size}")
            self.bodies = _parametric_bodies(parameters, self.n)
        self.gravity = [float(x) for x in model.gravity]

    @classmethod
    def parametric(cls, model: RobotModel) -> tuple["Trace", ca.SX]:
        """The trace with every link's inertial parameters a symbol of one SX column
        ``p`` (:data:`PARAMS_PER_LINK` per link), and ``p``."""
        p = ca.SX.sym("p", PARAMS_PER_LINK * model.n)
        return cls(model, parameters=p), p

    # ----------------------------------------------------------------- kinematics
    def joint_transforms(self, q):
        """Per joint ``(R_i, p_i)``: x_{J_{i-1}} = R_i x_{J_i} + p_i at ``q``, ``R_i`` a
        :class:`_Rotation`."""
        out = []
        for i in range(self.n):
            RX, pX = self.X[i]
            jt = self.types[i]
            R = _Rotation(RX, _turn(q[i], self.offsets[i]) if jt.rotates else None)
            if jt.lead == 0.0:
                out.append((R, list(pX)))
            else:
                d = q[i] if jt.lead == 1.0 else jt.lead * q[i]
                out.append((R, [pX[r] + RX[r][2] * d for r in range(3)]))
        return out

    # ----------------------------------------------------------------- RNEA
    def rnea(self, q, qd, qdd, gravity=True, T=None):
        """Joint forces and torques of eq. (1) by one Newton-Euler pass
        (:func:`sdt_sym.symbolic.dynamics.newton_euler`, the sweeps the symbolic pass uses).

        ``qd``, ``qdd`` may be None (zero).  ``T``: joint transforms if already
        traced (shared between functions of the same ``q``).
        """
        T = T or self.joint_transforms(q)
        return newton_euler(T, [(jt, None) for jt in self.types], [(b.m, b.mc, b.I) for b in self.bodies],
                            None if qd is None else [qd[i] for i in range(self.n)],
                            None if qdd is None else [qdd[i] for i in range(self.n)],
                            self.gravity if gravity else [0, 0, 0], 0)

    # ----------------------------------------------------------------- CRBA
    def crba(self, q, T=None):
        """The inertia matrix D(q) (n x n nested lists) by composite rigid bodies.

        .. math::  I^c_i = I_i + {}^iX_{i+1} I^c_{i+1}, \\qquad
                   d_{ij} = S_i^T\\,{}^iX_j\\,(I^c_j S_j),\\ i \\le j
        """
        n = self.n
        T = T or self.joint_transforms(q)
        comp = [None] * n
        for i in reversed(range(n)):
            b = self.bodies[i]
            m, mc, I = b.m, list(b.mc), [list(r) for r in b.I]
            if i + 1 < n:               # add the composite body of the links beyond, moved into J_i
                R, p = T[i + 1]
                m_out, mc_out, I_out = shift_body(*comp[i + 1], R.R, p)
                m, mc, I = m + m_out, _add(mc, mc_out), [[I[r][c] + I_out[r][c] for c in range(3)] for r in range(3)]
            comp[i] = (m, mc, I)
        M = [[None] * n for _ in range(n)]
        for j in range(n):
            f, nn = self.types[j].unit_force(*comp[j], _cross)     # I^c_j S_j: a unit rate of joint j
            for i in range(j, -1, -1):
                M[i][j] = M[j][i] = self.types[i].generalised_force(f, nn)      # S_i^T (n, f)
                if i > 0:
                    R, p = T[i]
                    Rf = R.mv(f)
                    nn = _add(R.mv(nn), _cross(p, Rf))
                    f = Rf
        return M

    # ----------------------------------------------------------------- base-frame bodies
    def base_bodies(self, q, T=None):
        """Per joint ``(S_i, I_i)`` in base-frame spatial vectors (Featherstone 2008, ch. 2, at the
        base origin): the joint's axis ``S_i = (w, v)`` (motion) and its link's spatial inertia
        ``I_i = (m, h, Ib)`` (mass, first moment m c and the 3x3 rotational inertia, all about
        the base origin in base axes), functions of ``q`` alone.  They are what
        :meth:`rnea_derivatives` starts from, and the inputs of the joint-lane kernel
        (:mod:`sdt_sym.codegen.joint_lanes`).
        """
        n = self.n
        T = T or self.joint_transforms(q)
        zero = [0.0, 0.0, 0.0]

        def scale(a, k):
            return [x * k for x in a]

        def dot3(a, b):
            return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

        Rw = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        pw = [0.0, 0.0, 0.0]
        out = []
        for i in range(n):
            Ri, pi = T[i]
            pw = _add(pw, _mv(Rw, pi))
            Rw = [[sum(Rw[r][k] * Ri.R[k][c] for k in range(3)) for c in range(3)] for r in range(3)]
            z = [Rw[0][2], Rw[1][2], Rw[2][2]]
            jt = self.types[i]
            w = z if jt.rotates else zero
            lin = _add(_cross(pw, z) if jt.rotates else zero, scale(z, jt.lead) if jt.lead != 0.0 else zero)
            Si = (w, lin)
            b = self.bodies[i]
            Ib = [[None] * 3 for _ in range(3)]
            cent = _central(b)
            if cent is not None:
                # about the centre of mass (at cw = pw + Rw c), then the parallel axis to the base origin:
                # I_O = Rw I_c Rw^T + m ((cw . cw) E - cw cw^T); hw = m cw, the first moment about the origin
                c_J, Ic = cent
                cw = _add(pw, _mv(Rw, c_J))
                hw = scale(cw, b.m)
                RI = [[sum(Rw[r][k] * Ic[k][l] for k in range(3)) for l in range(3)] for r in range(3)]
                hc = dot3(hw, cw)
                for r in range(3):
                    for c in range(r, 3):
                        x = sum(RI[r][l] * Rw[c][l] for l in range(3)) - hw[r] * cw[c]
                        Ib[r][c] = Ib[c][r] = x + hc if r == c else x
            else:
                hw = _add(scale(pw, b.m), _mv(Rw, b.mc))            # m c in base axes about the base origin
                RI = [[sum(Rw[r][k] * b.I[k][l] for k in range(3)) for l in range(3)] for r in range(3)]
                # parallel axis from J's origin (at pw) to the base origin, symmetric (6 entries):
                # I_O = R I_J R^T - (hw pw^T + pw hw^T - 2 (pw . hw) E) + m (pw pw^T - (pw . pw) E)
                ph, pp, mp = dot3(pw, hw), dot3(pw, pw), scale(pw, b.m)
                for r in range(3):
                    for c in range(r, 3):
                        x = sum(RI[r][l] * Rw[c][l] for l in range(3)) - hw[r] * pw[c] - pw[r] * hw[c] + mp[r] * pw[c]
                        if r == c:
                            x = x + 2.0 * ph - b.m * pp
                        Ib[r][c] = Ib[c][r] = x
            out.append((Si, (b.m, hw, Ib)))
        return out

    # ----------------------------------------------------------------- derivatives
    def rnea_derivatives(self, q, qd, qdd, T=None, dynamics: bool = False):
        """``(dtau/dq, dtau/dqd)`` (n x n nested lists, entry (i, j) = d tau_i / d x_j) by the
        analytical recursion of Carpentier and Mansard (RSS 2018), in base-frame spatial
        vectors (Featherstone 2008, ch. 2: motions (w, v), forces (n, f), at the base origin).

        With S_j the joint's axis, v_j, a_j the bodies' velocities and accelerations (a_0 = -g),
        f_k their net forces, and per joint the composites I^C_j = sum_{k>=j} I_k, F_j =
        sum_{k>=j} f_k and B^C_j = sum_{k>=j} B_k, B_k x = v_k x* I_k x - I_k (v_k x x) + x x* I_k v_k:

        .. math::  c_j = S_j \\times v_{j-1}, \\quad
                   \\psi_j = S_j \\times a_{j-1} - c_j \\times v_{j-1}

        .. math::  \\partial\\tau_i/\\partial q_j = -S_i^T (I^C_i \\psi_j + B^C_i c_j) \\ (j \\le i), \\quad
                   S_i^T (S_j \\times^* F_j - I^C_j \\psi_j - B^C_j c_j) \\ (j > i)

        .. math::  \\partial\\tau_i/\\partial \\dot q_j = S_i^T (B^C_i S_j - 2 I^C_i c_j) \\ (j \\le i), \\quad
                   S_i^T (B^C_j S_j - 2 I^C_j c_j) \\ (j > i)

        (the derivatives of the base-frame quantities of the bodies beyond joint j are their
        spatial cross products with S_j; the terms of the moving frame j - 1 are what
        remains).  ``qdd`` may be None (zero).  With ``dynamics`` it also returns the inertia
        matrix and the joint torques of the same pass, ``d_ij = S_i^T I^C_j S_j`` (i <= j) and
        ``tau_i = S_i^T F_i``: ``(dq, dqd, D, tau)``.
        """
        n = self.n
        T = T or self.joint_transforms(q)
        zero = [0.0, 0.0, 0.0]

        def sub(a, b):
            return [x - y for x, y in zip(a, b)]

        def scale(a, k):
            return [x * k for x in a]

        def dot3(a, b):
            return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

        def mcross(m1, m2):
            return (_cross(m1[0], m2[0]), _add(_cross(m1[0], m2[1]), _cross(m1[1], m2[0])))

        def fcross(m, f):
            return (_add(_cross(m[0], f[0]), _cross(m[1], f[1])), _cross(m[0], f[1]))

        def inert(I, m):
            mass, h, Ib = I
            return (_add(_mv(Ib, m[0]), _cross(h, m[1])), sub(scale(m[1], mass), _cross(h, m[0])))

        def madd(a, b):
            return (_add(a[0], b[0]), _add(a[1], b[1]))

        def msub(a, b):
            return (sub(a[0], b[0]), sub(a[1], b[1]))

        def mscale(a, k):
            return (scale(a[0], k), scale(a[1], k))

        def dot(m, f):
            return dot3(m[0], f[0]) + dot3(m[1], f[1])

        def flat(x):
            return list(x[0]) + list(x[1])

        # base-frame axes and inertias (base_bodies), velocities and accelerations
        S, I, v, a, f = [], [], [], [], []
        vp, ap = (zero, zero), (zero, [-g for g in self.gravity])
        vprev, aprev, c_ = [], [], []
        for i, (Si, Ii) in enumerate(self.base_bodies(q, T)):
            vprev.append(vp)
            aprev.append(ap)
            vi = madd(vp, mscale(Si, qd[i])) if qd is not None else vp
            cj = mcross(Si, vp)                  # c_i = S_i x v_{i-1} = -(v_i x S_i), as S_i x S_i = 0
            c_.append(cj)
            ai = ap
            if qdd is not None:
                ai = madd(ai, mscale(Si, qdd[i]))
            if qd is not None:
                ai = msub(ai, mscale(cj, qd[i]))
            fi = madd(inert(Ii, ai), fcross(vi, inert(Ii, vi)))
            S.append(Si)
            I.append(Ii)
            v.append(vi)
            a.append(ai)
            f.append(fi)
            vp, ap = vi, ai
        # composites, from the tip
        # B_k = Y_k + Hb(h_k), Y_k = X_k + X_k^T with X_k = v_k x* I_k, Hb(h) x = x x* h, h_k = I_k v_k.
        # By blocks (motion (w, v) in, force (n, f) out; [a] the cross-product matrix, I_k = (m, h, Ib)),
        # with [a][b] - [b][a] = [a x b] and [a]^T = -[a]:
        #   Y_k = [[P_k, [u_k]], [-[u_k], 0]],  P_k = [w] Ib - Ib [w] - ([v][h] + [h][v]),  u_k = w x h + m v,
        # so a composite Y^C needs the 6 entries of P^C and the 3 of u^C, not a 6x6 matrix
        IC, PC, uC, hC, F = [None] * n, [None] * n, [None] * n, [None] * n, [None] * n
        for k in reversed(range(n)):
            Ik, vk = I[k], v[k]
            hv = inert(Ik, vk)
            Pk, uk = _symmetric_variation(vk, Ik)
            if k + 1 < n:
                m2, h2, I2 = IC[k + 1]
                # the composite of the links beyond first: CasADi orders its instructions depth first
                # along the first operand, so the running sum stays live rather than every body's terms
                IC[k] = (m2 + Ik[0], _add(h2, Ik[1]), [[I2[r][c] + Ik[2][r][c] for c in range(3)] for r in range(3)])
                PC[k] = [[y + x for x, y in zip(r1, r2)] for r1, r2 in zip(Pk, PC[k + 1])]
                uC[k] = _add(uC[k + 1], uk)
                hC[k] = madd(hC[k + 1], hv)
                F[k] = madd(F[k + 1], f[k])
            else:
                IC[k], PC[k], uC[k], hC[k], F[k] = Ik, Pk, uk, hv, f[k]

        def yc_apply(m, x):            # Y^C_m x = (P^C x_w + u^C x x_v, x_w x u^C)
            return (_add(_mv(PC[m], x[0]), _cross(uC[m], x[1])), _cross(x[0], uC[m]))

        def bc_apply(m, x):            # B^C_m x
            return madd(yc_apply(m, x), fcross(x, hC[m]))

        G = [inert(IC[i], S[i]) for i in range(n)]
        Sf = [flat(S[i]) for i in range(n)]
        # H_i = B^C_i^T S_i = Y^C_i S_i - S_i x* h^C_i (Y symmetric, Hb(h)^T S = -(S x* h)); B^C_i S_i is
        # the same two terms added
        YS = [yc_apply(i, S[i]) for i in range(n)]
        FS = [fcross(S[i], hC[i]) for i in range(n)]
        H = [flat(msub(YS[i], FS[i])) for i in range(n)]
        BS = [madd(YS[i], FS[i]) for i in range(n)]
        psi = []
        for j in range(n):
            cj = c_[j]
            psi.append(msub(mcross(S[j], aprev[j]), mcross(cj, vprev[j])))
        dq = [[None] * n for _ in range(n)]
        dqd = [[None] * n for _ in range(n)]
        for j in range(n):
            Dj = msub(msub(fcross(S[j], F[j]), inert(IC[j], psi[j])), bc_apply(j, c_[j]))
            Dpj = msub(BS[j], mscale(inert(IC[j], c_[j]), 2.0))
            cjf, Sjf = flat(c_[j]), Sf[j]
            for i in range(n):
                if j <= i:
                    dq[i][j] = -(dot(psi[j], G[i]) + sum(H[i][r] * cjf[r] for r in range(6)))
                    dqd[i][j] = sum(H[i][r] * Sjf[r] for r in range(6)) - 2.0 * dot(c_[j], G[i])
                else:
                    dq[i][j] = dot(S[i], Dj)
                    dqd[i][j] = dot(S[i], Dpj)
        if not dynamics:
            return dq, dqd
        D = [[None] * n for _ in range(n)]
        for i in range(n):
            for j in range(i, n):
                D[i][j] = D[j][i] = dot(S[i], G[j])
        return dq, dqd, D, [dot(S[i], F[i]) for i in range(n)]

    # ----------------------------------------------------------------- points
    def frames(self, q, T=None):
        """Base-frame ``(R, p)`` of the link frames L_i at ``q``."""
        T = T or self.joint_transforms(q)
        R = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
        p = [0, 0, 0]
        out = []
        for i in range(self.n):
            Ri, pi = T[i]
            p = _add(p, _mv(R, pi))
            R = [[sum(R[r][k] * Ri.R[k][c] for k in range(3)) for c in range(3)] for r in range(3)]
            Rp, pp = self.post[i]
            out.append(([[sum(R[r][k] * Rp[k][c] for k in range(3)) for c in range(3)] for r in range(3)],
                        _add(p, _mv(R, pp))))
        return out


def _central(b: Body):
    """``(c, I_c)``: a body's centre of mass and its inertia about it (J_i axes) when its
    parameters are numbers with a positive mass, else None.  ``I_c = I - m ((c . c) E - c c^T)``."""
    if not all(isinstance(x, (int, float)) for x in (b.m, *b.mc, *(x for r in b.I for x in r))) or b.m <= 0:
        return None
    c = [x / b.m for x in b.mc]
    cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    return c, [[b.I[r][k] - b.m * ((cc if r == k else 0.0) - c[r] * c[k]) for k in range(3)] for r in range(3)]


def _symmetric_variation(v, I):
    """``(P, u)`` of the symmetric part ``X + X^T = [[P, [u]], [-[u], 0]]`` of ``X = v x* I`` (6x6, motion
    (w, vl) in, force (n, f) out) for the spatial inertia ``I = (m, h, Ib)`` about the origin:
    ``P = [w] Ib - Ib [w] - ([vl][h] + [h][vl])`` (symmetric, nested rows) and ``u = w x h + m vl``.

    (``X = [[[w] Ib - [vl][h], [w][h] + m [vl]], [-[w][h], m [w]]]`` by blocks; its symmetric part
    follows from ``[a]^T = -[a]`` and ``[a][b] - [b][a] = [a x b]``; the lower right block cancels.)
    """
    (w, vl), (m, h, Ib) = v, I
    wIb = [_cross(w, [Ib[0][c], Ib[1][c], Ib[2][c]]) for c in range(3)]       # columns of [w] Ib
    hv = h[0] * vl[0] + h[1] * vl[1] + h[2] * vl[2]
    P = [[None] * 3 for _ in range(3)]
    for r in range(3):
        for c in range(r, 3):
            # ([w] Ib + ([w] Ib)^T) - (h vl^T + vl h^T - 2 (h . vl) E)
            x = wIb[c][r] + wIb[r][c] - (h[r] * vl[c] + vl[r] * h[c])
            P[r][c] = P[c][r] = x + 2.0 * hv if r == c else x
    return P, _add(_cross(w, h), [m * x for x in vl])


def ldlt_factor(M):
    """``(L, piv)`` of ``M = L diag(piv) L^T`` for symmetric positive definite ``M``
    (``L`` unit lower triangular, nested lists; entries above the diagonal None).

    .. math::  piv_j = M_{jj} - \\sum_{k<j} L_{jk}^2 piv_k, \\quad
               L_{ij} = (M_{ij} - \\sum_{k<j} L_{ik} L_{jk} piv_k) / piv_j
    """
    n = len(M)
    L = [[None] * n for _ in range(n)]
    piv = [None] * n
    for j in range(n):
        d = M[j][j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * piv[k]
        piv[j] = d
        inv = 1 / d
        for i in range(j + 1, n):
            v = M[i][j]
            for k in range(j):
                v = v - L[i][k] * L[j][k] * piv[k]
            L[i][j] = v * inv
    return L, piv


def ldlt_substitute(L, piv, b):
    """``x`` with ``L diag(piv) L^T x = b``: the two triangular solves of a factorisation
    from :func:`ldlt_factor`, for one right-hand side ``b``."""
    n = len(b)
    y = list(b)
    for i in range(n):
        for k in range(i):
            y[i] = y[i] - L[i][k] * y[k]
    x = [y[i] / piv[i] for i in range(n)]
    for i in reversed(range(n)):
        for k in range(i + 1, n):
            x[i] = x[i] - L[k][i] * x[k]
    return x


def ldlt_solve(M, b, pivots: bool = False):
    """Solve ``M x = b`` for symmetric positive definite ``M`` by ``L D L^T``
    (:func:`ldlt_factor`, then :func:`ldlt_substitute`).

    The factorisation's diagonal is called ``piv`` here (D is the inertia matrix).
    With ``pivots`` it returns ``(x, [piv_1 .. piv_n])``: ``M`` is positive definite
    exactly when every pivot is positive, which is what the generated C checks
    (the pivots are computed for the solve anyway).
    """
    L, piv = ldlt_factor(M)
    x = ldlt_substitute(L, piv, b)
    return (x, piv) if pivots else x


def christoffel(M: ca.SX, q: ca.SX, n: int) -> ca.SX:
    """h_ijk, row-major (i, j, k), from the row-major D(q) by forward-mode derivatives.

    .. math::  h_{ijk} = \\tfrac12\\left(\\frac{\\partial d_{kj}}{\\partial q_i}
               + \\frac{\\partial d_{ki}}{\\partial q_j} - \\frac{\\partial d_{ij}}{\\partial q_k}\\right)

    (Christoffel symbols of the first kind of D, so that
    ``sum_ij h_ijk qd_i qd_j`` are the velocity torques of eq. (1)).
    """
    dM = ca.jacobian(M, q)          # (n*n, n): row r*n + c, column i: d d_rc / d q_i
    out = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                out.append(0.5 * (dM[k * n + j, i] + dM[k * n + i, j] - dM[i * n + j, k]))
    return ca.vertcat(*out)
