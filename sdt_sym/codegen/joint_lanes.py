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

A batch of these functions runs the scalar kernel sample by sample (no lane kernel over the
samples; the batch still splits over threads).  A kernel with eight samples in the lanes of
every value (each joint a value, the same operations, so the same bits) was tried: its values
take some 110 KiB at seven joints, past the first-level data cache, and it ran at 1.18 us a
sample against the scalar kernel's 0.98 us.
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

    def context(self, cs_name: str) -> dict:
        """What ``templates/joint_lanes.c.j2`` renders of this function."""
        tables = f"Jl_jr2_{self.key}, Jl_br2_{self.key}, Jl_ratio_{self.key}"
        return {"key": self.key, "cs_name": cs_name, "motor": self.motor,
                "input": "tau_m" if self.motor else "tau",
                "jr2": [repr(float(x)) for x in self.jr2], "br2": [repr(float(x)) for x in self.br2],
                "ratio": [repr(float(x)) for x in self.ratio], "constants": tables if self.motor else "0, 0, 0"}
