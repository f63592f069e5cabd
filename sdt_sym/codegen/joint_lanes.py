"""The forward dynamics' derivatives in C as one pass over the joints held in vector lanes.

``forward_dynamics_derivatives`` and ``motor_forward_dynamics_derivatives`` of a long chain are
the largest functions a model has: straight-line CasADi code of the identity
``dqdd/dx = -D^-1 dtau/dx`` (:func:`sdt_sym.codegen.casadi_export._derivative_functions`) grows
as n^3 and, at seven generic joints (8852 instructions, 77 KiB of machine code), no longer fits
a 64 KiB instruction cache, so it is fetched from the second-level cache at every call.

Their C then takes another form, the *joint-lane kernel* (``templates/joint_lanes.c.j2``):

* CasADi computes, from q alone, each joint's axis S_k and its link's spatial inertia I_k in
  base-frame spatial vectors (:meth:`sdt_sym.codegen.trace.Trace.base_bodies`; about 1400
  instructions at seven joints), written as rows of :func:`lane_count` lanes, joint k in lane k;
* one C kernel, the same for every model but for its constants, runs the analytical recursion
  of Carpentier and Mansard that :meth:`~sdt_sym.codegen.trace.Trace.rnea_derivatives` traces,
  with every per-joint step a few vector operations over all the joints at once; the prefix
  sums over the chain (velocities, accelerations) are masked vector sums that add the terms in
  the running sum's order, the composites' suffix sums scalar; then the ``L D L^T``
  factorisation of D, and the substitutions applied to every column of
  ``[D^-1 | -dtau/dq | -dtau/dqd]`` together.

Its operations are IEEE operations lane by lane in a fixed order and no contraction, so the
portable build (two lanes per instruction; one without GNU C), the VEX code (four, on a
processor with AVX; :data:`sdt_sym.codegen.emit.VEX_TARGET`) and the AVX-512F code (eight, on a
processor with it) give the same bits: each kernel forbids contraction into fused multiply-adds
whatever the flags (GCC's ``optimize("fp-contract=off")``, Clang's pragma), and under
``-ffast-math`` only the portable one is built.  With CasADi's bodies the code that runs is
36-68 KiB, and only one kernel runs, so it stays in the instruction cache.  The serialized
CasADi function (the CasADi fallback, and the manifest's instruction count) stays the
straight-line form; the two agree to rounding (the tests compare them).

A batch of these functions has a lane kernel of its own: each sample's bodies by CasADi's scalar
code, then :func:`kernel_trace`, the kernel's operations joint by joint as CasADi SX in the same
order, from the bodies as symbols, whose instruction list :func:`sdt_sym.codegen.lanes.lane_kernel`
turns into eight-samples-at-once code, so each sample's bits are the scalar C kernel's (some
0.83 us a sample at seven joints against 0.98 us for the scalar kernel; docs/ARCHITECTURE.md).
(A C kernel with eight samples in the lanes of every value was tried first: its values take some
110 KiB at seven joints, past the first-level data cache, and it ran at 1.18 us a sample.)
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["KERNEL_INSTRUCTIONS", "JointLanes", "bodies_function", "bodies_name", "lane_count", "BODY_ROWS"]

#: A forward-dynamics derivative function whose straight-line form has at least this many CasADi
#: instructions is emitted as the joint-lane kernel in C.  Read off ``python -m benchmarks.joint_lanes``
#: (``benchmarks/joint_lanes_results.md``; generic chains of 3 to 8 joints, both forms as built, interleaved):
#: the kernel took 1.04 times the straight-line code's time at 4 joints (3595 instructions), 0.93-0.99
#: at 5 (4870, within the machine's noise), 0.85 at 6 (6716), 0.63 at 7 (8852) and 0.55 at 8 (11311);
#: the SDT's (652 instructions) 3.8 times.
KERNEL_INSTRUCTIONS = 6000

#: Rows of the bodies array: S (6: w, v), m (1), h = m c (3), Ib (6: xx, xy, xz, yy, yz, zz).
BODY_ROWS = 16


def lane_count(n: int) -> int:
    """Lanes of a row: the joints rounded up to a multiple of eight (the AVX-512F code's vector)."""
    return 8 * ((n + 7) // 8)


def bodies_name(model_name: str) -> str:
    """The C name of the CasADi function of the base-frame bodies."""
    return f"{model_name}_cs_joint_bodies"


def bodies_function(model, tr, q: ca.SX, T) -> ca.Function:
    """``bodies(q) -> x`` (:data:`BODY_ROWS` x :func:`lane_count` values, row-major): row r, lane k
    is component r of joint k's axis and inertia (:meth:`Trace.base_bodies`); lanes past the
    chain are zeros."""
    n, lanes = model.n, lane_count(model.n)
    rows = [[] for _ in range(BODY_ROWS)]
    for (w, v), (m, h, Ib) in tr.base_bodies(q, T):
        values = [*w, *v, m, *h, Ib[0][0], Ib[0][1], Ib[0][2], Ib[1][1], Ib[1][2], Ib[2][2]]
        for r, x in enumerate(values):
            rows[r].append(x)
    flat = []
    for row in rows:
        flat += [ca.SX(x) if not isinstance(x, ca.SX) else x for x in row] + [ca.SX(0.0)] * (lanes - n)
    return ca.Function(bodies_name(model.name), [q], [ca.densify(ca.cse(ca.vertcat(*flat)))], ["q"], ["bodies"])


@dataclass(frozen=True)
class JointLanes:
    """One function emitted as the joint-lane kernel: its API key, the CasADi function of the bodies,
    and for the drive train (``motor``) the per-joint constants J_m r^2, B r^2 and r."""

    key: str
    bodies: ca.Function
    motor: bool = False
    jr2: tuple[float, ...] = ()
    br2: tuple[float, ...] = ()
    ratio: tuple[float, ...] = ()
    #: The kernel's operations as CasADi SX (:func:`kernel_trace`) from the bodies, qd and the input,
    #: named ``<entry point>_traced``, outputs row-major then the pivots: what the batch's lane kernel
    #: is made from.
    traced: ca.Function | None = None

    def context(self, cs_name: str) -> dict:
        """What ``templates/joint_lanes.c.j2`` renders of this function."""
        tables = f"Jl_jr2_{self.key}, Jl_br2_{self.key}, Jl_ratio_{self.key}"
        return {"key": self.key, "cs_name": cs_name, "motor": self.motor,
                "input": "tau_m" if self.motor else "tau",
                "jr2": [repr(float(x)) for x in self.jr2], "br2": [repr(float(x)) for x in self.br2],
                "ratio": [repr(float(x)) for x in self.ratio], "constants": tables if self.motor else "0, 0, 0"}


def _inert(I, x):
    """``I x`` of ``templates/joint_lanes.c.j2``'s JL_INERT, one joint: I = (m, h, Ib), Ib as
    (xx, xy, xz, yy, yz, zz), x a motion (w, v) of 6 numbers."""
    m, h, Ib = I
    return [Ib[0] * x[0] + Ib[1] * x[1] + Ib[2] * x[2] + (h[1] * x[5] - h[2] * x[4]),
            Ib[1] * x[0] + Ib[3] * x[1] + Ib[4] * x[2] + (h[2] * x[3] - h[0] * x[5]),
            Ib[2] * x[0] + Ib[4] * x[1] + Ib[5] * x[2] + (h[0] * x[4] - h[1] * x[3]),
            x[3] * m - (h[1] * x[2] - h[2] * x[1]),
            x[4] * m - (h[2] * x[0] - h[0] * x[2]),
            x[5] * m - (h[0] * x[1] - h[1] * x[0])]


def _mcross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0],
            (a[1] * b[5] - a[2] * b[4]) + (a[4] * b[2] - a[5] * b[1]),
            (a[2] * b[3] - a[0] * b[5]) + (a[5] * b[0] - a[3] * b[2]),
            (a[0] * b[4] - a[1] * b[3]) + (a[3] * b[1] - a[4] * b[0])]


def _fcross(a, b):
    return [(a[1] * b[2] - a[2] * b[1]) + (a[4] * b[5] - a[5] * b[4]),
            (a[2] * b[0] - a[0] * b[2]) + (a[5] * b[3] - a[3] * b[5]),
            (a[0] * b[1] - a[1] * b[0]) + (a[3] * b[4] - a[4] * b[3]),
            a[1] * b[5] - a[2] * b[4], a[2] * b[3] - a[0] * b[5], a[0] * b[4] - a[1] * b[3]]


def _yapply(P, u, x):
    return [P[0] * x[0] + P[1] * x[1] + P[2] * x[2] + (u[1] * x[5] - u[2] * x[4]),
            P[1] * x[0] + P[3] * x[1] + P[4] * x[2] + (u[2] * x[3] - u[0] * x[5]),
            P[2] * x[0] + P[4] * x[1] + P[5] * x[2] + (u[0] * x[4] - u[1] * x[3]),
            x[1] * u[2] - x[2] * u[1], x[2] * u[0] - x[0] * u[2], x[0] * u[1] - x[1] * u[0]]


def kernel_trace(n: int, b, qd, u, gravity, jr2=None, br2=None, ratio=None):
    """The joint-lane kernel's operations, joint by joint, as CasADi SX: ``(dqdd/dq, dqdd/dqd,
    dqdd/du, pivots)`` (nested rows, and a list), from ``b``, the bodies as
    :func:`bodies_function` writes them (row r, lane k at ``b[r * lane_count(n) + k]``).

    Every value is the one ``templates/joint_lanes.c.j2`` computes in a lane, by the same IEEE
    operations in the same order (a masked sum's lane is the running sum of its terms, its zeros
    leave it as it is), so the lane kernel CasADi's instruction list gives
    (:func:`sdt_sym.codegen.lanes.lane_kernel`) is the batch of the C kernel, sample by sample to
    the bit.  The bodies are symbols, not the expressions of q they are: CasADi folds a product of
    two constants with a third factor into one (c1 (c2 x) = (c1 c2) x, another rounding), which the
    C, computing on the bodies' values, does not.  ``jr2``, ``br2``, ``ratio``: the drive train's
    constants, or None.
    """
    lanes = lane_count(n)
    S, I = [], []
    for k in range(n):
        x = [b[r * lanes + k] for r in range(BODY_ROWS)]
        S.append(x[0:6])
        I.append((x[6], x[7:10], x[10:16]))
    motor = jr2 is not None
    # velocities and accelerations at qdd = 0: running sums from 0 and from -g
    Vp, V, C, Ap, A0 = [], [], [], [], []
    run = [0.0] * 6
    for k in range(n):
        Vp.append(list(run))
        V.append([run[r] + S[k][r] * qd[k] for r in range(6)])
        run = [run[r] + S[k][r] * qd[k] for r in range(6)]
    run = [0.0, 0.0, 0.0] + [-float(g) for g in gravity]
    for k in range(n):
        C.append(_mcross(S[k], Vp[k]))
        Ap.append(list(run))
        A0.append([run[r] - C[k][r] * qd[k] for r in range(6)])
        run = [run[r] - C[k][r] * qd[k] for r in range(6)]
    hv, f, P, U = [], [], [], []
    for k in range(n):
        hv.append(_inert(I[k], V[k]))
        t6 = _fcross(V[k], hv[k])
        f.append([x + y for x, y in zip(_inert(I[k], A0[k]), t6)])
        w0, w1, w2, v0, v1, v2 = V[k]
        m, (h0, h1, h2), (I00, I01, I02, I11, I12, I22) = I[k]
        hvl = h0 * v0 + h1 * v1 + h2 * v2
        c0x, c0y, c0z = w1 * I02 - w2 * I01, w2 * I00 - w0 * I02, w0 * I01 - w1 * I00
        c1x, c1y, c1z = w1 * I12 - w2 * I11, w2 * I01 - w0 * I12, w0 * I11 - w1 * I01
        c2x, c2y, c2z = w1 * I22 - w2 * I12, w2 * I02 - w0 * I22, w0 * I12 - w1 * I02
        P.append([c0x + c0x - (h0 * v0 + v0 * h0) + 2.0 * hvl, c1x + c0y - (h0 * v1 + v0 * h1),
                  c2x + c0z - (h0 * v2 + v0 * h2), c1y + c1y - (h1 * v1 + v1 * h1) + 2.0 * hvl,
                  c2y + c1z - (h1 * v2 + v1 * h2), c2z + c2z - (h2 * v2 + v2 * h2) + 2.0 * hvl])
        U.append([(w1 * h2 - w2 * h1) + m * v0, (w2 * h0 - w0 * h2) + m * v1, (w0 * h1 - w1 * h0) + m * v2])
    # composites: own + the links beyond, from the tip
    flatI = [[I[k][0], *I[k][1], *I[k][2]] for k in range(n)]
    IC, PC, uC, hC, F = [None] * n, [None] * n, [None] * n, [None] * n, [None] * n
    for k in reversed(range(n)):
        if k == n - 1:
            IC[k], PC[k], uC[k], hC[k], F[k] = list(flatI[k]), list(P[k]), list(U[k]), list(hv[k]), list(f[k])
        else:
            IC[k] = [a + b for a, b in zip(flatI[k], IC[k + 1])]
            PC[k] = [a + b for a, b in zip(P[k], PC[k + 1])]
            hC[k] = [a + b for a, b in zip(hv[k], hC[k + 1])]
            F[k] = [a + b for a, b in zip(f[k], F[k + 1])]
            uC[k] = [a + b for a, b in zip(U[k], uC[k + 1])]
    ICI = [(IC[k][0], IC[k][1:4], IC[k][4:10]) for k in range(n)]
    G = [_inert(ICI[k], S[k]) for k in range(n)]
    YS = [_yapply(PC[k], uC[k], S[k]) for k in range(n)]
    FS = [_fcross(S[k], hC[k]) for k in range(n)]
    H = [[a - b for a, b in zip(YS[k], FS[k])] for k in range(n)]
    BS = [[a + b for a, b in zip(YS[k], FS[k])] for k in range(n)]
    tau0 = [S[k][0] * F[k][0] + S[k][1] * F[k][1] + S[k][2] * F[k][2] + S[k][3] * F[k][3]
            + S[k][4] * F[k][4] + S[k][5] * F[k][5] for k in range(n)]
    D = [[None] * n for _ in range(n)]
    for i in range(n):
        for k in range(i, n):
            D[i][k] = D[k][i] = (S[i][0] * G[k][0] + S[i][1] * G[k][1] + S[i][2] * G[k][2]
                                 + S[i][3] * G[k][3] + S[i][4] * G[k][4] + S[i][5] * G[k][5])
        if motor:
            D[i][i] = D[i][i] + jr2[i]
    L = [[None] * n for _ in range(n)]
    piv, pinv = [None] * n, [None] * n
    for k in range(n):
        d = D[k][k]
        for l in range(k):
            d = d - L[k][l] * L[k][l] * piv[l]
        piv[k] = d
        # the kernel's 1.0 / d: CasADi rewrites x * (1 / d) as x / d, another rounding, but keeps the
        # product with 2 / (2 d), which is the same double (2 d is exact)
        pinv[k] = 2.0 / (2.0 * d)
        for i in range(k + 1, n):
            x = D[i][k]
            for l in range(k):
                x = x - L[i][l] * L[k][l] * piv[l]
            L[i][k] = x * pinv[k]
    y, qdd = [None] * n, [None] * n
    for i in range(n):
        x = ratio[i] * u[i] - br2[i] * qd[i] - tau0[i] if motor else u[i] - tau0[i]
        for k in range(i):
            x = x - L[i][k] * y[k]
        y[i] = x
    for i in reversed(range(n)):
        x = y[i] * pinv[i]
        for k in range(i + 1, n):
            x = x - L[k][i] * qdd[k]
        qdd[i] = x
    # with qdd: running sums of S_l qdd_l from 0
    run = [0.0] * 6
    Ac = []
    for k in range(n):
        Ap[k] = [Ap[k][r] + run[r] for r in range(6)]
        Ac.append([run[r] + S[k][r] * qdd[k] for r in range(6)])
        run = [run[r] + S[k][r] * qdd[k] for r in range(6)]
    fa = [_inert(I[k], Ac[k]) for k in range(n)]
    # the suffix of f from the tip: ((f_{n-1} + f_{n-2}) + ...) + f_k
    tail = [None] * n
    acc = None
    for k in reversed(range(n)):
        acc = list(fa[k]) if acc is None else [a + b for a, b in zip(acc, fa[k])]
        tail[k] = acc
    F = [[a + b for a, b in zip(F[k], tail[k])] for k in range(n)]
    psi = [[a - b for a, b in zip(_mcross(S[k], Ap[k]), _mcross(C[k], Vp[k]))] for k in range(n)]
    Dj, Dp = [], []
    for k in range(n):
        d1 = [a - b for a, b in zip(_fcross(S[k], F[k]), _inert(ICI[k], psi[k]))]
        Dj.append([a - (b + c) for a, b, c in zip(d1, _yapply(PC[k], uC[k], C[k]), _fcross(C[k], hC[k]))])
        Dp.append([a - 2.0 * b for a, b in zip(BS[k], _inert(ICI[k], C[k]))])
    C2 = [[2.0 * x for x in C[k]] for k in range(n)]
    # rows of [e_i r_i | -dtau/dq | -dtau/dqd], then the substitutions
    X = [[[None] * n for _ in range(3)] for _ in range(n)]
    for i in range(n):
        for j in range(n):
            lo = up = lo2 = up2 = 0.0
            for r in range(6):
                g, hr, s = G[i][r], H[i][r], S[i][r]
                lo = lo + (psi[j][r] * g + hr * C[j][r])
                up = up + s * Dj[j][r]
                lo2 = lo2 + (hr * S[j][r] - C2[j][r] * g)
                up2 = up2 + s * Dp[j][r]
            X[i][0][j] = (ratio[i] if motor else 1.0) if i == j else 0.0
            X[i][1][j] = lo if j <= i else -up
            X[i][2][j] = -lo2 if j <= i else -up2
        if motor:
            X[i][2][i] = X[i][2][i] - br2[i]
    for i in range(n):
        for k in range(i):
            X[i] = [[X[i][b][j] - L[i][k] * X[k][b][j] for j in range(n)] for b in range(3)]
    for i in reversed(range(n)):
        X[i] = [[X[i][b][j] * pinv[i] for j in range(n)] for b in range(3)]
        for k in range(i + 1, n):
            X[i] = [[X[i][b][j] - L[k][i] * X[k][b][j] for j in range(n)] for b in range(3)]
    return ([X[i][1] for i in range(n)], [X[i][2] for i in range(n)], [X[i][0] for i in range(n)], piv)
