"""The joint-lane kernel (``sdt_sym.codegen.joint_lanes``) of the forward dynamics' derivatives, compiled alone.

The SDT's functions stay straight-line code at the default threshold (``KERNEL_INSTRUCTIONS``).  For
a generic 5-DoF chain with two prismatic joints (and, slow, a 9-DoF one: two rows of eight lanes),
built with the kernel (``kernel_instructions=0``), the C that ``render`` puts into ``<name>_casadi.c``
(CasADi's function of the bodies and ``templates/joint_lanes.c.j2``, :func:`emit.joint_lanes_c`) is
compiled as a shared library three ways (as built, without the AVX-512F kernel, portable; and, slow,
in GNU C mode with ``-ffp-contract=fast -march=native``) and its two entry points are called through
ctypes:

* against Pinocchio's ``computeABADerivatives`` and fourth-order differences of the generated forward
  dynamics, joint and motor side (``check_derivatives``, 1e-9), and against the serialized straight-line
  CasADi function it replaces in C (1e-12 of the largest entry);
* the pivots it returns are the L D L^T pivots of D (joint side) and D + diag(J_m r^2) (motor side),
  from numpy;
* the portable kernel (two lanes an instruction), the VEX one (four) and the AVX-512F one (eight, on
  this processor if it has AVX-512F) give the same bits, and so does the batch's lane kernel (eight
  samples at once, made from the kernel's operations traced in CasADi) sample by sample; with contraction allowed and FMA in every
  target none of the three holds a fused multiply-add (the pattern finds those of a clone that allows
  FMA: tests/runtime/test_vex_clones.py).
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
from sdt_sym.codegen.lanes import LANES, lane_kernels
from sdt_sym.runtime.build import C_FLAGS
from derivative_checks import check_derivatives
from helpers import FMA, casadi_call, chain_model, needs_cc

pytestmark = [needs_cc, pytest.mark.cc]

KEYS = ("forward_dynamics_derivatives", "motor_forward_dynamics_derivatives")


@pytest.fixture(scope="module", params=[
    pytest.param((5, 305, (1, 3)), id="5 joints"),
    pytest.param((9, 309, (2, 6)), id="9 joints, two rows of lanes", marks=pytest.mark.slow)])
def chain(request):
    n, seed, prismatic = request.param
    model = chain_model(n, seed, "standard", prismatic)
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


def _library(src, tag: str, flags: list[str], batch: bool = False):
    """The shared library of ``src`` built with the binding's flags and ``flags`` (without the batch's
    entry points unless ``batch``: their lane kernels are not in ``src``); its assembly is kept beside
    it (``kernel_<tag>.so-<src>.s``)."""
    lib = src.parent / f"kernel_{tag}.so"
    subprocess.run(["cc", *C_FLAGS, "-fPIC", "-shared", "-save-temps=obj", *([] if batch else ["-DSDT_SYM_SCALAR_BATCH"]),
                    *flags, str(src), "-o", str(lib), "-lm"], check=True)
    return ctypes.CDLL(str(lib))


def _cpu(flag: str) -> bool:
    try:
        return any(line.startswith("flags") and f" {flag} " in f"{line} " for line in open("/proc/cpuinfo"))
    except OSError:
        return False


@pytest.fixture(scope="module")
def libraries(source):
    """As built (the AVX-512F kernel on a processor with it, else the VEX one); without the AVX-512F
    kernel (the VEX one on a processor with AVX); portable (SSE2: two lanes)."""
    return {"dispatched": _library(source, "dispatched", []),
            "vex": _library(source, "vex", ["-DSDT_SYM_NO_AVX512"]),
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
    if not _cpu("avx"):
        pytest.skip("the processor has no AVX: every build would run the portable kernel")
    model, _, _ = chain
    n = model.n
    rng = np.random.default_rng(8)
    # on this processor: AVX-512F code in "dispatched" if it has AVX-512F, VEX code in "vex"
    calls = {tag: {key: _caller(lib, model, key) for key in KEYS} for tag, lib in libraries.items()}
    for _ in range(50):
        q, qd, u = rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        for key in KEYS:
            ref = calls["portable"][key](q, qd, u)
            for tag in ("dispatched", "vex"):
                assert all(np.array_equal(x, y) for x, y in zip(calls[tag][key](q, qd, u), ref)), (key, tag)


@pytest.mark.slow
def test_the_batch_lane_kernel_is_the_scalar_kernel_to_the_bit(chain, source, libraries):
    """The batch's lane kernel (the bodies by CasADi's scalar code, then the lane kernel of CasADi's
    instruction list of joint_lanes.kernel_trace), compiled beside the kernel, against the scalar C kernel, at full and short blocks: a sample
    with an input not finite is flagged for the scalar function (which the batch then calls), every
    other sample is the scalar kernel's to the bit."""
    if not _cpu("avx512f"):
        pytest.skip("the processor has no AVX-512F: the batch runs the scalar function")
    model, specs, _ = chain
    n = model.n
    src = source.parent / "kernel_lanes.c"
    src.write_text(source.read_text() + lane_kernels([(specs[k].kernel.traced, True) for k in KEYS]) + "\n")
    lib = _library(src, "lanes", [], batch=True)
    P = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(12)
    for key in KEYS:
        one = _caller(lib, model, key)
        fn = getattr(lib, f"{model.name}_cs_{key}_lanes")
        fn.restype = ctypes.c_int
        for m in (LANES, 3):
            ins = [np.ascontiguousarray(rng.uniform(-3, 3, (m, n))) for _ in range(3)]
            ins[0][1, 2] = np.nan
            outs = [np.full((m, n * n), -7.0) for _ in range(3)]
            far = fn(m, (P * 3)(*[x.ctypes.data_as(P) for x in ins]), (P * 3)(*[x.ctypes.data_as(P) for x in outs]))
            assert far == 0b10, (key, m, bin(far))
            for s in (0, *range(2, m)):
                ref = one(ins[0][s], ins[1][s], ins[2][s])[:3]
                assert all(np.array_equal(o[s], r) for o, r in zip(outs, ref)), (key, m, s)


@pytest.mark.slow
def test_the_vector_kernels_have_no_fused_multiply_add(source, libraries):
    """Built in GNU C mode with contraction allowed and every instruction set of this processor
    (-march=native: FMA; for its assembly only, as CasADi's code of the bodies then has fused
    multiply-adds of its own)."""
    _library(source, "native", ["-std=gnu99", "-ffp-contract=fast", "-march=native"])

    def kernel_asm(name, tag):
        text = (source.parent / f"kernel_{tag}.so-kernel.s").read_text()
        body = re.search(rf"^({name}(?:\.[.\w]*)?):\n(.*?)^\t\.size\t\1,", text, re.M | re.S)
        assert body is not None, name
        return body.group(2)

    # contraction allowed and FMA in every target (GNU C, -ffp-contract=fast, -march=native): none of the
    # three kernels has a fused multiply-add
    for name in ("Joint_lanes", "Joint_lanes_vex", "Joint_lanes_wide"):
        text = kernel_asm(name, "native")
        assert re.search(r"\bv?mulpd\b", text) and re.search(r"\bv?addpd\b", text), name
        assert FMA.search(text) is None, (name, FMA.search(text).group(0))
    assert re.search(r"\bvmulpd\b[^\n]*ymm", kernel_asm("Joint_lanes_vex", "dispatched"))      # four lanes
    assert re.search(r"\bvmulpd\b[^\n]*zmm", kernel_asm("Joint_lanes_wide", "dispatched"))     # eight
    assert "Joint_lanes_wide" not in (source.parent / "kernel_vex.so-kernel.s").read_text()
