"""Joint types: one definition per kind of joint, asked by every layer.

Every joint of a chain moves its joint frame J along or about that frame's z axis
(the fixed placements ``pre`` and ``post`` of :class:`sdt_sym.model.robot.Joint` turn
any axis onto z).  What a kind of joint is, is then its *motion subspace* about and
along z, as in Pinocchio's joint models (``joint-revolute.hpp``, ``joint-prismatic.hpp``,
``joint-helical.hpp``) and Featherstone 2008, ch. 4:

``S = (rotation z, lead z)``, the joint's transform ``Rz(q) Tz(lead q)`` (the rotation
only when ``rotates``), its generalised force ``S^T (n, f) = n_z + lead f_z``.

=============  =======  ======  ==========  =====================================
kind           rotates  lead    unit of q   generalised force
=============  =======  ======  ==========  =====================================
``revolute``   yes      0       rad         N m (moment about z)
``prismatic``  no       1       m           N (force along z)
``helical``    yes      pitch   rad         N m (moment + pitch x force along z)
=============  =======  ======  ==========  =====================================

A class per kind (:class:`Revolute`, :class:`Prismatic`, :class:`Helical`) carries
what each layer needs: its unit, the numeric (numpy) and exact (SymPy) transform of
its motion, its motion subspace and generalised force for Newton-Euler and the
composite rigid bodies, the Jacobian column of the model reader's mass-matrix check,
which model-file keys it reads (its fixed DH angle, its own fields such as
``pitch``), which URDF types it is read from and written as, and the Pinocchio
joint model and Robotics Toolbox link the references build for it.  The algorithms
never test a kind's name: they ask the object (``joint.type``).  A new kind is one
subclass registered with :func:`register`; :func:`joint_type` raises
:class:`UnknownJointKind` for a name that is not registered, so no kind falls
through to another's behaviour.

Plain Python and numpy; SymPy only inside :meth:`JointType.symbolic`.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

__all__ = ["Helical", "JOINT_TYPES", "JointType", "Prismatic", "Revolute", "UnknownJointKind", "csv_columns",
           "joint_type", "register"]


class UnknownJointKind(ValueError):
    """A joint kind no definition is registered for (:data:`JOINT_TYPES`)."""


class JointType:
    """One kind of joint with its parameters (see the module docstring).

    Subclasses set the class attributes; an instance holds the joint's own
    parameters (``fields``, e.g. a helical joint's ``pitch``), so that two joints
    of one kind may differ.
    """

    #: The kind's name: the model file's ``type`` and :attr:`Joint.kind`.
    name: ClassVar[str] = ""
    #: Whether the motion turns the joint frame about z by q (rad).
    rotates: ClassVar[bool] = True
    #: SI unit of the joint variable q.
    unit: ClassVar[str] = "rad"
    #: SI unit of the generalised force (the joint's torque or force).
    force_unit: ClassVar[str] = "N m"
    #: What the mass-matrix diagonal of the joint is, and its unit (the model check's message).
    moves: ClassVar[tuple[str, str]] = ("inertia about its axis", "kg m^2")
    #: The model file's key of the joint's fixed DH angle: ``offset`` (q + offset) or ``theta``.
    dh_angle: ClassVar[str] = "offset"
    #: The kind's own model-file keys and Joint parameters (e.g. ``("pitch",)``).
    fields: ClassVar[tuple[str, ...]] = ()
    #: URDF joint types read as this kind (``continuous`` is a revolute joint without limits).
    urdf_types: ClassVar[tuple[str, ...]] = ()
    #: Half-width of the scattered configurations of the model reader's mass-matrix check.
    check_span: ClassVar[float] = math.pi

    def __init__(self, **params: float) -> None:
        unknown = set(params) - set(self.fields)
        missing = set(self.fields) - set(params)
        if unknown or missing:
            raise ValueError(f"a {self.name} joint takes {', '.join(self.fields) or 'no parameters'}; "
                             f"got {', '.join(sorted(params)) or 'none'}")
        self.params = {k: float(v) for k, v in params.items()}
        if not self.rotates and self.lead == 0.0:
            raise ValueError(f"a {self.name} joint neither turns nor slides")

    # ------------------------------------------------------------------ the motion
    @property
    def lead(self) -> float:
        """Translation along z per unit of q (m/rad, or m/m for a prismatic joint)."""
        return 0.0

    def subspace(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The motion subspace S in J's axes: (angular part, linear part) per unit of qd."""
        return (0.0, 0.0, 1.0 if self.rotates else 0.0), (0.0, 0.0, self.lead)

    def motion_ops(self, q) -> tuple:
        """The joint's motion as elementary placements (``("rz", q)``, ``("tz", lead q)``)."""
        ops = (("rz", q),) if self.rotates else ()
        if self.lead != 0.0:
            ops += (("tz", q if self.lead == 1.0 else self.lead * q),)
        return ops

    def matrix(self, q: float) -> np.ndarray:
        """The numeric 4x4 transform of the motion, ``Rz(q) Tz(lead q)``."""
        T = np.eye(4)
        if self.rotates:
            c, s = math.cos(q), math.sin(q)
            T[:2, :2] = [[c, -s], [s, c]]
        T[2, 3] = self.lead * q
        return T

    def symbolic(self, q):
        """The exact transform of the motion in SymPy: ``(R, p)`` with ``x_J = R x + p``."""
        import sympy as sp

        R = sp.Matrix([[sp.cos(q), -sp.sin(q), 0], [sp.sin(q), sp.cos(q), 0], [0, 0, 1]]) if self.rotates \
            else sp.eye(3)
        p = sp.Matrix([0, 0, self.exact_lead(sp) * q])
        return R, p

    def exact_lead(self, sp):
        """The lead as the exact rational it was written as (SymPy)."""
        return sp.Rational(repr(self.lead)) if self.lead not in (0.0, 1.0) else sp.Integer(int(self.lead))

    # ------------------------------------------------------------------ Newton-Euler
    def propagate(self, w, wd, vd, qd, qdd, lead=None, given=lambda x: x is not None):
        """The joint's terms of the forward Newton-Euler sweep, in J's axes.

        ``w``, ``wd``, ``vd``: the parent's angular velocity and acceleration and the
        origin's acceleration carried into J (Craig eqs. 6.45-6.53); returns them with
        the joint's own ``S qd`` and ``S qdd`` added:
        ``wd += w x (qd z) + qdd z``, ``w += qd z`` when it rotates, and
        ``vd += 2 w x (lead qd z) + lead qdd z`` when it slides.  ``lead``: the lead in
        the caller's scalar type (default the float); ``given``: whether a rate is there.
        """
        b = self.lead if lead is None else lead
        if self.lead != 0.0:
            if given(qd):
                bq = qd if self.lead == 1.0 else b * qd
                vd = [vd[0] + 2 * w[1] * bq, vd[1] - 2 * w[0] * bq, vd[2]]      # 2 w x (lead qd z)
            if given(qdd):
                vd = [vd[0], vd[1], vd[2] + (qdd if self.lead == 1.0 else b * qdd)]
        if self.rotates:
            if given(qd):
                wd = [wd[0] + w[1] * qd, wd[1] - w[0] * qd, wd[2]]      # w x (qd z)
                w = [w[0], w[1], w[2] + qd]
            if given(qdd):
                wd = [wd[0], wd[1], wd[2] + qdd]
        return w, wd, vd

    def generalised_force(self, f, n, lead=None):
        """``S^T (n, f)``: the joint's component of a force ``f`` and moment ``n`` about J's
        origin, in J's axes (``n_z`` and/or ``lead f_z``)."""
        b = self.lead if lead is None else lead
        out = n[2] if self.rotates else None
        if self.lead != 0.0:
            t = f[2] if self.lead == 1.0 else b * f[2]
            out = t if out is None else out + t
        return out

    def unit_force(self, m, mc, I, cross, lead=None):
        """``(f, n)`` of a body ``(m, mc, I)`` (about J's origin, J's axes) moved by a unit
        rate of this joint from rest: ``I S`` of the composite rigid bodies."""
        b = self.lead if lead is None else lead
        ez = [0, 0, 1]
        f = n = None
        if self.rotates:
            f, n = cross(ez, mc), [I[0][2], I[1][2], I[2][2]]
        if self.lead != 0.0:
            fs, ns = [0, 0, m], cross(mc, ez)
            if self.lead != 1.0:
                fs, ns = [b * x for x in fs], [b * x for x in ns]
            f = fs if f is None else [x + y for x, y in zip(f, fs)]
            n = ns if n is None else [x + y for x, y in zip(n, ns)]
        return f, n

    def jacobian_column(self, axis, origin, point):
        """``(Jv, Jw)``: velocity of ``point`` and angular velocity per unit rate, for a
        joint of base-frame ``axis`` through ``origin`` (plain floats)."""
        Jv = [self.lead * a for a in axis]
        if not self.rotates:
            return Jv, [0.0, 0.0, 0.0]
        z, d = axis, [point[r] - origin[r] for r in range(3)]
        turn = [z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]]
        return [a + b for a, b in zip(Jv, turn)], list(z)

    # ------------------------------------------------------------------ files
    @classmethod
    def read(cls, rd, table: dict, where: str) -> dict[str, float] | None:
        """The kind's own fields of a model file's joint table (problems recorded on
        ``rd``, a :class:`sdt_sym.model.robot.Reader`); None if one is bad."""
        return {}

    def urdf_type(self, finite_limits: bool) -> str:
        """The URDF joint type this kind is written as (:func:`sdt_sym.model.urdf.export_urdf`)."""
        raise ValueError(f"URDF has no {self.name} joint; keep this model in a model file (.toml)")

    # ------------------------------------------------------------------ references
    def pinocchio(self, pin):
        """The Pinocchio joint model of this kind (``tests/references.py`` ``pinocchio_model``)."""
        raise NotImplementedError(f"no Pinocchio joint model for a {self.name} joint")

    def rtb_link(self, rtb, mdh: bool, joint, common: dict):
        """The Robotics Toolbox DH link of this kind (``tests/references.py`` ``rtb_robot``)."""
        raise NotImplementedError(f"the Robotics Toolbox has no {self.name} DH link")

    def describe(self) -> str:
        """The kind and its parameters with their units, for documents (``equations.md``)."""
        return self.name

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"


class Revolute(JointType):
    """A rotation q about z (rad)."""

    name = "revolute"
    urdf_types = ("revolute", "continuous")

    def urdf_type(self, finite_limits: bool) -> str:
        return "revolute" if finite_limits else "continuous"

    def pinocchio(self, pin):
        return pin.JointModelRZ()

    def rtb_link(self, rtb, mdh: bool, joint, common: dict):
        cls = rtb.RevoluteMDH if mdh else rtb.RevoluteDH
        return cls(d=joint.d, offset=joint.offset.value, **common)


class Prismatic(JointType):
    """A translation q along z (m)."""

    name = "prismatic"
    rotates = False
    unit = "m"
    force_unit = "N"
    moves = ("mass", "kg")
    dh_angle = "theta"
    urdf_types = ("prismatic",)
    check_span = 1.0

    @property
    def lead(self) -> float:
        return 1.0

    def urdf_type(self, finite_limits: bool) -> str:
        return "prismatic"

    def pinocchio(self, pin):
        return pin.JointModelPZ()

    def rtb_link(self, rtb, mdh: bool, joint, common: dict):
        cls = rtb.PrismaticMDH if mdh else rtb.PrismaticDH
        return cls(theta=joint.offset.value, offset=joint.d, **common)


#: Largest |pitch| of a helical joint, m/rad.
MAX_PITCH = 1e3


class Helical(JointType):
    """A screw: a rotation q about z (rad) and a translation ``pitch * q`` along z
    (``pitch`` in m/rad, either sign; Pinocchio's ``JointModelHelical``)."""

    name = "helical"
    fields = ("pitch",)

    @property
    def lead(self) -> float:
        return self.params["pitch"]

    @classmethod
    def read(cls, rd, table: dict, where: str) -> dict[str, float] | None:
        if "pitch" not in table:
            rd.err(where, "a helical joint needs pitch (m of travel along its axis per rad of turn)")
            return None
        pitch = rd.number(table, "pitch", where, "pitch", limit=MAX_PITCH, unit="m/rad")
        if pitch is None:
            return None
        if pitch == 0:
            rd.err(where, "pitch must not be 0 (a helical joint of pitch 0 is type = \"revolute\")")
            return None
        return {"pitch": pitch}

    def describe(self) -> str:
        return f"helical, pitch {self.lead:g} m/rad"

    def pinocchio(self, pin):
        return pin.JointModelHZ(self.lead)


def csv_columns(prefix: str, joints, order: int = 0) -> list[str]:
    """CSV column names of one joint quantity, its unit in the name: ``q_<joint>_rad`` (or ``_m``),
    ``qd_<joint>_rad_s`` for ``order`` 1, ``qdd_<joint>_rad_s2`` for 2; a ``prefix`` ending in
    ``tau_m`` names a motor torque, ``<prefix>_<joint>_Nm``.  ``joints``: the model's joints."""
    if prefix.endswith("tau_m"):
        return [f"{prefix}_{j.name}_Nm" for j in joints]
    return [f"{prefix}_{j.name}_{j.type.unit}" + ("", "_s", "_s2")[order] for j in joints]


@lru_cache(maxsize=256)
def _cached(kind: str, parameters: tuple) -> JointType:
    return JOINT_TYPES[kind](**dict(parameters))


#: The registered kinds by name, in the order the docs list them.
JOINT_TYPES: dict[str, type[JointType]] = {}


def register(cls: type[JointType]) -> type[JointType]:
    """Add a kind (a :class:`JointType` subclass with a unique ``name``); usable as a decorator."""
    if not cls.name or cls.name in JOINT_TYPES and JOINT_TYPES[cls.name] is not cls:
        raise ValueError(f"joint kind {cls.name!r} is empty or taken")
    JOINT_TYPES[cls.name] = cls
    _cached.cache_clear()
    return cls


for _cls in (Revolute, Prismatic, Helical):
    register(_cls)


def joint_type(kind: Any, parameters: tuple = ()) -> JointType:
    """The :class:`JointType` of a kind's name and its parameters (``(("pitch", 0.01),)``).

    Raises :class:`UnknownJointKind` naming the known kinds for any other name.
    """
    if not isinstance(kind, str) or kind not in JOINT_TYPES:
        raise UnknownJointKind(f"unknown joint kind {kind!r}; the kinds are {', '.join(JOINT_TYPES)}")
    return _cached(kind, tuple(parameters))
