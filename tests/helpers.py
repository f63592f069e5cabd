"""What the tests share, imported as ``helpers`` (``pythonpath = ["tests"]`` in pyproject.toml):
the bundled models and their derivations (once per run), seeded states, the relative
comparison, the command line in a subprocess (``run_cli``, ``sdt_gen``), whether a process
has ended (``gone``), the C compiler mark (``needs_cc``), random generic chains with their
check against Pinocchio, and a timed motion's limit ratios and closed loop.

Fixtures and the hermetic session live in ``conftest.py``; a test module imports its
helpers from here (or from ``hostile``, ``oracle``, ``layering``), never from
``conftest`` or from another test module (``tests/test_collect.py`` checks it).
"""
from __future__ import annotations

import functools
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from sdt_sym import bundled_models, derive, load_model
from sdt_sym.model.robot import parse_model
from references import christoffel_symbols, link_transforms, pinocchio_mass_matrix, pinocchio_model
from sdt_sym.runtime.build import compiler

MODELS = bundled_models()
#: The bundled models as test parameters, the large ones (whose compiled library takes longest to
#: build) in the slow set: the default tier compiles the SDT and the planar arm.
MODELS_BY_COST = [pytest.param(m, marks=pytest.mark.slow) if m in ("arm7", "puma560") else m for m in MODELS]

#: Bundled models whose closed forms SymPy expands in minutes rather than seconds (the
#: 7-DoF arm): tests of their exact symbolic results run in the slow run; their generated
#: code (traced recursions) is checked in every run.
SLOW_SYMBOLIC = frozenset({"arm7"})
#: ``MODELS`` as parameters, those of ``SLOW_SYMBOLIC`` marked slow: for tests that use
#: :func:`derived` or :func:`numeric`.
SYMBOLIC = [pytest.param(m, marks=pytest.mark.slow) if m in SLOW_SYMBOLIC else m for m in MODELS]

#: The session's temporary root, set by ``pytest_configure`` in conftest.py; the user's own
#: HOME as it was before, so a test can check it was not used.
SESSION: dict[str, Path] = {}

#: Skips a test where no C compiler is found (``$CC``, ``cc``, ``gcc``: the generator's own
#: :func:`sdt_sym.runtime.build.compiler`).
needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


@functools.lru_cache(maxsize=None)
def derived(name: str):
    """The exact closed-form dynamics of a bundled model, derived once per run."""
    return derive(load_model(name), closed_form=True)


@functools.lru_cache(maxsize=None)
def rendered(name: str, closed_form: str = "auto") -> dict:
    """``render(name)``: the generated files of a bundled model, made once per run
    (callers must not change the dict)."""
    from sdt_sym.codegen.emit import render

    return render(name, closed_form=closed_form)


class _Numeric(dict):
    """numpy callables of the symbolic results (lambdify with CSE), each made on first use."""

    def __init__(self, name: str):
        super().__init__()
        self.name = name

    def __missing__(self, key: str):
        d = derived(self.name)
        args = [list(d.q), list(d.qd), list(d.qdd)]
        n = d.n
        if key == "h":
            h = sp.Matrix(n * n, n, lambda r, k: d.coriolis_coefficients[r // n, r % n, k])
            fn = sp.lambdify([list(d.q)], h, "numpy", cse=True)
        else:
            expr, per_state = {"tau": (d.tau, True), "D": (d.mass_matrix, False), "g": (d.gravity_torques, False),
                               "load": (d.load_torque, True), "jeff": (d.effective_inertia, False)}[key]
            fn = sp.lambdify(args if per_state else [list(d.q)], expr, "numpy", cse=True)
        self[key] = fn
        return fn


@functools.lru_cache(maxsize=None)
def numeric(name: str) -> dict:
    """numpy callables of the symbolic results: ``tau``, ``D``, ``g``, ``h`` (n^2 x n),
    ``load``, ``jeff``; each lambdified once per run, when a test first asks for it."""
    return _Numeric(name)


def states(n: int, count: int, seed: int = 20261213):
    """Seeded random states: q in [-pi, pi], qd in [-2, 2], qdd in [-5, 5]."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-2, 2, (count, n)),
            rng.uniform(-5, 5, (count, n)))


def assert_rel(got, ref, rel=1e-9, what="", floor=1e-300):
    """max |got - ref| <= rel * max(max |ref|, floor): relative to the reference's size.

    ``floor`` gives the scale where the reference can be identically zero (the
    gravity torques of a balanced chain): the size of the torques at that state.
    """
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    scale = max(np.max(np.abs(ref)), floor)
    err = np.max(np.abs(got - ref))
    assert err <= rel * scale, f"{what}: max error {err:.3e} > {rel:g} * {scale:.3e}"


#: The batch functions' contract (``<name>_dynamics.h``): a batch result lies within
#: ``BATCH_REL`` times the largest magnitude of that output over the batch of the one-sample
#: call's (the lane kernels' sin and cos are within an ulp of libm's, not libm's).
BATCH_REL = 1e-15


#: An x86 fused multiply-add (-subtract, negated, alternating) instruction in assembly, scalar or packed.
FMA = re.compile(r"\bv?f(n?m(add|sub)|maddsub|msubadd)\d{3}[sp]d\b")


def assert_batch_close(single, batch_row, batch, what=""):
    """``single`` (the one-sample call) against ``batch_row`` (its row of the batch
    result ``batch``) to :data:`BATCH_REL` of the largest magnitude in ``batch``."""
    scale = float(np.max(np.abs(np.asarray(batch, dtype=float))))
    err = float(np.max(np.abs(np.asarray(single, dtype=float) - np.asarray(batch_row, dtype=float)), initial=0.0))
    assert err <= BATCH_REL * scale, f"{what}: batch differs from one sample by {err:.3e} > {BATCH_REL:g} * {scale:.3e}"


def sdt_gen(*args, cwd, **env):
    """`python -m sdt_sym ARGS` in ``cwd``, the session's environment plus ``env``."""
    return subprocess.run([sys.executable, "-m", "sdt_sym", *args], capture_output=True, text=True, cwd=cwd,
                          env=dict(os.environ, PYTHONWARNINGS="ignore", **env))


def gone(pid: int, seconds: float = 10.0) -> bool:
    """Whether process ``pid`` ends (or is a zombie left to its reaper) within ``seconds``."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.05)
    return False


def run_cli(args, tmp_path):
    """`python -m sdt_sym ARGS` in ``tmp_path`` with a build cache of its own (the
    rest of the environment is the session's: HOME is a temporary folder)."""
    env = dict(os.environ, SDT_SYM_CACHE=str(tmp_path / "cache"), PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "sdt_sym", *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path)


# ----------------------------------------------------------------------------- generic chains
def chain_dict(n: int, seed: int, convention: str, prismatic=(), quarter: bool = False) -> dict:
    """A random valid chain as the parsed TOML document of a model file.

    Fixed angles are generic (or multiples of pi/2 with ``quarter``); inertia tensors
    are full, rotated, with principal moments in [0.1, 0.19] so the triangle
    inequality holds; every joint has an actuator.
    """
    rng = np.random.default_rng(seed)

    def angle():
        return f"{int(rng.integers(-2, 3))}*pi/2" if quarter else float(rng.uniform(-3.1, 3.1))

    joints = []
    for i in range(n):
        A = rng.normal(size=(3, 3))
        R, _ = np.linalg.qr(A)
        I = R @ np.diag(rng.uniform(0.1, 0.19, 3)) @ R.T
        j = {"name": f"j{i + 1}", "a": float(rng.uniform(-0.6, 0.6)), "alpha": angle(),
             "d": float(rng.uniform(-0.4, 0.4)),
             "link": {"mass": float(rng.uniform(0.5, 5.0)), "com": [float(x) for x in rng.uniform(-0.2, 0.2, 3)],
                      "inertia": {"xx": I[0, 0], "yy": I[1, 1], "zz": I[2, 2], "xy": I[0, 1], "xz": I[0, 2],
                                  "yz": I[1, 2]}},
             "actuator": {"rotor_inertia": float(rng.uniform(1e-4, 1e-3)), "gear_ratio": float(rng.uniform(5, 100)),
                          "viscous_friction": float(rng.uniform(0, 0.01))}}
        if i in prismatic:
            j["type"] = "prismatic"
            j["theta"] = angle()
        else:
            j["offset"] = angle()
        joints.append(j)
    return {"name": f"chain{n}", "convention": convention, "gravity": [0.0, 0.0, -9.81], "joint": joints,
            "point": [{"name": "tool", "link": f"j{n}", "position": [float(x) for x in rng.uniform(-0.3, 0.3, 3)]}]}


def chain_model(*args, **kwargs):
    """The :class:`Robot` of ``chain_dict(*args, **kwargs)``."""
    return parse_model(chain_dict(*args, **kwargs), source="chain.toml", sha256=f"{args}{kwargs}")


def pin_with_point(model):
    """Pinocchio model of ``model`` plus a frame at each of its points."""
    import pinocchio as pin

    pm = pinocchio_model(model)
    posts = [post for _, post in link_transforms(model)]
    for pt in model.points:
        k = model.joint_index(pt.link)
        post = posts[k]
        where = post[:3, :3] @ np.array(pt.position) + post[:3, 3]
        pm.addFrame(pin.Frame(pt.name, k + 1, 0, pin.SE3(np.eye(3), where), pin.FrameType.OP_FRAME))
    return pm


def pin_point(pm, data, name, q, qd, qdd):
    """Position, velocity and classical acceleration (world axes) of Pinocchio's frame ``name``."""
    import pinocchio as pin

    fid = pm.getFrameId(name)
    pin.forwardKinematics(pm, data, q, qd, qdd)
    pin.updateFramePlacements(pm, data)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return (data.oMf[fid].translation.copy(), pin.getFrameVelocity(pm, data, fid, frame).linear.copy(),
            pin.getFrameClassicalAcceleration(pm, data, fid, frame).linear.copy())


def compare_with_pinocchio(model, call, count: int, seed: int, rel: float = 1e-9):
    """``call(key, *args)`` evaluates our function ``key``; every check against Pinocchio."""
    import pinocchio as pin

    n = model.n
    pm = pin_with_point(model)
    data = pm.createData()
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q, qd, qdd = rng.uniform(-math.pi, math.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        tau = pin.rnea(pm, data, q, qd, qdd)
        assert_rel(call("inverse_dynamics", q, qd, qdd), tau, rel, "tau")
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert_rel(np.ravel(call("mass_matrix", q)), np.ravel(M), rel, "D")
        g = pin.computeGeneralizedGravity(pm, data, q)
        assert_rel(call("gravity_torques", q), g, rel, "g", floor=np.max(np.abs(tau)))
        b = pin.rnea(pm, data, q, qd, np.zeros(n)) - g
        assert_rel(call("velocity_terms", q, qd), b, rel, "h qd qd", floor=np.max(np.abs(tau)))
        h = np.asarray(call("coriolis_coefficients", q)).reshape(n, n, n)
        assert_rel(np.einsum("ijk,i,j->k", h, qd, qd), b, rel, "h_ijk", floor=np.max(np.abs(tau)))
        # every h_ijk, i and j both ways, against the Christoffel symbols of Pinocchio's D
        assert_rel(h, christoffel_symbols(lambda x: pinocchio_mass_matrix(pm, data, x), q), 1e-7, "h_ijk",
                   floor=np.max(np.abs(M)))
        assert_rel(call("forward_dynamics", q, qd, tau), qdd, 1e-8, "qdd")
        aba = pin.aba(pm, data, q, qd, tau + rng.uniform(-1, 1, n))
        assert np.all(np.isfinite(aba))
        for ours, ref, what in zip(call("point_tool", q, qd, qdd), pin_point(pm, data, "tool", q, qd, qdd),
                                   ("pos", "vel", "acc")):
            assert_rel(ours, ref, rel, what, floor=1.0)


def casadi_call(model, closed=None):
    """``call(key, *args)`` evaluating the CasADi functions of ``model`` (flat numpy arrays), and the
    closed forms used."""
    from sdt_sym.codegen.casadi_export import build_functions

    specs, forms = build_functions(model, closed)
    fns = {s.key: s.function for s in specs}

    def call(key, *args):
        out = fns[key](*args)
        if isinstance(out, tuple):
            return tuple(np.asarray(o).ravel() for o in out)
        return np.asarray(out).ravel()
    return call, forms


# ----------------------------------------------------------------------------- timed motions
def ratios(traj, model=None, load_error: float = 0.0):
    """Per sample and joint, |value| / limit for joint speed and acceleration, motor speed and the eq. (2)
    motor torque J_m r qdd + tau / r, tau from Pinocchio's RNEA (the inverse dynamics of the same DH
    chain, independent of the generated code); (K, n, 4), nan where a limit is not given.  With
    ``load_error`` A the torque's is (|tau_m| + A |T^_L|) / rating, T^_L = (tau - D_kk qdd) / r of eq. (3)
    (D from Pinocchio's CRBA): the room the timing keeps for the plant's load error.  ``model``: the
    bundled SDT unless given."""
    pin = pytest.importorskip("pinocchio")
    from references import pinocchio_model

    model = load_model("sdt") if model is None else model
    pm = pinocchio_model(model)
    data = pm.createData()
    tau = np.array([pin.rnea(pm, data, q, qd, qdd) for q, qd, qdd in zip(traj.q, traj.qd, traj.qdd)])
    dkk = np.array([np.diag(pin.crba(pm, data, q)) for q in traj.q]) if load_error else 0.0
    r_all = np.array([j.actuator.gear_ratio for j in model.joints])
    tl = np.abs(tau - dkk * traj.qdd) / r_all * load_error
    out = np.full(traj.q.shape + (4,), np.nan)
    for k, j in enumerate(model.joints):
        act = j.actuator
        r = act.gear_ratio
        for c, (value, limit) in enumerate(((traj.qd[:, k], j.qd_max), (traj.qdd[:, k], j.qdd_max),
                                            (r * traj.qd[:, k], act.rated_speed),
                                            (act.rotor_inertia * r * traj.qdd[:, k] + tau[:, k] / r,
                                             act.rated_torque))):
            if limit is not None:
                out[:, k, c] = (np.abs(value) + (tl[:, k] if c == 3 else 0.0)) / limit
    return out


def closed_loop(traj, model=None):
    """The compiled closed loop (nonlinear plant, generated controller discrete at the period, inverse-
    dynamics feedforward, saturation at the ratings, the scenario's load error, gains of eqs. 7, 8) of
    ``model`` (the bundled SDT unless given) on ``traj``: the run and its :func:`check_run`."""
    from sdt_sym.control.closedloop import check_run
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.control.tuning import tune
    from sdt_sym.model.options import Feedforward, Plant
    from sdt_sym.runtime.engine import SimOptions, engine_for

    model = load_model("sdt") if model is None else model
    dyn = dynamics_for(model)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    sc = traj.scenario
    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, load=True, saturation=True, amplitude=sc.A,
                     omega_d=sc.omega_d)
    run = engine_for(dyn).run(traj, [r.kp for r in rows], [r.kd for r in rows], Feedforward.INVERSE_DYNAMICS, opt)
    check = check_run(run, None, model)
    print("torque margins:", dict(zip(model.joint_names, (f"{100 * m:.1f} %" for m in check.torque_margin))),
          "saturated:", dict(zip(model.joint_names, (f"{100 * m:.2f} %" for m in check.saturated_share))))
    return run, check
