"""The joint-lane kernel (``sdt_sym.codegen.joint_lanes``) of the forward dynamics' derivatives, compiled alone.

The SDT's functions stay straight-line code at the default threshold (``KERNEL_INSTRUCTIONS``).  For a generic 6-DoF chain with two prismatic joints, built with the kernel
(``kernel_instructions=0``), the C that ``render`` puts into ``<name>_casadi.c`` for it
(CasADi's function of the bodies and ``templates/joint_lanes.c.j2``, :func:`emit.joint_lanes_c`) is
compiled as a shared library twice, as built and with ``SDT_SYM_PORTABLE_SCALAR``, and its two entry
points are called through ctypes:

* against Pinocchio's ``computeABADerivatives`` and fourth-order differences of the generated forward
  dynamics, joint and motor side (``check_derivatives``, 1e-9), and against the serialized straight-line
  CasADi function it replaces in C (1e-12 of the largest entry);
* the pivots it returns are the L D L^T pivots of D (joint side) and D + diag(J_m r^2) (motor side),
  from numpy;
* the portable build (two lanes an instruction), the VEX kernel (four; a build in GNU C mode) and the
  AVX-512F kernel (eight; the build as it is, on a processor with AVX-512F) give the same bits; the VEX
  code, compiled in GNU C mode with contraction allowed, and the AVX-512F code in ISO C mode hold no
  fused multiply-add (the same pattern finds the ones of a clone that allows FMA:
  tests/runtime/test_vex_clones.py).
"""
from __future__ import annotations

import ctypes
import re
import subprocess

import numpy as np
import pytest

from sdt_sym.codegen.casadi_export import build_functions
from sdt_sym.codegen.emit import VEX_PRELUDE, _env, casadi_c_body, joint_lanes_c
from sdt_sym.codegen.joint_lanes import KERNEL_INSTRUCTIONS
from sdt_sym.runtime.build import C_FLAGS
from helpers import FMA, casadi_call, chain_model, needs_cc

pytestmark = [needs_cc, pytest.mark.cc]

KEYS = ("forward_dynamics_derivatives", "motor_forward_dynamics_derivatives")


@pytest.fixture(scope="module")
def chain():
    model = chain_model(6, 306, "standard", (1, 4))
    specs, forms = build_functions(model, kernel_instructions=0)
    return model, {s.key: s for s in specs}, forms


@pytest.fixture(scope="module")
def source(chain, tmp_path_factory):
    model, specs, _ = chain
    kernels = [specs[k] for k in KEYS]
    text = VEX_PRELUDE + "\n" + casadi_c_body(model, kernels, "kernel.c") + joint_lanes_c(_env(), model, kernels) + "\n"
    path = tmp_path_factory.mktemp("joint_lanes") / "kernel.c"
    path.write_text(text)
    return path


def _library(src, tag: str, flags: list[str]):
    """The shared library of ``src`` built with the binding's flags and ``flags``; its assembly is kept
    beside it (``kernel_<tag>.so-kernel.s``)."""
    lib = src.parent / f"kernel_{tag}.so"
    subprocess.run(["cc", *C_FLAGS, "-fPIC", "-shared", "-save-temps=obj", *flags, str(src), "-o", str(lib), "-lm"],
                   check=True)
    return ctypes.CDLL(str(lib))


@pytest.fixture(scope="module")
def libraries(source):
    """As built (ISO C: the AVX-512F kernel on a processor with it, else the VEX one), in GNU C mode
    (the VEX kernel: GCC would contract the AVX-512F one there, so it is left out) and portable."""
    return {"dispatched": _library(source, "dispatched", []),
            "gnu": _library(source, "gnu", ["-std=gnu99"]),
            "portable": _library(source, "portable", ["-DSDT_SYM_PORTABLE_SCALAR"])}


def _caller(lib, model, key):
    """``f(q, qd, u) -> (three n x n blocks, pivots)`` of the entry point ``<name>_cs_<key>``."""
    n = model.n
    fn = getattr(lib, f"{model.name}_cs_{key}")
    fn.restype = ctypes.c_int
    P = ctypes.POINTER(ctypes.c_double)

    def call(q, qd, u):
        ins = [np.ascontiguousarray(x, dtype=float) for x in (q, qd, u)]
        outs = [np.full(n * n, np.nan) for _ in range(3)] + [np.full(n, np.nan)]
        arg = (P * 3)(*[x.ctypes.data_as(P) for x in ins])
        res = (P * 4)(*[x.ctypes.data_as(P) for x in outs])
        iw, w = (ctypes.c_int * 1)(), (ctypes.c_double * 1)()
        assert fn(arg, res, iw, w, 0) == 0
        return outs
    return call


def test_which_functions_take_the_kernel(chain):
    from sdt_sym import load_model

    model, specs, forms = chain
    assert {k for k, s in specs.items() if s.kernel is not None} == set(KEYS)
    assert all(forms[key].startswith("joint lanes in C") for key in KEYS)
    # at the default threshold the SDT's are CasADi's straight-line code (a generic 7-DoF chain's are
    # kernels: tests/runtime/test_vex_clones.py, slow)
    specs, forms = build_functions(load_model("sdt"))
    assert all(s.kernel is None for s in specs) and not any(f.startswith("joint lanes") for f in forms.values())
    assert all(s.function.n_instructions() < KERNEL_INSTRUCTIONS for s in specs if s.key in KEYS)


def test_kernel_against_pinocchio_differences_and_the_straight_line_form_ref(chain, libraries):
    from test_derivatives import check_derivatives

    model, specs, _ = chain
    n = model.n
    base, _ = casadi_call(model)
    kernel = {key: _caller(libraries["dispatched"], model, key) for key in KEYS}

    def call(key, *args):
        if key in kernel:
            return tuple(kernel[key](*args)[:3])
        return base(key, *args)

    check_derivatives(model, call, count=3, seed=17)
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, n), rng.uniform(-2, 2, n)
        for key, u in (("forward_dynamics_derivatives", rng.uniform(-20, 20, n)),
                       ("motor_forward_dynamics_derivatives", rng.uniform(-0.5, 0.5, n))):
            *got, piv = kernel[key](q, qd, u)
            ref = [np.asarray(x).ravel() for x in specs[key].function(q, qd, u)]
            for g, e in zip(got, ref):
                assert np.max(np.abs(g - e)) <= 1e-12 * np.max(np.abs(e)), key
            # the pivots of L D L^T: d_k = det(M[:k+1, :k+1]) / det(M[:k, :k])
            M = np.asarray(base("mass_matrix", q)).reshape(n, n)
            if key.startswith("motor"):
                M = M + np.diag(jm * r ** 2)
            dets = [1.0] + [np.linalg.det(M[:k + 1, :k + 1]) for k in range(n)]
            np.testing.assert_allclose(piv, [dets[k + 1] / dets[k] for k in range(n)], rtol=1e-10)


def test_portable_vex_and_avx512_kernels_give_the_same_bits(chain, libraries):
    model, _, _ = chain
    n = model.n
    rng = np.random.default_rng(8)
    calls = {tag: {key: _caller(lib, model, key) for key in KEYS} for tag, lib in libraries.items()}
    for _ in range(50):
        q, qd, u = rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        for key in KEYS:
            ref = calls["portable"][key](q, qd, u)
            for tag in ("dispatched", "gnu"):
                assert all(np.array_equal(x, y) for x, y in zip(calls[tag][key](q, qd, u), ref)), (key, tag)


def test_the_vector_kernels_have_no_fused_multiply_add(source, libraries):
    def kernel_asm(name, tag):
        text = (source.parent / f"kernel_{tag}.so-kernel.s").read_text()
        body = re.search(rf"^({name}[.\w]*):\n(.*?)^\t\.size\t\1,", text, re.M | re.S)
        assert body is not None, name
        return body.group(2)

    # GNU C mode (-std=gnu99 contracts, -ffp-contract=fast): the VEX kernel's target has no FMA
    text = kernel_asm("Joint_lanes_vex", "gnu")
    assert re.search(r"\bvmulpd\b", text) and re.search(r"\bvaddpd\b", text)      # four lanes an instruction
    assert FMA.search(text) is None, FMA.search(text).group(0)
    assert "Joint_lanes_wide" not in (source.parent / "kernel_gnu.so-kernel.s").read_text()
    # the binding's ISO C mode: the AVX-512F kernel, eight lanes, no contraction
    text = kernel_asm("Joint_lanes_wide", "dispatched")
    assert re.search(r"\bvmulpd\b[^\n]*zmm", text) and FMA.search(text) is None
