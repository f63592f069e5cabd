"""The regressors and base parameters against Pinocchio.

``Y pi_L`` against Pinocchio's ``rnea``; every column of ``Y`` against Pinocchio's
``computeJointTorqueRegressor`` moved from its joint frames into the link frames by
Pinocchio's own action of a placement on an inertia; the motor-side columns against
eq. (2) written out in numpy; the base-parameter count against the numerical rank of
Pinocchio's regressor stacked over random states (its own states and seed, numpy's
``matrix_rank`` with its default tolerance).
"""
from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from helpers import MODELS, MODELS_BY_COST, assert_batch_close, assert_rel, chain_model, needs_cc
from references import pinocchio_model, pinocchio_parameter_map
from sdt_sym.codegen.casadi_export import regressor_functions
from sdt_sym.codegen.regressor import DRIVE_PARAMETERS, LINK_PARAMETERS, base_parameters, parameter_names, \
    standard_parameters
from sdt_sym.model.robot import load_model

pin = pytest.importorskip("pinocchio")
ca = pytest.importorskip("casadi")

#: Generic 7-DoF chains: both DH conventions, prismatic joints among them.
CHAINS = [(7, 11, "standard", ()), (7, 12, "modified", (1, 4)), (7, 13, "standard", (0, 3, 6))]


def drive_columns(model, qd, qdd) -> np.ndarray:
    """The motor-side columns of eq. (2) with Coulomb friction, per joint (J_m, B, F_c)."""
    n = model.n
    C = np.zeros((n, 3 * n))
    for k, j in enumerate(model.joints):
        r = j.actuator.gear_ratio
        C[k, 3 * k:3 * k + 3] = [r * qdd[k], r * qd[k], np.sign(qd[k])]
    return C


def functions(model):
    q, qd, qdd = (ca.SX.sym(s, model.n) for s in ("q", "qd", "qdd"))
    return {s.key: s.function for s in regressor_functions(model, q, qd, qdd)}


def check_against_pinocchio(model, call, count: int, seed: int):
    n = model.n
    pm = pinocchio_model(model)
    data = pm.createData()
    A = pinocchio_parameter_map(model)
    pi = np.array(standard_parameters(model))
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        Y, Ym, Yb = call(q, qd, qdd)
        assert Y.shape == (n, 10 * n) and Ym.shape == (n, 13 * n)
        tau = pin.rnea(pm, data, q, qd, qdd)
        assert_rel(Y @ pi[:10 * n], tau, 1e-10, f"{model.name}: Y pi_L against rnea")
        Yp = pin.computeJointTorqueRegressor(pm, data, q, qd, qdd) @ A
        assert_rel(Y, Yp, 1e-10, f"{model.name}: Y against Pinocchio's regressor in link frames")
        ref_m = np.hstack([Yp / r[:, None], drive_columns(model, qd, qdd)])
        assert_rel(Ym, ref_m, 1e-10, f"{model.name}: Y_m against eq. (2)")
        # any parameters, not only the model's: random link and drive values
        p = rng.uniform(-1, 1, 13 * n)
        bp = base_parameters(model)
        P = np.array(bp.combination)
        assert_rel(Yb @ (P @ p), Ym @ p, 1e-9, f"{model.name}: Y_b pi_b against Y_m pi")


def stacked_rank(model, states: int, seed: int) -> tuple[int, int]:
    """Ranks of Pinocchio's regressor stacked over random states, alone and with the drive columns."""
    n = model.n
    pm = pinocchio_model(model)
    data = pm.createData()
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    rng = np.random.default_rng(seed)
    rows, rows_m = [], []
    for _ in range(states):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n), rng.normal(0, 3, n)
        Yp = pin.computeJointTorqueRegressor(pm, data, q, qd, qdd)
        rows.append(Yp)
        rows_m.append(np.hstack([Yp / r[:, None], drive_columns(model, qd, qdd)]))
    return int(np.linalg.matrix_rank(np.vstack(rows))), int(np.linalg.matrix_rank(np.vstack(rows_m)))


def test_parameter_vector_order_and_values():
    """pi's names and the model's own values: Pinocchio's inertia of each link about its frame."""
    model = load_model("arm7")
    names = parameter_names(model)
    assert names[:10] == [f"{p}_j1" for p in LINK_PARAMETERS]
    assert names[70:73] == [f"{p}_j1" for p in DRIVE_PARAMETERS]
    pi = standard_parameters(model)
    for i, j in enumerate(model.joints):
        ref = pin.Inertia(j.link.mass, np.array(j.link.com), np.array(j.link.inertia)).toDynamicParameters()
        assert_rel(pi[10 * i:10 * i + 10], ref, 1e-14, j.name)
        assert pi[70 + 3 * i:73 + 3 * i] == [j.actuator.rotor_inertia, j.actuator.viscous_friction, 0.0]


@needs_cc
@pytest.mark.parametrize("name", MODELS_BY_COST)
def test_generated_regressors_against_pinocchio(generated, name):
    """The compiled C of each bundled model, one call and a batch."""
    from sdt_sym.runtime.loader import load_dynamics

    model = load_model(name)
    dyn = load_dynamics(generated(name), backend="c")
    check_against_pinocchio(model, lambda *x: (dyn.regressor(*x), dyn.motor_regressor(*x), dyn.base_regressor(*x)),
                            4, 3)
    rng = np.random.default_rng(5)
    Q, QD, QDD = (rng.uniform(-2, 2, (6, model.n)) for _ in range(3))
    for key in ("regressor", "motor_regressor", "base_regressor"):
        batch = getattr(dyn, key)(Q, QD, QDD)
        assert batch.shape[0] == 6
        for s in range(6):
            assert_batch_close(getattr(dyn, key)(Q[s], QD[s], QDD[s]), batch[s], batch, key)
    # the CasADi fallback gives the same matrices
    fallback = load_dynamics(generated(name), backend="casadi")
    for key in ("regressor", "motor_regressor", "base_regressor"):
        assert_rel(getattr(fallback, key)(Q, QD, QDD), getattr(dyn, key)(Q, QD, QDD), 1e-13, f"{key}: CasADi and C")
    # the model's own pi on the loaded library, and the base parameters of the manifest
    assert np.array_equal(dyn.parameters, standard_parameters(model))
    q, qd, qdd = Q[0], QD[0], QDD[0]
    assert_rel(dyn.regressor(q, qd, qdd) @ dyn.parameters[:10 * model.n], dyn.inverse_dynamics(q, qd, qdd), 1e-10,
               "Y pi_L against inverse_dynamics")
    assert_rel(dyn.base_regressor(q, qd, qdd) @ dyn.base_parameters, dyn.motor_regressor(q, qd, qdd) @ dyn.parameters,
               1e-9, "Y_b pi_b against Y_m pi")
    # tau_m = Y_m pi drives the model's own drive train to qdd (its Coulomb friction is 0)
    tau_m = dyn.motor_regressor(q, qd, qdd) @ dyn.parameters
    assert_rel(dyn.motor_forward_dynamics(q, qd, tau_m), qdd, 1e-8, "motor_forward_dynamics(Y_m pi)")
    manifest = json.loads((generated(name) / "manifest.json").read_text())
    assert manifest["base_parameters"]["count"] == dyn.base_regressor(q, qd, qdd).shape[1]
    assert len(manifest["base_parameters"]["expressions"]) == manifest["base_parameters"]["count"]


@pytest.mark.parametrize("n, seed, convention, prismatic", CHAINS)
def test_generic_chain_regressors_against_pinocchio(n, seed, convention, prismatic):
    """CasADi functions of random 7-DoF chains with generic angles, prismatic joints included."""
    model = chain_model(n, seed, convention, prismatic=prismatic)
    fns = functions(model)
    n = model.n

    def call(q, qd, qdd):
        return (np.asarray(fns["regressor"](q, qd, qdd)).reshape(n, 10 * n),
                np.asarray(fns["motor_regressor"](q, qd, qdd)).reshape(n, 13 * n),
                np.asarray(fns["base_regressor"](q, qd, qdd)).reshape(n, -1))
    check_against_pinocchio(model, call, 3, seed)


@pytest.mark.parametrize("name", MODELS)
def test_base_parameter_count_is_pinocchio_rank(name):
    model = load_model(name)
    bp = base_parameters(model)
    rank, rank_m = stacked_rank(model, 15 * model.n, 99)
    assert bp.rigid_body_count == rank, f"{name}: rigid-body base parameters {bp.rigid_body_count}, rank {rank}"
    assert bp.count == rank_m, f"{name}: base parameters {bp.count}, rank with the drives {rank_m}"


#: The rank test's chains: one in the default tier, the others slow.
RANK_CHAINS = [c if c[1] == 12 else pytest.param(*c, marks=pytest.mark.slow) for c in CHAINS]


@pytest.mark.parametrize("n, seed, convention, prismatic", RANK_CHAINS)
def test_generic_chain_base_parameter_count_is_pinocchio_rank(n, seed, convention, prismatic):
    model = chain_model(n, seed, convention, prismatic=prismatic)
    bp = base_parameters(model)
    rank, rank_m = stacked_rank(model, 15 * model.n, 98)
    assert (bp.rigid_body_count, bp.count) == (rank, rank_m)


def test_base_parameter_expressions_are_the_combination():
    """The manifest's text names exactly the parameters its coefficients hold, and a column of
    Y_m that is zero at every state is in no base parameter."""
    model = load_model("planar_2r")
    bp = base_parameters(model)
    rec = bp.record(model)
    std = parameter_names(model)
    for text, coefficients, row in zip(rec["expressions"], rec["coefficients"], bp.combination):
        lhs, rhs = text.split(" = ")
        assert set(coefficients) == {std[c] for c, x in enumerate(row) if x != 0.0}
        for nm in coefficients:
            assert nm in rhs.split()
    P = np.array(bp.combination)
    f = functions(model)["motor_regressor"]
    rng = np.random.default_rng(2)
    W = np.vstack([np.asarray(f(*(rng.normal(size=2) for _ in range(3)))).reshape(2, -1) for _ in range(50)])
    zero = np.nonzero(np.linalg.norm(W, axis=0) == 0.0)[0]
    assert np.all(P[:, zero] == 0.0)
    assert zero.size > 0         # e.g. mz of both links: the arm moves in a plane normal to z


@pytest.mark.parametrize("change", [
    lambda m: m["parameters"].update(values=m["parameters"]["values"][:-1]),
    lambda m: m["parameters"].update(values=["x"] * len(m["parameters"]["values"])),
    lambda m: m["base_parameters"]["coefficients"][0].update(nope=1.0),
    lambda m: m["base_parameters"].update(coefficients=7),
])
def test_a_malformed_parameter_record_is_one_line(tmp_path, change):
    """A manifest whose parameters do not fit the model is refused when loaded, not at first use."""
    import shutil

    from sdt_sym.runtime.loader import GeneratedCodeError, load_dynamics

    gen = tmp_path / "sdt"
    shutil.copytree(Path(__file__).resolve().parents[2] / "generated" / "sdt", gen)
    manifest = json.loads((gen / "manifest.json").read_text())
    change(manifest)
    (gen / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(GeneratedCodeError, match="manifest.json: parameters or base_parameters are malformed"):
        load_dynamics(gen, backend="casadi")


def test_the_machine_independent_least_squares_is_numpy_s():
    """``least_squares`` (fsum Householder, used for the manifest's coefficients) against numpy's
    LAPACK ``lstsq`` on a random tall system."""
    from sdt_sym.codegen.regressor import least_squares

    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(120, 15)), rng.normal(size=(120, 4))
    assert_rel(least_squares(A, B), np.linalg.lstsq(A, B, rcond=None)[0], 1e-12, "least squares")


@pytest.mark.parametrize("name", ["sdt", "puma560"])
def test_plant_parameters_drive_the_parametric_plant(name):
    """``plant_parameters`` maps pi into the parametric plant's inputs: the model's own pi gives
    the sweep's nominal vector, and any pi_L gives the plant whose accelerations are those
    that tau_m = Y_m pi asks for (the drives the model's)."""
    from sdt_sym.codegen.casadi_export import parametric_functions
    from sdt_sym.codegen.regressor import plant_parameters
    from sdt_sym.control.sweep_plant import body_parameters

    model = load_model(name)
    n = model.n
    pi0 = np.array(standard_parameters(model))
    assert_rel(plant_parameters(model, pi0), body_parameters(model), 1e-13, "the model's own parameters")
    (plant,) = parametric_functions(model)
    Ym = functions(model)["motor_regressor"]
    rng = np.random.default_rng(6)
    pi = pi0.copy()
    pi[:10 * n] *= rng.uniform(0.7, 1.3, 10 * n)        # not physical, but the map is linear
    for _ in range(3):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
        tau_m = np.asarray(Ym(q, qd, qdd)).reshape(n, 13 * n) @ pi
        got = np.asarray(plant.function(q, qd, tau_m, plant_parameters(model, pi))).ravel()
        assert_rel(got, qdd, 1e-8, "qdd of the parametric plant")


# --------------------------------------------------------------------------- exact base parameters
def evaluate_expression(text: str, values: dict) -> tuple[Fraction, Fraction]:
    """A manifest expression (``b1 = m + 2/3 mx - 501.76 Jm``) evaluated exactly with ``values``
    (name -> Fraction): its value and the sum of its terms' magnitudes."""
    _, rhs = text.split(" = ")
    tokens = rhs.split()
    sign = 1
    if tokens[0].startswith("-"):
        sign, tokens[0] = -1, tokens[0][1:]
    total = size = Fraction(0)
    i = 0
    while i < len(tokens):
        if tokens[i] in values:
            coefficient, name = Fraction(1), tokens[i]
            i += 1
        else:
            coefficient, name = Fraction(tokens[i]), tokens[i + 1]
            i += 2
        total += sign * coefficient * values[name]
        size += abs(coefficient * values[name])
        if i < len(tokens):
            sign = {"+": 1, "-": -1}[tokens[i]]
            i += 1
    return total, size


#: The bundled models whose every coefficient is recognised exactly (on the PUMA 560 six columns, whose
#: relations mix long decimals and terms of widely different sizes, stay numeric).
FULLY_EXACT = ("arm7", "planar_2r", "sdt")


@pytest.mark.parametrize("name", MODELS + ["chain"])
def test_exact_expressions_are_the_numeric_base_parameters(name):
    """Each manifest expression, evaluated exactly with the model's own pi, equals the numeric base
    parameter P pi to 1e-12; its exact coefficients equal the numeric ones to round-off."""
    model = chain_model(*CHAINS[1][:3], prismatic=CHAINS[1][3]) if name == "chain" else load_model(name)
    bp = base_parameters(model)
    rec = bp.record(model)
    std = parameter_names(model)
    pi = np.array(standard_parameters(model))
    values = {nm: Fraction(x) for nm, x in zip(std, pi)}
    P = np.array(bp.combination)
    exact = 0
    for text, coefficients, exacts, row in zip(rec["expressions"], rec["coefficients"], rec["exact_coefficients"], P):
        value, size = evaluate_expression(text, values)
        assert abs(float(value) - row @ pi) <= 1e-12 * max(float(size), 1e-300), text
        assert set(exacts) <= set(coefficients)
        for nm, x in exacts.items():
            assert abs(float(Fraction(x)) - coefficients[nm]) <= 1e-15 * abs(coefficients[nm]), (text, nm)
        exact += len(exacts)
    total = sum(len(c) for c in rec["coefficients"])
    if name in FULLY_EXACT:
        assert exact == total, f"{name}: {total - exact} of {total} coefficients numeric"
    elif name == "chain":
        assert exact < total             # generic angles: irrational coefficients stay numeric


@pytest.mark.parametrize("name", MODELS)
def test_exact_relations_hold_in_pinocchio_s_regressor(name):
    """Every dependent column of Pinocchio's motor regressor (link frames, drives of eq. (2)) is the
    combination of the base columns that the exact coefficients give, to 1e-12 of its terms, on
    states of its own: the exact coefficients are relations of the dynamics, not of our regressor."""
    model = load_model(name)
    n = model.n
    bp = base_parameters(model)
    pm = pinocchio_model(model)
    data = pm.createData()
    A = pinocchio_parameter_map(model)
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    rng = np.random.default_rng(31)
    rows = []
    for _ in range(10):
        q, qd, qdd = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 2, n), rng.normal(0, 2, n)
        Yp = pin.computeJointTorqueRegressor(pm, data, q, qd, qdd) @ A
        rows.append(np.hstack([Yp / r[:, None], drive_columns(model, qd, qdd)]))
    W = np.vstack(rows)
    c = list(bp.independent)
    checked = 0
    for d in range(13 * n):
        column = [bp.exact[a][d] for a in range(bp.count)]
        if d in c or any(x is None for x in column):
            continue
        k = np.array([float(x) for x in column])
        # a column in no base parameter is zero: against the whole matrix, Pinocchio's round-off
        terms = np.abs(W[:, d]) + np.abs(W[:, c] * k).sum(axis=1) if np.any(k) else W
        assert np.linalg.norm(W[:, d] - W[:, c] @ k) <= 1e-12 * np.linalg.norm(terms), \
            f"{name}: column {parameter_names(model)[d]}"
        checked += 1
    assert checked > 0


def test_planar_2r_base_parameters_are_the_textbook_s():
    """The planar 2R arm's base parameters against the closed form of the grouping rules (Gautier and
    Khalil, "Direct calculation of minimum set of inertial parameters of serial robots", IEEE Trans.
    Robotics and Automation 6(3), 1990; Khalil and Dombre, "Modeling, Identification and Control of
    Robots", 2002, the planar 2R example): with each link's parameters about its joint's axis
    (ZZ'_i = Izz_i + 2 l_i mx_i + l_i^2 m_i, MX'_i = mx_i + l_i m_i: our standard-DH link frame sits
    at the link's distal end, l_i from the axis along x_i) and Ia_k = r_k^2 J_m,k, Fv_k = r_k^2 B_k,
    Fc_k = r_k F_c,k on the joint side, they are ZZR1 = ZZ'_1 + l_1^2 m_2 + Ia_1,
    MXR1 = MX'_1 + l_1 m_2, MY1 = my_1, ZZ'_2, MX'_2, MY2 = my_2, Ia_2, Fv_1, Fc_1, Fv_2, Fc_2.
    Ours are other combinations of the same space: the rows span the same 11 functionals of pi,
    exactly."""
    import sympy as sp

    model = load_model("planar_2r")
    bp = base_parameters(model)
    std = parameter_names(model)
    at = {nm: i for i, nm in enumerate(std)}
    (s, e) = (j.name for j in model.joints)
    l1, l2 = (Fraction(repr(j.a)) for j in model.joints)
    r1, r2 = (Fraction(repr(j.actuator.gear_ratio)) for j in model.joints)
    textbook = [
        {f"Izz_{s}": 1, f"mx_{s}": 2 * l1, f"m_{s}": l1 ** 2, f"m_{e}": l1 ** 2, f"Jm_{s}": r1 ** 2},   # ZZR1
        {f"mx_{s}": 1, f"m_{s}": l1, f"m_{e}": l1},                                                       # MXR1
        {f"my_{s}": 1},                                                                                    # MY1
        {f"Izz_{e}": 1, f"mx_{e}": 2 * l2, f"m_{e}": l2 ** 2},                                            # ZZ'2
        {f"mx_{e}": 1, f"m_{e}": l2},                                                                      # MX'2
        {f"my_{e}": 1},                                                                                    # MY2
        {f"Jm_{e}": r2 ** 2}, {f"B_{s}": r1 ** 2}, {f"Fc_{s}": r1}, {f"B_{e}": r2 ** 2}, {f"Fc_{e}": r2},
    ]
    T = sp.zeros(len(textbook), len(std))
    for i, row in enumerate(textbook):
        for nm, x in row.items():
            T[i, at[nm]] = sp.Rational(x.numerator, x.denominator)
    assert all(x is not None for row in bp.exact for x in row)
    P = sp.Matrix([[sp.Rational(x.numerator, x.denominator) for x in row] for row in bp.exact])
    assert bp.count == len(textbook) == T.rank() == P.rank()
    assert P.col_join(T).rank() == len(textbook)


def exact_motor_regressor(model, dyn, t, qd, qdd):
    """``Y_m`` (n x 13 n, pi's order) exactly, from SymPy's derivation with symbolic link parameters
    (:func:`sdt_sym.symbolic.dynamics.derive`, exact numbers), at the rational state
    ``cos q_i = (1 - t_i^2) / (1 + t_i^2)``, ``sin q_i = 2 t_i / (1 + t_i^2)``, ``qd``, ``qdd``; the
    drive columns of eq. (2) written out."""
    import sympy as sp

    n = model.n
    at = {nm: i for i, nm in enumerate(parameter_names(model))}
    sub = {}
    for i in range(n):
        ti = sp.Rational(t[i].numerator, t[i].denominator)
        sub[sp.cos(dyn.q[i])], sub[sp.sin(dyn.q[i])] = (1 - ti ** 2) / (1 + ti ** 2), 2 * ti / (1 + ti ** 2)
        sub[dyn.qd[i]] = sp.Rational(qd[i].numerator, qd[i].denominator)
        sub[dyn.qdd[i]] = sp.Rational(qdd[i].numerator, qdd[i].denominator)
    W = sp.zeros(n, 13 * n)
    for k, j in enumerate(model.joints):
        e = sp.expand(dyn.tau[k].xreplace(sub))
        assert e.free_symbols <= set(dyn.parameters)
        r = sp.Rational(repr(j.actuator.gear_ratio))
        for p in dyn.parameters:
            W[k, at[str(p)]] = e.coeff(p) / r
        W[k, 10 * n + 3 * k] = r * sub[dyn.qdd[k]]
        W[k, 10 * n + 3 * k + 1] = r * sub[dyn.qd[k]]
        W[k, 10 * n + 3 * k + 2] = sp.sign(sub[dyn.qd[k]])
    return W


@pytest.mark.parametrize("name", ["planar_2r", "sdt", pytest.param("arm7", marks=pytest.mark.slow),
                                  pytest.param("puma560", marks=pytest.mark.slow)])
def test_exact_coefficients_are_exact(name):
    """Every column the generator gives exact coefficients holds exactly, in rational arithmetic, at
    two rational states of SymPy's derivation of the dynamics (exact numbers throughout): a check
    independent of the regressor and of the round-off check that chose them."""
    import sympy as sp

    from sdt_sym.symbolic.dynamics import derive

    model = load_model(name)
    n = model.n
    bp = base_parameters(model)
    dyn = derive(model, symbolic_inertia=True, closed_form=False)
    exact = [d for d in range(13 * n) if d not in bp.independent and all(row[d] is not None for row in bp.exact)]
    assert exact
    rng = np.random.default_rng(17)
    for _ in range(2):
        t = [Fraction(int(rng.integers(1, 30)), int(rng.integers(1, 30))) for _ in range(n)]
        qd = [Fraction(int(rng.integers(1, 20)) * int(rng.choice([-1, 1])), 7) for _ in range(n)]
        qdd = [Fraction(int(rng.integers(-20, 20)), 11) for _ in range(n)]
        W = exact_motor_regressor(model, dyn, t, qd, qdd)
        for d in exact:
            k = [sp.Rational(row[d].numerator, row[d].denominator) for row in bp.exact]
            combination = sum((W[:, c] * x for c, x in zip(bp.independent, k) if x != 0), sp.zeros(n, 1))
            assert W[:, d] == combination, f"{name}: column {parameter_names(model)[d]}"
