"""Numeric link frames of a model: 4x4 transforms from its DH table or URDF placements.

Plain numpy, independent of the symbolic stage: the URDF writer, the reference
implementations and the benchmarks use them.
"""
from __future__ import annotations

import math

import numpy as np

from sdt_sym.model.robot import RobotModel

__all__ = ["dh_link_transforms", "link_transforms", "rx", "ry", "rz", "transform"]


def rx(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def ry(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rz(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def transform(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def dh_link_transforms(model: RobotModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per joint, the fixed 4x4 ``(pre, post)`` around ``Rz(q_i)`` or ``Tz(q_i)`` (numeric),
    from the DH parameters themselves.

    standard: ``A_i = Rz(q+offset) Tz(d) Tx(a) Rx(alpha)``, pre = I;
    modified: ``A_i = Rx(alpha) Tx(a) Rz(q+offset) Tz(d)``, post = I
    (for a prismatic joint ``offset`` holds its fixed theta and q adds to d).
    """
    out = []
    for j in model.joints:
        tz = transform(np.eye(3), [0, 0, j.d])
        tx = transform(np.eye(3), [j.a, 0, 0])
        tr = transform(rx(j.alpha.value), [0, 0, 0])
        tq = transform(rz(j.offset.value), [0, 0, 0])
        if model.convention == "standard":
            out.append((np.eye(4), tq @ tz @ tx @ tr))
        else:
            out.append((tr @ tx @ tq @ tz, np.eye(4)))
    return out


def _ops_matrix(ops) -> np.ndarray:
    T = np.eye(4)
    for kind, v in ops:
        if kind[0] == "t":
            p = [0.0, 0.0, 0.0]
            p["xyz".index(kind[1])] = float(v)
            T = T @ transform(np.eye(3), p)
        else:
            T = T @ transform({"x": rx, "y": ry, "z": rz}[kind[1]](v.value), [0, 0, 0])
    return T


def link_transforms(model: RobotModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(pre, post)`` per joint: from the DH parameters for a model file, from the
    joints' placements for a URDF (whose origins are already such transforms)."""
    if model.convention in ("standard", "modified"):
        return dh_link_transforms(model)
    return [(_ops_matrix(j.pre), _ops_matrix(j.post)) for j in model.joints]
