"""Generic serial chains: any fixed angles and offsets, full inertia tensors, prismatic joints.

Every generated function is checked against Pinocchio (``pip install pin``) built
from the same numbers, at 100+ seeded random states: inverse dynamics (``rnea``),
mass matrix (``crba``), gravity, forward dynamics (``aba``), the velocity terms,
the Coriolis coefficients through ``C(q, qd) qd`` and, each h_ijk, as the
Christoffel symbols of Pinocchio's mass matrix (central differences), and point kinematics (frame
position, velocity and classical acceleration).  A property-based test draws
random valid chains; the compiled C is checked on a few fixed ones.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

import pinocchio as pin
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import (assert_rel, casadi_call, chain_dict, chain_model, compare_with_pinocchio, needs_cc, rendered,
                     run_cli)
from sdt_sym import ModelError, load_model
from sdt_sym.codegen.emit import render, write_output
from sdt_sym.symbolic.dynamics import closed_forms
from sdt_sym.model.robot import parse_model
from references import numpy_rnea, pinocchio_model, rtb_robot


# ----------------------------------------------------------------------------- tests
_CHAINS = dict(n=st.integers(1, 6), seed=st.integers(0, 2**31), convention=st.sampled_from(["standard", "modified"]),
               kinds=st.lists(st.booleans(), min_size=6, max_size=6), quarter=st.booleans())


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**_CHAINS)
def test_random_chains_against_pinocchio_ref(n, seed, convention, kinds, quarter):
    random_chain_against_pinocchio(n, seed, convention, kinds, quarter)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(**_CHAINS)
def test_random_chains_against_pinocchio_many_ref(n, seed, convention, kinds, quarter):
    random_chain_against_pinocchio(n, seed, convention, kinds, quarter)


def random_chain_against_pinocchio(n, seed, convention, kinds, quarter):
    prismatic = tuple(i for i in range(n) if kinds[i])
    model = chain_model(n, seed, convention, prismatic, quarter=quarter)
    call, _ = casadi_call(model)
    compare_with_pinocchio(model, call, count=8, seed=seed)
    # the project's own numpy oracle agrees with Pinocchio too, prismatic joints included
    pm = pinocchio_model(model)
    data = pm.createData()
    q, qd, qdd = (np.random.default_rng(seed).uniform(-1, 1, n) for _ in range(3))
    assert_rel(numpy_rnea(model, q, qd, qdd), pin.rnea(pm, data, q, qd, qdd), 1e-12, "numpy_rnea")


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_closed_and_recursive_forms_agree_on_quarter_angle_chains(convention):
    # Closed forms exist for quarter angles; each function then has two independent
    # derivations (ring expansion of SymPy passes, CasADi trace of CRBA / RNEA).
    model = chain_model(4, 7, convention, prismatic=(1,), quarter=True)
    closed = closed_forms(model, budget=None)
    assert closed is not None
    call_c, forms_c = casadi_call(model, closed)
    call_r, forms_r = casadi_call(model, None)
    assert set(forms_r.values()) <= {"recursive"} | {v for v in forms_r.values() if "recursive" in v}
    assert "closed" in forms_c.values()
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd, qdd = (rng.uniform(-3, 3, 4) for _ in range(3))
        for key, args in (("mass_matrix", (q,)), ("coriolis_coefficients", (q,)), ("gravity_torques", (q,)),
                          ("inverse_dynamics", (q, qd, qdd)), ("forward_dynamics", (q, qd, qdd)),
                          ("load_torque", (q, qd, qdd)), ("effective_inertia", (q,))):
            assert_rel(call_c(key, *args), call_r(key, *args), 1e-11, key, floor=1.0)


@needs_cc
@pytest.mark.parametrize("n, convention, prismatic", [
    (3, "standard", (1,)),
    # the longer compiles (lane kernels, derivatives, regressors) in the slow set
    pytest.param(5, "modified", (0, 3), marks=pytest.mark.slow),
    pytest.param(7, "standard", (), marks=pytest.mark.slow)])
def test_compiled_generic_chains_against_pinocchio_ref(n, convention, prismatic, tmp_path, monkeypatch):
    monkeypatch.setenv("SDT_SYM_CACHE", str(tmp_path / "cache"))
    import sdt_sym

    model = chain_model(n, 100 + n, convention, prismatic)
    t0 = time.perf_counter()
    files = render(model)
    manifest = json.loads(files["manifest.json"])
    # generic geometry: the closed forms are not expanded, every function is the recursion
    assert manifest["closed_form"] == {"mode": "auto", "expanded": False}
    forms = {k: f["form"] for k, f in manifest["functions"].items()}
    assert {f for k, f in forms.items() if not k.endswith("_derivatives")} <= {
        "recursive", "ldlt(recursive D, recursive tau_v + g)", "recursive D, recursive tau_v + g",
        "recursive tau, recursive D", "recursive D"}
    assert all("recursive" in f and "closed" not in f for k, f in forms.items() if k.endswith("_derivatives"))
    assert time.perf_counter() - t0 < 120          # a bound against a hang, not a benchmark
    write_output(files, tmp_path / "gen")
    dyn = sdt_sym.load_dynamics(tmp_path / "gen", backend="c")

    def call(key, *args):
        return getattr(dyn, key)(*args)
    compare_with_pinocchio(model, call, count=100, seed=n)
    # and against Corke's toolbox, built from the DH table by its own (M)DH link classes.
    # Its Python Newton-Euler (rne_python): toolbox 1.5's compiled rne, and the inertia()
    # built on it, give D_11 = 0 for a modified-DH chain whose first joint is prismatic.
    robot = rtb_robot(model, tool=model.points[0].position)
    eye, zero = np.eye(n), np.zeros(n)
    mass = sum(j.link.mass for j in model.joints)
    for q, qd, qdd in np.random.default_rng(n).uniform(-2, 2, (10, 3, n)):
        assert_rel(dyn.inverse_dynamics(q, qd, qdd), robot.rne_python(q, qd, qdd), 1e-9, "tau vs rtb")
        D = np.column_stack([robot.rne_python(q, zero, eye[k], gravity=[0, 0, 0]) for k in range(n)])
        assert_rel(dyn.mass_matrix(q), D, 1e-9, "D vs rtb")
        assert_rel(dyn.point("tool", q, qd, qdd)[0], robot.fkine(q).t, 1e-9, "tool vs rtb", floor=1.0)
        if model.joints[0].kind == "prismatic":     # the whole chain slides with joint 1
            assert dyn.mass_matrix(q)[0, 0] == pytest.approx(mass, rel=1e-12)
    # batches agree with single calls
    Q = np.random.default_rng(1).uniform(-2, 2, (20, n))
    assert_rel(dyn.inverse_dynamics(Q, Q, Q), np.array([dyn.inverse_dynamics(x, x, x) for x in Q]), 1e-15, "batch")


def test_sdt_keeps_its_closed_forms_and_never_gives_the_same_numbers():
    auto = rendered("sdt")
    never = rendered("sdt", closed_form="never")
    ma, mn = json.loads(auto["manifest.json"]), json.loads(never["manifest.json"])
    assert ma["closed_form"]["expanded"] and not mn["closed_form"]["expanded"]
    for key in ("inverse_dynamics", "mass_matrix", "coriolis_coefficients", "gravity_torques", "velocity_terms"):
        assert ma["functions"][key]["form"] == "closed", key
        assert mn["functions"][key]["form"] == "recursive", key
        # the closed form was chosen because it is shorter
        assert ma["functions"][key]["instructions"] <= mn["functions"][key]["instructions"], key
    assert "d_{11}" in auto["equations.md"].decode()
    assert "d_{11}" not in never["equations.md"].decode()
    model = load_model("sdt")
    call_a, _ = casadi_call(model, closed_forms(model))
    call_n, _ = casadi_call(model, None)
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, qd, qdd = (rng.uniform(-3, 3, 4) for _ in range(3))
        assert_rel(call_a("inverse_dynamics", q, qd, qdd), call_n("inverse_dynamics", q, qd, qdd), 1e-12, "tau")
        assert_rel(call_a("forward_dynamics", q, qd, qdd), call_n("forward_dynamics", q, qd, qdd), 1e-11, "qdd")


def test_generic_chain_generates_quickly_from_the_command_line(tmp_path):
    import tomllib  # noqa: F401  (the model file below is TOML written by hand)

    d = chain_dict(6, 42, "modified", prismatic=(2,))
    lines = [f'name = "{d["name"]}"', f'convention = "{d["convention"]}"', "gravity = [0.0, 0.0, -9.81]"]
    for j in d["joint"]:
        lines.append("[[joint]]")
        for key in ("name", "type", "a", "alpha", "d", "offset", "theta"):
            if key in j:
                v = j[key]
                lines.append(f"{key} = {json.dumps(v) if isinstance(v, str) else repr(v)}")
        link = j["link"]
        lines.append("[joint.link]")
        lines.append(f"mass = {link['mass']!r}")
        lines.append(f"com = {link['com']!r}")
        lines.append("inertia = { " + ", ".join(f"{k} = {float(v)!r}" for k, v in link["inertia"].items()) + " }")
    path = tmp_path / "chain6.toml"
    path.write_text("\n".join(lines) + "\n")
    proc = run_cli(["--model", str(path), "--out", str(tmp_path / "out"), "--no-compile"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "closed forms not expanded" in proc.stderr
    eq = (tmp_path / "out" / "equations.md").read_text()
    assert "not expanded" in eq and "| 3 | j3 | prismatic |" in eq


@pytest.mark.parametrize("extra, fragment", [
    ({"type": "prismatic", "offset": 0.1}, "offset is for revolute and helical joints"),
    ({"theta": 0.2}, "theta is for prismatic joints"),
    ({"type": "prismatc"}, "did you mean 'prismatic'"),
    ({"type": 3}, 'type must be "revolute", "prismatic" or "helical"'),
])
def test_bad_joint_types_are_one_line_each(extra, fragment):
    d = chain_dict(2, 1, "standard")
    j = d["joint"][1]
    j.pop("offset")
    j.update(extra)
    with pytest.raises(ModelError) as exc:
        parse_model(d, source="chain.toml")
    assert len(exc.value.problems) == 1, exc.value.problems
    assert exc.value.problems[0].startswith("chain.toml: joint 'j2': ") and fragment in exc.value.problems[0]


RP_MODEL = """
name = "rp_arm"
title = "Turntable with a telescoping arm (revolute, then prismatic)"
convention = "standard"
gravity = [0.0, 0.0, -9.81]

[[joint]]
name = "turn"
a = 0.0
alpha = "-pi/2"
d = 0.5
[joint.link]
mass = 8.0
com = [0.0, 0.05, 0.0]
inertia = { xx = 0.3, yy = 0.2, zz = 0.3 }
[joint.actuator]
rotor_inertia = 2e-4
gear_ratio = 50.0
rated_torque = 20.0
rated_speed = 300.0

[[joint]]
name = "reach"
type = "prismatic"
a = 0.0
alpha = 0.0
d = 0.2
q_limits = [0.0, 0.8]
[joint.link]
mass = 3.0
com = [0.0, 0.0, -0.25]
inertia = { xx = 0.06, yy = 0.06, zz = 0.004 }
[joint.actuator]
rotor_inertia = 5e-5
gear_ratio = 1256.6370614359173   # a 5 mm ball screw: 2 pi / 0.005 motor rad per metre
rated_torque = 2.0
rated_speed = 400.0

[structure]
lowest_natural_frequency = 60.0

[[point]]
name = "tool"
link = "reach"
position = [0.0, 0.0, 0.0]
"""

RP_MOTION = """
name = "rp_moves"
model = "rp_arm"
interpolation_period = 0.001
profile = "trapezoidal"

[[joint]]
name = "turn"
[[joint.segment]]
target = 1.0
qd_max = 0.5
qdd_max = 1.0
dwell = 0.5

[[joint]]
name = "reach"
start = 0.1
[[joint.segment]]
target = 0.6
qd_max = 0.2
qdd_max = 0.5
delay = 0.5
"""


@pytest.mark.slow
@needs_cc
def test_prismatic_joint_through_tuning_and_simulation(tmp_path, monkeypatch):
    """A linear drive's effective inertia is J_m + m / r^2 with r in motor rad per metre
    (d_22 of a prismatic joint is the mass it moves, whatever the arm's angle), and
    tune and simulate run on it like on a revolute joint."""
    monkeypatch.setenv("SDT_SYM_CACHE", str(tmp_path / "cache"))
    import sdt_sym

    (tmp_path / "rp.toml").write_text(RP_MODEL)
    (tmp_path / "rp_moves.toml").write_text(RP_MOTION)
    model = load_model(tmp_path / "rp.toml")
    assert model.kinds == ("revolute", "prismatic") and model.joints[1].unit == "m"
    write_output(render(model), tmp_path / "gen")
    dyn = sdt_sym.load_dynamics(tmp_path / "gen")
    r2, jm2, m2 = 2 * math.pi / 0.005, 5e-5, 3.0
    for q in np.random.default_rng(2).uniform([-3, 0], [3, 0.8], (20, 2)):
        assert dyn.mass_matrix(q)[1, 1] == pytest.approx(m2, rel=1e-14)
        assert dyn.effective_inertia(q)[1] == pytest.approx(jm2 + m2 / r2**2, rel=1e-13)
        # the tool sits on the turntable's axis plane at radius d2 + q2 (standard DH: z1 horizontal)
        pos, _, _ = dyn.point("tool", q, np.zeros(2), np.zeros(2))
        assert np.hypot(pos[0], pos[1]) == pytest.approx(0.2 + q[1], rel=1e-13)
    tune = run_cli(["tune", "--model", "rp.toml", "--motion", "rp_moves.toml", "--json", "t.json", "-q"], tmp_path)
    assert tune.returncode == 0, tune.stderr
    doc = json.loads((tmp_path / "t.json").read_text())
    reach = doc["joints"][1]
    assert reach["name"] == "reach"
    assert reach["jeff_max"] == pytest.approx(jm2 + m2 / r2**2, rel=1e-9)
    assert reach["variation"] == pytest.approx(0.0, abs=1e-9)
    sim = run_cli(["simulate", "--model", "rp.toml", "--motion", "rp_moves.toml", "--plant", "nonlinear",
                   "--scenario", "nominal", "--json", "s.json", "-q"], tmp_path)
    assert sim.returncode == 0, sim.stderr
    res = json.loads((tmp_path / "s.json").read_text())["scenarios"]["nominal"]
    errs = res["pd"]["max_abs_error"]
    assert len(errs) == 2 and all(math.isfinite(e) for e in errs)
    assert errs[1] < 1e-3                      # metres: the PD loop tracks the reach within a millimetre
