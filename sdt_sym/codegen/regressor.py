"""The dynamics linear in the standard parameters: regressors and base parameters.

Eq. (1) and the drive train of eq. (2) are linear in the links' inertial parameters
and the drives' rotor inertias and friction coefficients:

.. math::  \\tau = Y(q, \\dot q, \\ddot q)\\,\\pi_L, \\qquad
           \\tau_m = Y_m(q, \\dot q, \\ddot q)\\,\\pi

The standard parameter vector ``pi`` (:func:`parameter_names`, :func:`standard_parameters`)
has :data:`LINK_PARAMETERS` per link, then :data:`DRIVE_PARAMETERS` per joint:

* per link, in **the link's own frame L_i** (the frame of the model file's ``com`` and
  ``inertia``, a URDF link's frame), in Pinocchio's order
  (``pinocchio.Inertia.toDynamicParameters``): ``m``, ``m c_x``, ``m c_y``, ``m c_z``
  [kg, kg m] and the inertia tensor **about L_i's origin** in L_i's axes, ``I_xx``,
  ``I_xy``, ``I_yy``, ``I_xz``, ``I_yz``, ``I_zz`` [kg m^2] (``I = I_c + m (|c|^2 E - c c^T)``,
  ``I_c`` the model file's inertia about the centre of mass);
* per joint, motor side: rotor inertia ``J_m`` [kg m^2], viscous friction ``B``
  [N m s/rad] and Coulomb friction ``F_c`` [N m] (the model has no Coulomb friction:
  its own value is 0).

``pi_L`` is the first ``10 n`` entries.  The motor-side torque of eq. (2) with Coulomb
friction added is, per joint k (``r_k`` the gear ratio),

.. math::  r_k \\tau_{m,k} = (Y \\pi_L)_k + J_{m,k} r_k^2 \\ddot q_k + B_k r_k^2 \\dot q_k
           + r_k F_{c,k}\\, \\mathrm{sign}(\\dot q_k),

the drive train of ``motor_forward_dynamics`` (which has no Coulomb term).

``Y`` is the Jacobian in ``pi_L`` of the parametric Newton-Euler trace
(:meth:`sdt_sym.codegen.trace.Trace`), whose bodies are about each joint frame J_i's
origin: each link's parameters are moved from L_i into J_i by the constant
placement of L_i in J_i (:func:`sdt_sym.model.kinematics.shift_body`, linear in them),
so the regressor's columns are those of L_i.

**Base parameters.** Not every column is independent (a link's mass along a joint axis
changes nothing, a rotor inertia adds to the link's inertia about the same axis). The
identifiable combinations are found once per model (:func:`base_parameters`): ``Y_m``
stacked over seeded random states, each column scaled to unit norm, factored by QR in
the columns' own order; a column whose diagonal entry of R falls below
:data:`RANK_TOLERANCE` depends on those before it.  The independent columns ``c`` are
the base regressor ``Y_b = Y_m[:, c]`` and, with ``Y_m[:, d] = Y_m[:, c] K`` for the
dependent columns ``d``, the base parameters are ``pi_b = pi[c] + K pi[d]``.

**Exact coefficients.** The model files give lengths and gear ratios as decimals and angles as
exact multiples of pi, so most coefficients of ``K`` are rationals: decimals over products of
the lengths (``2/3 = 2/a`` for ``a = 3``, ``5000/2159 = 1/a`` for ``a = 0.4318``).  Each
coefficient is recognised (:func:`_recognise`) as a decimal of few digits (at most
:data:`EXACT_DIGITS`) over a monomial of degree at most 2 in the model's constants that lies
within :data:`_RECOGNISE` of the least squares; a dependent column's coefficients are kept exact
only if all are recognised and ``Y_m[:, d] = Y_m[:, c] k`` then holds to round-off
(:data:`EXACT_TOLERANCE` of its smallest term, or :data:`_SHORT_TOLERANCE` of all its terms
where every coefficient is too short a decimal to be a coincidence) on fresh random states
(:func:`_exact_relations`).  The others keep their numeric values (generic angles give
irrational coefficients).  The check is numerical; the tests check the bundled models' exact
coefficients exactly, at rational states of SymPy's derivation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import casadi as ca
import numpy as np

from sdt_sym.model.kinematics import inertia_about, shift_body
from sdt_sym.model.robot import RobotModel

__all__ = ["BaseParameters", "DRIVE_PARAMETERS", "LINK_PARAMETERS", "RANK_TOLERANCE", "base_parameters", "exact_decimal",
           "least_squares", "parameter_names", "plant_parameters", "regressors", "standard_parameters"]

#: A link's standard parameters, in Pinocchio's order (link frame L_i, inertia about its origin).
LINK_PARAMETERS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: A joint's drive parameters, motor side: rotor inertia, viscous and Coulomb friction.
DRIVE_PARAMETERS = ("Jm", "B", "Fc")
#: A scaled column of the stacked regressor with R_jj below this depends on the columns before it.
RANK_TOLERANCE = 1e-8
#: Seed of the random states the base parameters are computed from, and how many rows of the
#: stacked regressor there are per column (states: ``ROWS_PER_COLUMN * 13 n / n``, at least 20).
BASE_SEED = 20260
ROWS_PER_COLUMN = 4


def parameter_names(model: RobotModel) -> list[str]:
    """The names of ``pi``'s entries: ``<parameter>_<joint name>``, links first, then drives."""
    names = [f"{p}_{j.name}" for j in model.joints for p in LINK_PARAMETERS]
    return names + [f"{p}_{j.name}" for j in model.joints for p in DRIVE_PARAMETERS]


def standard_parameters(model: RobotModel) -> list[float]:
    """The model's own ``pi`` (:func:`parameter_names`' order and units)."""
    out: list[float] = []
    for j in model.joints:
        m, c = float(j.link.mass), [float(x) for x in j.link.com]
        I = inertia_about(m, c, [[float(x) for x in r] for r in j.link.inertia])
        out += [m, m * c[0], m * c[1], m * c[2], I[0][0], I[0][1], I[1][1], I[0][2], I[1][2], I[2][2]]
    for j in model.joints:
        a = j.actuator
        out += [float(a.rotor_inertia), float(a.viscous_friction), 0.0]
    return out


def plant_parameters(model: RobotModel, pi) -> list[float]:
    """The parametric plant's inputs (:func:`sdt_sym.codegen.casadi_export.parametric_functions`,
    ``control/sweep_plant.py`` ``ParametricPlant``: 10 per link about each joint frame's origin, in
    :func:`sdt_sym.codegen.trace.body_vector`'s order) from the links' part of ``pi`` (its first
    ``10 n`` entries, link frames, Pinocchio's order): to simulate a model whose parameters are
    ``pi`` (an identified set, say).  The plant's drive train stays the model's."""
    from sdt_sym.codegen.trace import Body, Trace, body_vector

    n = model.n
    pi = [float(x) for x in list(pi)[:len(LINK_PARAMETERS) * n]]
    if len(pi) != len(LINK_PARAMETERS) * n:
        raise ValueError(f"{model.name}: pi needs at least {len(LINK_PARAMETERS) * n} entries, not {len(pi)}")
    geometry = Trace(model)
    out: list[float] = []
    for i in range(n):
        R, p = geometry.post[i]
        out += [float(x) for x in body_vector(Body(*shift_body(*_link_body(pi[10 * i:10 * i + 10]), R, p)))]
    return out


def _link_body(v):
    """``(m, m c, I)`` of one link from its :data:`LINK_PARAMETERS` entries ``v``."""
    m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz = v
    return m, [mx, my, mz], [[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]]


def regressors(model: RobotModel, q: ca.SX, qd: ca.SX, qdd: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``Y`` (n x 10n) and ``Y_m`` (n x 13n) as SX matrices of ``q``, ``qd``, ``qdd``."""
    from sdt_sym.codegen.trace import PARAMS_PER_LINK, Trace, body_vector, Body

    n = model.n
    assert PARAMS_PER_LINK == len(LINK_PARAMETERS)
    piL = ca.SX.sym("pi", len(LINK_PARAMETERS) * n)
    geometry = Trace(model)                        # the joint frames J_i and L_i's placement in them
    pj = []
    for i in range(n):
        v = [piL[len(LINK_PARAMETERS) * i + k] for k in range(len(LINK_PARAMETERS))]
        R, p = geometry.post[i]                    # x_J = R x_L + p
        pj += body_vector(Body(*shift_body(*_link_body(v), R, p)))
    tr = Trace(model, parameters=ca.vertcat(*pj))
    tau = ca.vertcat(*tr.rnea(q, qd, qdd))
    Y = ca.jacobian(tau, piL)
    # the Jacobian of a linear function: its entries no longer depend on pi
    Y = ca.substitute(Y, piL, ca.DM.zeros(piL.numel()))
    r = [float(j.actuator.gear_ratio) for j in model.joints]
    rows = []
    for k in range(n):
        drive = []
        for i in range(n):
            if i == k:
                drive += [r[k] * qdd[k], r[k] * qd[k], ca.sign(qd[k])]
            else:
                drive += [0.0, 0.0, 0.0]
        rows.append(ca.horzcat(Y[k, :] / r[k], *[ca.SX(x) if not isinstance(x, ca.SX) else x for x in drive]))
    Ym = ca.vertcat(*rows)
    return Y, Ym


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of ``pi`` (:func:`base_parameters`).

    ``independent``: the indices into ``pi`` of the base regressor's columns, in order;
    ``combination``: a ``(count, 13 n)`` matrix ``P`` with ``pi_b = P pi`` (1 at each
    independent column, the coefficients ``K`` of the dependent ones, 0 for a column
    that is zero at every state); ``rigid_body_count``: the rank of ``Y`` alone
    (the links' parameters, joint side).
    """

    names: tuple[str, ...]
    independent: tuple[int, ...]
    combination: tuple[tuple[float, ...], ...]
    rigid_body_count: int
    states: int
    seed: int
    #: ``exact[a][c]``: the coefficient of ``pi[c]`` in base parameter ``a`` as an exact rational where
    #: it was recognised and checked (:func:`_exact_relations`), else None (numeric only)
    exact: tuple[tuple[Fraction | None, ...], ...] = field(default=(), compare=False)

    @property
    def count(self) -> int:
        return len(self.independent)

    def _exact(self, a: int, c: int) -> Fraction | None:
        return self.exact[a][c] if self.exact else None

    def expressions(self, model: RobotModel) -> list[str]:
        """Each base parameter in the standard parameters, as readable text: its exact coefficients
        as decimals or fractions (:func:`_exact_text`: ``501.76``, ``2/3``), the others as their
        numeric values to 12 digits."""
        std = parameter_names(model)
        out = []
        for a, (name, row) in enumerate(zip(self.names, self.combination)):
            terms = []
            for c, (nm, x) in enumerate(zip(std, row)):
                if x == 0.0:
                    continue
                f = self._exact(a, c)
                s = "-" if x < 0 else "+"
                number = _exact_text(abs(f)) if f is not None else _number(abs(x))
                terms.append(f"{s} {nm}" if number == "1" else f"{s} {number} {nm}")
            text = " ".join(terms)
            out.append(f"{name} = {text[2:] if text.startswith('+ ') else '-' + text[2:]}")
        return out

    def record(self, model: RobotModel) -> dict:
        """The manifest's ``base_parameters`` entry."""
        std = parameter_names(model)
        return {
            "count": self.count,
            "rigid_body_count": self.rigid_body_count,
            "names": list(self.names),
            "independent": [std[i] for i in self.independent],
            "expressions": self.expressions(model),
            "coefficients": [{std[c]: x for c, x in zip(range(len(std)), row) if x != 0.0}
                             for row in self.combination],
            "exact_coefficients": [{std[c]: _exact_text(self._exact(a, c)) for c, x in enumerate(row)
                                    if x != 0.0 and self._exact(a, c) is not None}
                                   for a, row in enumerate(self.combination)],
            "method": f"QR of Y_m stacked over {self.states} random states (seed {self.seed}), columns "
                      f"scaled to unit norm, in pi's order; dependent where |R_jj| < {RANK_TOLERANCE:g}; "
                      f"coefficients exact where a decimal of at most {EXACT_DIGITS} digits over a product of "
                      f"at most two of the model's lengths and gear ratios is within {_RECOGNISE:g} of the "
                      f"least squares and the column relation's residual is below {EXACT_TOLERANCE:g} of its "
                      f"smallest term on {self.states} fresh random states (seed {CHECK_SEED})",
        }


def _number(x: float) -> str:
    return f"{x:.12g}"


#: A column whose norm is below this fraction of the largest is zero at every state.
_ZERO = 1e-12


def _snap(x: float) -> float:
    """A least-squares coefficient with near-integers made exact, to 12 digits (the least squares'
    error is below 1e-13 relative on the bundled models): the value kept where no exact one is found."""
    k = round(x)
    if k != 0 and abs(x - k) < 1e-10 * abs(k):
        return float(k)
    return float(f"{x:.12g}")


def random_states(model: RobotModel, count: int, seed: int = BASE_SEED) -> tuple[np.ndarray, ...]:
    """``count`` seeded states ``(q, qd, qdd)`` (revolute q in [-pi, pi], else [-1, 1] m; rates normal)."""
    rng = np.random.default_rng(seed)
    span = np.array([math.pi if j.type.rotates else 1.0 for j in model.joints])
    q = rng.uniform(-1.0, 1.0, (count, model.n)) * span
    return q, rng.standard_normal((count, model.n)), rng.standard_normal((count, model.n))


#: The last models' base parameters, by the model object (held, so its id is not reused).
_CACHE: dict[int, tuple[RobotModel, BaseParameters]] = {}
_CACHE_SIZE = 16


def base_parameters(model: RobotModel, Ym_function: ca.Function | None = None) -> BaseParameters:
    """The model's base parameters (module docstring), computed once per model object."""
    hit = _CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    n = model.n
    if Ym_function is None:
        q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
        Y, Ym = regressors(model, q, qd, qdd)
        Ym_function = ca.Function("Ym", [q, qd, qdd], [Y, Ym])
    cols = 13 * n
    states = max(ROWS_PER_COLUMN * cols // n, 20)
    Q, QD, QDD = random_states(model, states)
    f = Ym_function.map(states)
    Ys, Yms = f(Q.T, QD.T, QDD.T)
    Ys, Yms = np.asarray(Ys), np.asarray(Yms)          # (n, states * cols): blocks side by side
    W = np.vstack([Yms[:, s * cols:(s + 1) * cols] for s in range(states)])
    WL = np.vstack([Ys[:, s * 10 * n:(s + 1) * 10 * n] for s in range(states)])
    independent = _independent_columns(W)
    norms = np.array([_norm(W[:, c]) for c in range(cols)])
    K = np.zeros((len(independent), cols))
    for a, c in enumerate(independent):
        K[a, c] = 1.0
    dependent = [c for c in range(cols) if c not in independent and norms[c] > _ZERO * float(np.max(norms))]
    if dependent:
        # in unit-norm columns, where the coefficients are of order one
        Wi = W[:, independent] / norms[independent]
        Kn = least_squares(Wi, W[:, dependent] / norms[dependent])
        Kn[np.abs(Kn) < 1e-9] = 0.0
        for b, c in enumerate(dependent):
            K[:, c] = Kn[:, b] * norms[c] / norms[independent]
    exact = _exact_relations(model, Ym_function, independent, dependent, K, states)
    K = np.vectorize(_snap)(K)
    for c, column in exact.items():
        for a, x in enumerate(column):
            K[a, c] = float(x)
    std = parameter_names(model)
    names = tuple(f"b{a + 1}_{std[c]}" for a, c in enumerate(independent))
    dep = set(dependent)
    exact_rows = tuple(tuple(exact[c][a] if c in exact else None if c in dep else Fraction(int(c == independent[a]))
                             for c in range(cols)) for a in range(len(independent)))
    out = BaseParameters(names, tuple(independent), tuple(tuple(float(x) for x in row) for row in K),
                         len(_independent_columns(WL)), states, BASE_SEED, exact_rows)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(model)] = (model, out)
    return out


def _norm(x: np.ndarray) -> float:
    return math.sqrt(math.fsum(x * x))


def _householder(A: np.ndarray, B: np.ndarray) -> None:
    """Householder QR of ``A`` in place (R in its upper triangle), the same reflections applied to
    ``B``; every sum is :func:`math.fsum` (correctly rounded) and every other operation
    elementwise, so the bits are the same on any IEEE machine whatever BLAS numpy has."""
    m, p = A.shape
    for k in range(min(m, p)):
        x = A[k:, k]
        alpha = -math.copysign(_norm(x), x[0])
        v = x.copy()
        v[0] -= alpha
        vv = math.fsum(v * v)
        if vv == 0.0:
            continue
        for sub in (A[k:, k:], B[k:, :]):
            scale = np.array([2.0 * math.fsum(v * sub[:, j]) / vv for j in range(sub.shape[1])])
            sub -= v[:, None] * scale[None, :]


def least_squares(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``X`` minimising ``|A X - B|`` for ``A`` of full column rank (:func:`_householder`): the
    manifest's coefficients do not depend on the machine that generated it."""
    A = np.array(A, dtype=float)
    B = np.array(B, dtype=float)
    p = A.shape[1]
    _householder(A, B)
    X = np.zeros((p, B.shape[1]))
    for i in reversed(range(p)):
        for j in range(B.shape[1]):
            X[i, j] = (B[i, j] - math.fsum(A[i, i + 1:p] * X[i + 1:, j])) / A[i, i]
    return X


def _independent_columns(W: np.ndarray) -> list[int]:
    """Columns of ``W`` independent of those before them (unit-norm columns, QR in order)."""
    norms = np.array([_norm(W[:, c]) for c in range(W.shape[1])])
    if not norms.size or float(np.max(norms)) == 0.0:
        return []
    nonzero = np.nonzero(norms > _ZERO * float(np.max(norms)))[0]
    Wn = W[:, nonzero] / norms[nonzero]
    _householder(Wn, np.zeros((W.shape[0], 0)))
    return [int(c) for c, d in zip(nonzero, np.abs(np.diag(Wn))) if d > RANK_TOLERANCE]


# --------------------------------------------------------------------------- exact coefficients
#: Recognised coefficients: a decimal of at most this many significant digits divided by a
#: monomial of degree at most 2 in the model's constants (:func:`_model_constants`).
EXACT_DIGITS = 12
#: A candidate must be this close (relative) to the least-squares coefficient (whose error is below
#: 1e-13 on the bundled models) ...
_RECOGNISE = 1e-13
#: ... and each dependent column's exact relation must leave a residual (its sum correctly rounded)
#: below this fraction of its smallest term's norm on fresh random states: a wrong coefficient of a
#: small term is not hidden by the large ones.  Round-off of a true relation with terms of widely
#: different sizes can exceed it (those columns stay numeric); a 12-digit decimal that only
#: approximates an irrational coefficient (generic angles) passes 1e-13 now and then, 1e-14 not on
#: the generic test chains, and no accepted coefficient of the bundled models fails the exact
#: check of the tests (rational states, SymPy's derivation).
EXACT_TOLERANCE = 1e-14
#: Seed of the fresh states the exact relations are checked on.
CHECK_SEED = BASE_SEED + 1
#: The most distinct constants a model contributes to the denominators (bounded cost), the most
#: significant digits one may have (a length typed in a model file, not a float of generic geometry)
#: and the longest text of an exact coefficient (compact, or numeric).
_MAX_CONSTANTS = 40
_CONSTANT_DIGITS = 8
_EXACT_TEXT = 24
#: Candidates kept per coefficient, and the most changes of candidate tried per column.
_CANDIDATES = 4
_SWAPS = 8
#: Most (nonzero coefficient, denominator) pairs tried (about a second at most); beyond, all stay numeric.
_BUDGET = 300_000
#: A column whose every coefficient is a decimal so short that a real number other than it lies
#: within :data:`_RECOGNISE` of one of the candidates of its length with a chance below this
#: (``denominators * _RECOGNISE * 10^digits``) need only hold to :data:`_SHORT_TOLERANCE` of the sum
#: of its terms' magnitudes (round-off of a true relation with terms of any sizes).
_COINCIDENCE = 1e-3
_SHORT_TOLERANCE = 1e-15


def _model_constants(model: RobotModel) -> list[Fraction]:
    """The exact nonzero magnitudes (other than 1) a coefficient's denominator may be built from: each
    joint's ``a``, ``d``, gear ratio, own parameters (pitch) and the translations of its fixed
    placements, each as the shortest decimal that reads back as the model's float (the model
    file's literal), those of at most :data:`_CONSTANT_DIGITS` significant digits."""
    values: list[float] = []
    for j in model.joints:
        values += [j.a, j.d, j.actuator.gear_ratio] + [v for _, v in j.parameters]
        for placement in (j.pre, j.post):
            values += [v for kind, v in placement if str(kind).startswith("t") and isinstance(v, (int, float))]
    out: list[Fraction] = []
    for v in values:
        v = abs(float(v))
        if math.isfinite(v) and v != 0.0 and v != 1.0 and 1e-6 < v < 1e6:
            f = Fraction(repr(v))
            if _digits(f) <= _CONSTANT_DIGITS and f not in out:
                out.append(f)
    return out[:_MAX_CONSTANTS]


def _denominators(model: RobotModel) -> list[Fraction]:
    """1, the model's constants and their products by two (squares included), simplest first."""
    c = _model_constants(model)
    out = {Fraction(1)}
    out.update(c)
    out.update(x * y for i, x in enumerate(c) for y in c[i:])
    return sorted(out, key=lambda f: (len(str(f)), f))


def _digits(x: Fraction) -> int:
    """Significant digits of an exact number's text (:func:`_exact_text`): its complexity."""
    return len(_exact_text(x).replace("-", "").replace(".", "").replace("/", "").lstrip("0").rstrip("0")) or 1


def _recognise(x: float, denominators: list[Fraction], dvalues: np.ndarray,
               dcost: np.ndarray) -> tuple[tuple[Fraction, int], ...]:
    """The candidates ``N / D`` within :data:`_RECOGNISE` of ``x``, simplest first (at most
    :data:`_CANDIDATES`), each with the digits of its ``N``: ``N`` a decimal of the fewest
    significant digits (at most :data:`EXACT_DIGITS`) for each ``D`` of ``denominators`` (``dcost``
    their digits), ordered by the digits of ``N`` and ``D`` together (the earlier ``D`` on a tie)."""
    if x == 0.0:
        return ((Fraction(0), 0),)
    N = x * dvalues
    mag = np.floor(np.log10(np.abs(N)))
    # the decimal exponent, exact whatever the last bit of the platform's log10
    mag -= np.abs(N) < 10.0 ** mag
    mag += np.abs(N) >= 10.0 ** (mag + 1)
    first = np.full(N.shape, EXACT_DIGITS + 1)
    for k in range(EXACT_DIGITS, 0, -1):
        scale = 10.0 ** (k - 1 - mag)
        first[np.abs(np.round(N * scale) / scale - N) <= _RECOGNISE * np.abs(N)] = k
    hits = np.nonzero(first <= EXACT_DIGITS)[0]
    out: list[tuple[Fraction, int]] = []
    for i in sorted(hits.tolist(), key=lambda i: (int(first[i] + dcost[i]), i)):
        f = Fraction(f"{float(N[i]):.{int(first[i])}g}") / denominators[i]
        if len(_exact_text(f)) <= _EXACT_TEXT and f not in [g for g, _ in out]:
            out.append((f, int(first[i])))
        if len(out) == _CANDIDATES:
            break
    return tuple(out)


def _exact_relations(model: RobotModel, Ym_function: ca.Function, independent: list[int], dependent: list[int],
                     K: np.ndarray, states: int) -> dict[int, tuple[Fraction, ...]]:
    """The dependent columns whose coefficients are recognised exactly (:func:`_recognise`) and whose
    relation ``Y_m[:, d] = Y_m[:, c] k`` with them holds to round-off (:data:`EXACT_TOLERANCE` of its
    smallest term, :data:`_SHORT_TOLERANCE` of all where :data:`_COINCIDENCE` allows) on fresh
    random states (:data:`CHECK_SEED`): ``{d: k}``.  Each column starts from every entry's
    simplest candidate; while the relation fails, the entry whose candidate lies farthest (relative)
    from the least squares moves to its next candidate, at most :data:`_SWAPS` times per column.
    The others keep their numeric values."""
    if not dependent:
        return {}
    denominators = _denominators(model)
    dvalues = np.array([float(d) for d in denominators])
    dcost = np.array([_digits(d) if d != 1 else 0 for d in denominators])
    entries = int(np.count_nonzero(K[:, dependent]))
    if entries * len(denominators) > _BUDGET:
        return {}
    options: dict[int, list[tuple[Fraction, ...]]] = {}
    for d in dependent:
        column = [_recognise(float(K[a, d]), denominators, dvalues, dcost) for a in range(len(independent))]
        if all(column):
            options[d] = column
    if not options:
        return {}
    cols = 13 * model.n
    Q, QD, QDD = random_states(model, states, CHECK_SEED)
    _, Yms = Ym_function.map(states)(Q.T, QD.T, QDD.T)
    Yms = np.asarray(Yms)
    W = np.vstack([Yms[:, s * cols:(s + 1) * cols] for s in range(states)])
    Wc = W[:, independent]
    out = {}
    for d, column in options.items():
        choice = [0] * len(column)
        for _ in range(_SWAPS + 1):
            picked = [column[a][choice[a]] for a in range(len(column))]
            k = np.array([float(f) for f, _ in picked])
            terms = np.hstack([W[:, d:d + 1], -Wc * k[None, :]])
            residual = _norm(np.array([math.fsum(row) for row in terms]))
            # against the smallest term: a wrong coefficient of a small term is not hidden by large ones;
            # against all terms where no coefficient can be a coincidence (its decimal too short)
            chance = len(denominators) * _RECOGNISE * 10.0 ** max(digits for _, digits in picked)
            bound = (EXACT_TOLERANCE * min(_norm(terms[:, t]) for t in range(terms.shape[1]) if t == 0 or k[t - 1])
                     if chance > _COINCIDENCE else _SHORT_TOLERANCE * _norm(np.abs(terms).sum(axis=1)))
            if residual <= bound:
                out[d] = tuple(f for f, _ in picked)
                break
            movable = [a for a in range(len(column)) if choice[a] + 1 < len(column[a])]
            if not movable:
                break
            a = max(movable, key=lambda a: (abs(k[a] - K[a, d]) / abs(K[a, d]), -a))
            choice[a] += 1
    return out


def exact_decimal(p: int, q: int) -> str | None:
    """The rational ``p / q`` (``q`` > 0, in lowest terms) as its exact decimal text where it terminates
    (``q`` a product of 2s and 5s: ``501.76``, ``-0.25``, ``3``), else None."""
    k = q
    twos = fives = 0
    while k % 2 == 0:
        k //= 2
        twos += 1
    while k % 5 == 0:
        k //= 5
        fives += 1
    if k != 1:
        return None
    digits = max(twos, fives)
    text = str(abs(p) * (10 ** digits // q)).rjust(digits + 1, "0")
    text = text[:-digits] + "." + text[-digits:] if digits else text
    return ("-" if p < 0 else "") + text


def _exact_text(x: Fraction) -> str:
    """An exact coefficient as text: a decimal where it terminates in at most 15 significant digits
    (``501.76``, :func:`exact_decimal`), else the reduced fraction (``2/3``)."""
    text = exact_decimal(x.numerator, x.denominator)
    if text is not None and len(text.replace("-", "").replace(".", "").strip("0")) <= 15:
        return text
    return str(x)
