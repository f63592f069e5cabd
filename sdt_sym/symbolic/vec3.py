"""3-vectors and 3x3 matrices as plain lists of any scalar type.

One set of products serves every recursion of the project: SymPy expressions and
polynomial-ring elements in the symbolic Newton-Euler pass
(:mod:`sdt_sym.symbolic.dynamics`), CasADi SX scalars and floats in the traced recursions
(:mod:`sdt_sym.codegen.trace`).  Multiplying by a literal 0 or 1 is left to the
scalar type to simplify.
"""
from __future__ import annotations

__all__ = ["Rotation", "add", "cross", "dot", "mtv", "mv", "scale"]


def mv(M, v):
    """``M v``."""
    return [M[r][0] * v[0] + M[r][1] * v[1] + M[r][2] * v[2] for r in range(3)]


def mtv(M, v):
    """``M^T v``."""
    return [M[0][r] * v[0] + M[1][r] * v[1] + M[2][r] * v[2] for r in range(3)]


def cross(a, b):
    """``a x b``."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def add(*vs):
    """The sum of any number of 3-vectors."""
    return [sum((v[r] for v in vs[1:]), vs[0][r]) for r in range(3)]


def scale(k, v):
    """``k v``."""
    return [k * x for x in v]


def dot(a, b):
    """``a . b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class Rotation:
    """A 3x3 matrix given by its rows, applied to vectors with :meth:`mv` and :meth:`mtv`."""

    def __init__(self, R):
        self.R = R

    def mv(self, v):
        return mv(self.R, v)

    def mtv(self, v):
        return mtv(self.R, v)
