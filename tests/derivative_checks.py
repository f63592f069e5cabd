"""``check_derivatives``: every derivative function of a model against Pinocchio and against differences.

Shared by ``tests/codegen/test_derivatives.py`` (the bundled models and generic chains) and
``tests/codegen/test_joint_lanes.py`` (the joint-lane kernel compiled alone).
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from helpers import assert_rel
from references import pinocchio_model

#: Step of the differences: a fourth-order stencil, truncation ~ h^4, rounding ~ eps / h.
H = 1e-3
REL = 1e-9


def _differences(f, x, h=H):
    """d f / d x by the five-point stencil (f(x-2h) - 8 f(x-h) + 8 f(x+h) - f(x+2h)) / 12h, column by column."""
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((f(x - 2 * e) - 8 * f(x - e) + 8 * f(x + e) - f(x + 2 * e)) / (12 * h))
    return np.array(cols).T


def _drive(model):
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    bm = np.array([j.actuator.viscous_friction for j in model.joints])
    return r, jm, bm


def _sym(upper):
    """Pinocchio fills only the upper triangle of D^-1."""
    a = np.array(upper)
    return np.triu(a) + np.triu(a, 1).T


def check_derivatives(model, call, count: int, seed: int, differences: bool = True):
    """Every derivative function of ``call(key, *args)`` (flat outputs) at ``count`` seeded states."""
    n = model.n
    pm = pinocchio_model(model)
    data = pm.createData()
    r, jm, bm = _drive(model)
    pa = pinocchio_model(model)
    pa.armature[:] = jm * r ** 2
    da = pa.createData()
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q, qd, qdd = rng.uniform(-math.pi, math.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        tau = pin.rnea(pm, data, q, qd, qdd)
        # joint side, against Pinocchio
        dq, dqd = (x.reshape(n, n) for x in call("inverse_dynamics_derivatives", q, qd, qdd))
        rq, rv, ra = (np.array(x) for x in pin.computeRNEADerivatives(pm, data, q, qd, qdd))
        assert_rel(dq, rq, REL, "dtau/dq")
        assert_rel(dqd, rv, REL, "dtau/dqd")
        fq, fqd, ft = (x.reshape(n, n) for x in call("forward_dynamics_derivatives", q, qd, tau))
        aq, av, at = (np.array(x) for x in pin.computeABADerivatives(pm, data, q, qd, tau))
        assert_rel(fq, aq, REL, "dqdd/dq")
        assert_rel(fqd, av, REL, "dqdd/dqd")
        assert_rel(ft, _sym(at), REL, "dqdd/dtau")
        # motor side: r tau_m = (D + diag(J_m r^2)) qdd + tau_v + g + diag(B r^2) qd
        tq, tqd, tqdd = (x.reshape(n, n) for x in call("motor_inverse_dynamics_derivatives", q, qd, qdd))
        assert_rel(tq, rq / r[:, None], REL, "dtau_m/dq")
        assert_rel(tqd, (rv + np.diag(bm * r ** 2)) / r[:, None], REL, "dtau_m/dqd")
        assert_rel(tqdd, (_sym(pin.crba(pm, data, q)) + np.diag(jm * r ** 2)) / r[:, None], REL, "dtau_m/dqdd")
        taum = rng.uniform(-1, 1, n) * np.maximum(np.abs(tau) / r, 1e-3)
        tau_j = r * taum - bm * r ** 2 * qd                   # the torque the joints see
        assert_rel(call("motor_forward_dynamics", q, qd, taum), pin.aba(pa, da, q, qd, tau_j), REL, "armature")
        mq, mqd, mt = (x.reshape(n, n) for x in call("motor_forward_dynamics_derivatives", q, qd, taum))
        bq, bv, bt = (np.array(x) for x in pin.computeABADerivatives(pa, da, q, qd, tau_j))
        bt = _sym(bt)
        assert_rel(mq, bq, REL, "motor dqdd/dq")
        assert_rel(mqd, bv - bt * (bm * r ** 2)[None, :], REL, "motor dqdd/dqd")
        assert_rel(mt, bt * r[None, :], REL, "motor dqdd/dtau_m")
        if not differences:
            continue
        # against differences of the generated dynamics themselves
        assert_rel(dq, _differences(lambda x: call("inverse_dynamics", x, qd, qdd), q), REL, "dtau/dq, differences")
        assert_rel(dqd, _differences(lambda x: call("inverse_dynamics", q, x, qdd), qd), REL, "dtau/dqd, differences")
        for key, u, blocks in (("forward_dynamics", tau, (fq, fqd, ft)),
                               ("motor_forward_dynamics", taum, (mq, mqd, mt))):
            for k, (blk, what) in enumerate(zip(blocks, ("q", "qd", key.replace("forward_dynamics", "input")))):
                x0 = (q, qd, u)[k]

                def f(x, k=k):
                    args = [q, qd, u]
                    args[k] = x
                    return call(key, *args)
                assert_rel(blk, _differences(f, x0), REL, f"{key} d/d{what}, differences")
