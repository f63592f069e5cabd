"""The generated derivatives of the dynamics against Pinocchio and against differences.

``inverse_dynamics_derivatives``, ``forward_dynamics_derivatives`` and the motor-side
``motor_inverse_dynamics_derivatives`` and ``motor_forward_dynamics_derivatives`` are
checked, entry by entry, against

* Pinocchio's analytical derivatives (``computeRNEADerivatives``,
  ``computeABADerivatives``; Carpentier and Mansard, RSS 2018) of a model built
  from the same numbers; the motor side against Pinocchio with the rotors as its
  ``armature`` (J_m r^2) and the viscous friction moved into the torque
  (tau = r tau_m - B r^2 qd), so its derivatives follow by the chain rule;
* fourth-order central differences of the generated dynamics themselves
  (``inverse_dynamics``, ``forward_dynamics``, ``motor_forward_dynamics``),

to 1e-9 relative (to the largest entry of the reference matrix), on the bundled
models' compiled C and on generic chains with prismatic joints through the CasADi
functions (whose C the joint-type tests compare with the CasADi over every function
of the manifest).
"""
from __future__ import annotations

import numpy as np
import pytest

import pinocchio as pin

from derivative_checks import check_derivatives
from helpers import MODELS, assert_batch_close, assert_rel, casadi_call, chain_dict, chain_model, needs_cc
from references import pinocchio_model

#: Bundled models whose library no other test of the default run compiles: their C in the slow run
#: (their serialized CasADi functions, the same functions, in every run).
_SLOW_C = {"puma560", "arm7"}


@needs_cc
@pytest.mark.cc
@pytest.mark.parametrize("name", [pytest.param(m, marks=[pytest.mark.slow] if m in _SLOW_C else []) for m in MODELS])
def test_bundled_models_compiled_derivatives_against_pinocchio_and_differences_ref(name, generated):
    _check_bundled(name, generated, "c")


@pytest.mark.parametrize("name", sorted(_SLOW_C & set(MODELS)))
def test_bundled_models_casadi_derivatives_against_pinocchio_and_differences_ref(name, generated):
    _check_bundled(name, generated, "casadi")


def _check_bundled(name, generated, backend):
    from sdt_sym.runtime.loader import load_dynamics

    dyn = load_dynamics(generated(name), backend=backend)
    model = __import__("sdt_sym").load_model(name)

    def call(key, *args):
        out = getattr(dyn, key)(*args)
        return tuple(np.ravel(o) for o in out) if isinstance(out, tuple) else np.ravel(out)

    check_derivatives(model, call, count=4, seed=11)


@pytest.mark.parametrize("n, prismatic", [
    (6, (1, 4)), (7, (2,)),
    pytest.param(12, (0, 5, 9), marks=pytest.mark.slow)])
def test_generic_chains_derivatives_against_pinocchio_and_differences_ref(n, prismatic):
    model = chain_model(n, 300 + n, "standard" if n != 7 else "modified", prismatic)
    call, forms = casadi_call(model)
    # the generic chains' smallest form is the analytical recursion (instruction counts; benchmarks/derivatives.py)
    assert forms["inverse_dynamics_derivatives"] == "recursive tau, recursive analytical"
    check_derivatives(model, call, count=3, seed=n)


@pytest.mark.parametrize("quarter, symbolic", [(False, False), (True, False), (False, True)])
def test_the_analytical_recursion_on_every_joint_kind_against_pinocchio_ref(quarter, symbolic):
    # Trace.rnea_derivatives alone (whatever form the generator picks): revolute, prismatic and
    # helical joints of both pitches, generic and quarter-turn geometry; with symbolic inertial
    # parameters (Trace.parametric) the bodies' inertias take the path about the joint origin,
    # with numbers the path about the centre of mass
    import casadi as ca

    from sdt_sym.codegen.trace import Trace, body_vector
    from sdt_sym.model.robot import parse_model

    d = chain_dict(5, 41, "modified", prismatic=(1,), quarter=quarter)
    for i, pitch in {2: 0.04, 4: -0.2}.items():
        d["joint"][i]["type"] = "helical"
        d["joint"][i]["pitch"] = pitch
    model = parse_model(d, source="kinds.toml", sha256=f"kinds{quarter}")
    n = model.n
    q, qd, qdd = (ca.SX.sym(s_, n) for s_ in ("q", "qd", "qdd"))
    if symbolic:
        tr, p = Trace.parametric(model)
        dq, dqd = tr.rnea_derivatives(q, qd, qdd)
        values = [x for b in Trace(model).bodies for x in body_vector(b)]
        g = ca.Function("d", [q, qd, qdd, p], [ca.vertcat(*[ca.horzcat(*r) for r in m]) for m in (dq, dqd)])

        def f(*x):
            return g(*x, values)
    else:
        dq, dqd = Trace(model).rnea_derivatives(q, qd, qdd)
        f = ca.Function("d", [q, qd, qdd], [ca.vertcat(*[ca.horzcat(*r) for r in m]) for m in (dq, dqd)])
    pm = pinocchio_model(model)
    data = pm.createData()
    assert [pm.joints[k].shortname() for k in (2, 3, 5)] == ["JointModelPZ", "JointModelHZ", "JointModelHZ"]
    rng = np.random.default_rng(2)
    for _ in range(10):
        x = [rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)]
        rq, rv, _ = pin.computeRNEADerivatives(pm, data, *x)
        got_q, got_v = (np.array(m_) for m_ in f(*x))
        assert_rel(got_q, rq, 1e-11, "dtau/dq")
        assert_rel(got_v, rv, 1e-11, "dtau/dqd")


def test_batch_derivatives_equal_one_call_each_and_refuse_bad_input():
    import sdt_sym

    dyn = sdt_sym.load_dynamics("sdt")
    n = dyn.n
    rng = np.random.default_rng(5)
    Q, QD, U = (rng.uniform(-2, 2, (6, n)) for _ in range(3))
    for key in ("inverse_dynamics_derivatives", "forward_dynamics_derivatives",
                "motor_inverse_dynamics_derivatives", "motor_forward_dynamics_derivatives"):
        f = getattr(dyn, key)
        batch = f(Q, QD, U)
        assert all(b.shape == (6, n, n) for b in batch)
        for s in range(6):
            for got, one in zip(batch, f(Q[s], QD[s], U[s])):
                assert_batch_close(one, got[s], got, key)
        keep = [a.copy() for a in (Q, QD, U)]
        bad_q = Q.copy()
        bad_q[2, 1] = np.inf
        for args, err, text in (((Q[0, :-1], QD[0], U[0]), ValueError, f"q must have shape ({n},) or (N, {n})"),
                                ((bad_q, QD, U), ValueError, "q[2, 1] is not finite"),
                                ((Q, QD[:5], U), ValueError, "has 5 samples"),
                                ((Q.astype(str), QD, U), TypeError, "must be real numbers"),
                                ((Q, QD), TypeError, "takes 3 arguments")):
            with pytest.raises(err, match=text.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
                f(*args)
        for a, k in zip((Q, QD, U), keep):
            np.testing.assert_array_equal(a, k)
