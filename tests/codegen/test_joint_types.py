"""The helical joint against Pinocchio, and the one layout rule of the generated C.

The helical joint (``type = "helical"``, ``pitch`` m/rad) is checked against
Pinocchio's ``JointModelHZ(pitch)`` (Pinocchio 4.1, joint-helical.hpp) built from the
same numbers: the mass matrix (``crba``) and inverse dynamics (``rnea``) at seeded
random states through the exact closed forms of ``derive``, the CasADi trace and
the compiled C, every generated function through ``compare_with_pinocchio``.

Layout: every C output is row-major by construction (``casadi_export._fn``) and every
input has its own length.  A test-only function with a 3 x n point Jacobian (not
square, so a transposition cannot pass) and an input of length 3 beside one of
length n is generated with a helical chain's; each function's C output is compared
with its CasADi output (the fallback's path), and the Jacobian with Pinocchio's.
The bundled SDT's committed C is compared with its CasADi functions the same way.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import assert_batch_close, assert_rel, casadi_call, chain_dict, compare_with_pinocchio, needs_cc, pin_with_point, states
from sdt_sym.codegen import emit
from sdt_sym.codegen.casadi_export import _fn, build_functions
from sdt_sym.codegen.trace import Trace
from sdt_sym.model.robot import ModelError, numeric_mass_matrix, parse_model
from sdt_sym.model.urdf import export_urdf
from references import link_transforms, numpy_rnea, pinocchio_mass_matrix, pinocchio_model
from sdt_sym.symbolic.dynamics import derive


def helical_chain(n: int, seed: int, helical: dict, prismatic=(), quarter: bool = False):
    """A random chain of ``helpers.chain_dict`` with joints ``helical`` = {index: pitch}."""
    d = chain_dict(n, seed, "standard", prismatic, quarter=quarter)
    for i, pitch in helical.items():
        d["joint"][i]["type"] = "helical"
        d["joint"][i]["pitch"] = pitch
    return parse_model(d, source="helical.toml", sha256=f"helical{n}{seed}{helical}{prismatic}{quarter}")


def test_helical_joint_through_derive_against_pinocchio_ref():
    # quarter-turn angles: the closed forms expand; pitches of both signs, a prismatic joint between
    model = helical_chain(3, 21, {0: 0.05, 2: -0.3}, prismatic=(1,), quarter=True)
    assert [j.kind for j in model.joints] == ["helical", "prismatic", "helical"]
    dyn = derive(model, closed_form=True)
    assert dyn.closed_form
    D = sp.lambdify([list(dyn.q)], dyn.mass_matrix, "numpy")
    tau = sp.lambdify([list(dyn.q), list(dyn.qd), list(dyn.qdd)], dyn.tau, "numpy")
    pm = pinocchio_model(model)
    data = pm.createData()
    assert [pm.joints[k].shortname() for k in (1, 3)] == ["JointModelHZ"] * 2
    q, qd, qdd = states(3, 40, seed=3)
    for x, xd, xdd in zip(q, qd, qdd):
        D_ref = pinocchio_mass_matrix(pm, data, x)
        tau_ref = pin.rnea(pm, data, x, xd, xdd)
        assert_rel(np.array(D(x), dtype=float), D_ref, 1e-10, "closed-form D")
        assert_rel(np.ravel(tau(x, xd, xdd)), tau_ref, 1e-10, "symbolic tau")
        assert_rel(numeric_mass_matrix(model, x), D_ref, 1e-10, "the reader's D")
        assert_rel(numpy_rnea(model, x, xd, xdd), tau_ref, 1e-10, "numpy_rnea")


def test_helical_joint_through_the_trace_against_pinocchio_ref():
    # generic angles: every function traced, each against Pinocchio (h_ijk, points, forward dynamics too)
    model = helical_chain(4, 22, {1: 0.02, 3: -0.15}, prismatic=(2,))
    call, forms = casadi_call(model)
    compare_with_pinocchio(model, call, count=10, seed=22, rel=1e-10)


@pytest.mark.slow
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 5), seed=st.integers(0, 2**31), quarter=st.booleans(),
       kinds=st.lists(st.sampled_from(["revolute", "prismatic", "helical"]), min_size=5, max_size=5),
       pitches=st.lists(st.floats(-0.5, 0.5).filter(lambda x: abs(x) > 1e-3), min_size=5, max_size=5))
def test_random_chains_of_every_kind_against_pinocchio_ref(n, seed, quarter, kinds, pitches):
    model = helical_chain(n, seed, {i: pitches[i] for i in range(n) if kinds[i] == "helical"},
                          prismatic=tuple(i for i in range(n) if kinds[i] == "prismatic"), quarter=quarter)
    call, _ = casadi_call(model)
    compare_with_pinocchio(model, call, count=4, seed=seed)
    pm = pinocchio_model(model)
    data = pm.createData()
    q, qd, qdd = (np.random.default_rng(seed).uniform(-1, 1, n) for _ in range(3))
    assert_rel(numpy_rnea(model, q, qd, qdd), pin.rnea(pm, data, q, qd, qdd), 1e-12, "numpy_rnea")
    assert_rel(numeric_mass_matrix(model, q), pinocchio_mass_matrix(pm, data, q), 1e-12, "the reader's D")


def test_helical_joint_model_file_errors_are_one_line():
    d = chain_dict(2, 1, "standard")
    d["joint"][1]["type"] = "helical"
    for extra, fragment in [({}, "a helical joint needs pitch"), ({"pitch": 0}, "pitch must not be 0"),
                            ({"pitch": "0.1"}, "pitch must be a number"),
                            ({"pitch": 0.1, "theta": 0.2}, "theta is for prismatic joints"),
                            ({"pitch": 1e9}, "pitch is 1e+09; at most 1000 m/rad")]:
        dj = {**d, "joint": [d["joint"][0], {**d["joint"][1], **extra}]}
        with pytest.raises(ModelError) as exc:
            parse_model(dj, source="h.toml")
        assert str(exc.value).count("\n") == 0 and fragment in str(exc.value), (extra, str(exc.value))
        assert str(exc.value).startswith("h.toml: joint 'j2': ")
    bad = {**d, "joint": [{**d["joint"][0], "pitch": 0.1}, {**d["joint"][1], "pitch": 0.1}]}
    with pytest.raises(ModelError, match="joint 'j1': pitch is for helical joints, not revolute"):
        parse_model(bad, source="h.toml")
    # URDF has no helical joint: the export refuses in one line naming the file and the joint
    good = parse_model({**d, "joint": [d["joint"][0], {**d["joint"][1], "pitch": 0.1}]}, source="h.toml")
    with pytest.raises(ModelError) as exc:
        export_urdf(good)
    assert str(exc.value) == "h.toml: joint 'j2': URDF has no helical joint; keep this model in a model file (.toml)"


# ----------------------------------------------------------------------------- layout
def _with_probe(build):
    """``build_functions`` plus a test-only function ``probe(q, w)``: the tool point's 3 x n
    Jacobian ``J`` (base frame) and ``J^T u`` for a u of length 3 (not ``w``: the
    generated C's work array is called so)."""
    def wrapped(model, closed=None, **options):
        specs, forms = build(model, closed, **options)
        n = model.n
        q, u = ca.SX.sym("q", n), ca.SX.sym("u", 3)
        pt = model.points[0]
        R, o = Trace(model).frames(q)[model.joint_index(pt.link)]
        p = ca.vertcat(*[o[r] + sum(R[r][c] * pt.position[c] for c in range(3)) for r in range(3)])
        J = ca.jacobian(p, q)
        specs.append(_fn(model.name, "probe", [("q", q), ("u", u)], [("J", J, (3, n)), ("jtu", J.T @ u, (n,))],
                         "Test only: the tool point's Jacobian (3 x n) and J^T u."))
        forms["probe"] = "recursive"
        return specs, forms
    return wrapped


def _compare_c_with_casadi(c, cs, count: int, seed: int):
    """Every function of the manifest, C against CasADi, one sample and a batch."""
    rng = np.random.default_rng(seed)
    checked = []
    for key, spec in c.manifest["functions"].items():
        sizes = [s[0] for s in spec["inputs"].values()]
        args = [rng.uniform(-1.5, 1.5, (count, m)) for m in sizes]
        got, ref = getattr(c, key)(*args), getattr(cs, key)(*args)
        got, ref = (got, ref) if isinstance(got, tuple) else ((got,), (ref,))
        for (name, shape), a, b in zip(spec["outputs"].items(), got, ref):
            assert a.shape == b.shape == (count, *shape), (key, name)
            assert_rel(a, b, 1e-12, f"{key}.{name} C vs CasADi", floor=1.0)
        one = getattr(c, key)(*[x[0] for x in args])
        for a, b in zip(one if isinstance(one, tuple) else (one,), got):
            assert_batch_close(a, b[0], b, key)
        checked.append(key)
    return checked


@pytest.mark.slow
@pytest.mark.cc
@needs_cc
def test_helical_and_non_square_outputs_through_the_generated_c_ref(tmp_path, monkeypatch):
    monkeypatch.setenv("SDT_SYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(emit, "build_functions", _with_probe(build_functions))
    import sdt_sym

    model = helical_chain(4, 23, {0: 0.04, 2: -0.2}, prismatic=(1,))
    emit.write_output(emit.render(model, closed_form="never"), tmp_path / "gen")      # generic angles: recursions
    c = sdt_sym.load_dynamics(tmp_path / "gen", backend="c")
    cs = sdt_sym.load_dynamics(tmp_path / "gen", backend="casadi")
    assert c.manifest["functions"]["probe"]["inputs"] == {"q": [4], "u": [3]}
    assert c.manifest["functions"]["probe"]["outputs"] == {"J": [3, 4], "jtu": [4]}
    # the helical chain's C against Pinocchio, every function
    compare_with_pinocchio(model, lambda key, *a: getattr(c, key)(*a), count=20, seed=23, rel=1e-10)
    # every function's C against its CasADi, the probe's non-square J among them
    assert "probe" in _compare_c_with_casadi(c, cs, count=25, seed=4)
    # and the Jacobian against Pinocchio's (so neither side is transposed)
    pm = pin_with_point(model)
    data = pm.createData()
    fid = pm.getFrameId("tool")
    u = np.array([0.3, -1.2, 0.7])
    for x in np.random.default_rng(9).uniform(-math.pi, math.pi, (10, 4)):
        Jp = pin.computeFrameJacobian(pm, data, x, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
        for dyn in (c, cs):
            J, jtu = dyn.probe(x, u)
            assert_rel(J, Jp, 1e-10, f"J ({dyn.backend})", floor=1.0)
            assert_rel(jtu, Jp.T @ u, 1e-10, f"J^T u ({dyn.backend})", floor=1.0)
    # each input is checked against its own length
    with pytest.raises(ValueError, match=r"u must have shape \(3,\) or \(N, 3\), got \(4,\)"):
        c.probe(np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match=r"u must have shape \(3,\) or \(N, 3\), got \(4,\)"):
        cs.probe(np.zeros(4), np.zeros(4))


@pytest.mark.cc
@needs_cc
def test_every_generated_function_of_the_sdt_c_equals_casadi():
    import sdt_sym

    c = sdt_sym.load_dynamics("sdt", backend="c")             # the committed generated/sdt
    cs = sdt_sym.load_dynamics("sdt", backend="casadi")
    assert c.directory == cs.directory and c.backend == "c"
    assert set(_compare_c_with_casadi(c, cs, count=25, seed=6)) == set(c.manifest["functions"])


def test_a_matrix_output_in_the_wrong_shape_is_refused():
    q = ca.SX.sym("q", 2)
    M = ca.vertcat(ca.horzcat(q[0], q[1], 0), ca.horzcat(1, q[0] * q[1], 2))      # 2 x 3
    spec = _fn("t", "m", [("q", q)], [("M", M, (2, 3))], "")
    # row-major whatever the shape: the flat output reads row by row
    flat = np.asarray(spec.function(np.array([2.0, 3.0]))).ravel()
    assert list(flat) == [2.0, 3.0, 0.0, 1.0, 6.0, 2.0]
    with pytest.raises(ValueError, match="a 3 x 2 output given as 2 x 3"):
        _fn("t", "m", [("q", q)], [("M", M, (3, 2))], "")


def test_cues_turn_the_head_with_a_helical_joint_ref():
    # the cues' link rotation and rates: a helical joint turns the frame (a prismatic one does not);
    # against Pinocchio's joint placements and spatial velocities and accelerations (LOCAL_WORLD_ALIGNED)
    from sdt_sym.model.kinematics import link_rotations

    model = helical_chain(4, 24, {0: 0.04, 2: -0.2}, prismatic=(1,))
    pm = pinocchio_model(model)
    data = pm.createData()
    q, qd, qdd = states(4, 6, seed=8)
    R, w, wd = link_rotations(model, q, qd, qdd, 3)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    post = link_transforms(model)[3][1]
    for k in range(len(q)):
        pin.forwardKinematics(pm, data, q[k], qd[k], qdd[k])
        assert_rel(R[k], data.oMi[4].rotation @ post[:3, :3], 1e-12, "R", floor=1.0)
        assert_rel(w[k], pin.getVelocity(pm, data, 4, frame).angular, 1e-12, "w", floor=1.0)
        assert_rel(wd[k], pin.getAcceleration(pm, data, 4, frame).angular, 1e-12, "wd", floor=1.0)
