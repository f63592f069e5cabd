"""The generated C API keeps the contract of its headers, called from C.

* every entry point of ``<name>_dynamics.h`` (and its ``_batch`` twin) with a NULL
  input or output, a NaN, +Inf or -Inf in each input: the documented code, and
  every output NaN; valid calls against CasADi's own evaluation of the serialized
  functions, and ``_unchecked`` giving the same numbers to the bit; on the SDT and
  on a generic 6-DoF chain generated into a temporary folder; the same harness
  again under AddressSanitizer and UBSan;
* forward dynamics on a model whose mass matrix is singular (a last link without
  mass or inertia): the not-positive-definite code in C, LinAlgError in Python;
  with a rotor on that joint the drive train's matrix is definite again and the
  motor-side forward dynamics succeeds;
* the controller step on chains of 33 and 40 joints (past an int's bits):
  the count of clipped joints, the byte per joint, zero torques on bad input,
  under the sanitizers.
"""
from __future__ import annotations

import ctypes
import dataclasses
import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime.build import C_FLAGS, COLD_FLAGS, compile_c
from sdt_sym.codegen.emit import render, write_output
from helpers import assert_batch_close, chain_model, needs_cc

pytestmark = needs_cc
REPO = Path(__file__).resolve().parents[2]
SANITIZE = ["-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
CODES = ("OK", "ERR_NULL", "ERR_NOT_FINITE", "ERR_NOT_POSITIVE_DEFINITE", "ERR_COUNT", "ERR_INTERNAL")


def header_codes(gen: Path, name: str) -> dict[str, int]:
    """The return codes as ``<name>_dynamics.h`` defines them."""
    text = (gen / f"{name}_dynamics.h").read_text()
    codes = {c: int(v) for c, v in re.findall(rf"#define {name.upper()}_({'|'.join(CODES)}) (\d+)", text)}
    assert set(codes) == set(CODES), codes
    return codes


def prototypes(gen: Path, name: str) -> dict[str, tuple[list[str], list[str]]]:
    """Single-sample entry points of the header: key -> (input names, output names)."""
    text = (gen / f"{name}_dynamics.h").read_text()
    out = {}
    for key, params in re.findall(rf"^int {name}_(\w+)\(([^)]*)\);", text, re.M):
        if key.endswith(("_batch", "_unchecked")):
            continue
        ps = [p.strip() for p in params.split(",")]
        out[key] = ([p.split("*")[1] for p in ps if p.startswith("const double")],
                    [p.split("*")[1] for p in ps if p.startswith("double")])
    return out


def sources(gen: Path, name: str, fast: bool = False) -> list:
    """The model's dynamics C files; with ``fast`` CasADi's files compile at -O0 and
    without instrumentation (large chains; the wrappers keep the harness's flags)."""
    plain = ["-O0", "-fno-sanitize=all"] if fast else []
    return [gen / f"{name}_dynamics.c", (gen / f"{name}_casadi.c", plain),
            (gen / f"{name}_casadi_cold.c", plain or COLD_FLAGS)]


def harness_source(gen: Path, name: str) -> str:
    """A C program that calls every entry point with good and bad arguments and
    prints one line per call: ``key case rc state...``, where a state is per output
    (and per sample for a batch): fin (every element finite), nan (every element
    NaN), keep (untouched), null, or mix."""
    manifest = json.loads((gen / "manifest.json").read_text())
    L = [f'#include <math.h>\n#include <stdio.h>\n#include <string.h>\n#include "{name}_dynamics.h"',
         "#define KEEP 12345.0",
         "static void reset(double *x, long m, double v) { long k; for (k = 0; k < m; ++k) x[k] = v; }",
         "static const char *state(const double *x, long m) {",
         "  long k, f = 0, n = 0, s = 0;",
         '  if (!x) return "null";',
         "  for (k = 0; k < m; ++k) f += isfinite(x[k]) && x[k] != KEEP, n += isnan(x[k]) != 0, s += x[k] == KEEP;",
         '  return f == m ? "fin" : n == m ? "nan" : s == m ? "keep" : "mix";',
         "}",
         "static void good(double *x, long m, int i) { long k; for (k = 0; k < m; ++k) x[k] = 0.1 * (k + 1) - 0.3 * i; }",
         "int main(void) {", "  int rc;"]
    for key, (ins, outs) in prototypes(gen, name).items():
        spec = manifest["functions"][key]
        isz = [int(np.prod(spec["inputs"][a])) for a in ins]
        osz = [int(np.prod(spec["outputs"][r])) for r in outs]
        fn = f"{name}_{key}"
        L.append("  {")
        for a, m in zip(ins, isz):
            L.append(f"    double {a}[{m}], b_{a}[{3 * m}];")
        for r, m in zip(outs, osz):
            L.append(f"    double {r}[{m}], b_{r}[{3 * m}];")

        def setup(batch=False):
            s = []
            for i, (a, m) in enumerate(zip(ins, isz)):
                s.append(f"good({'b_' if batch else ''}{a}, {3 * m if batch else m}, {i});")
            for r, m in zip(outs, osz):
                s.append(f"reset({'b_' if batch else ''}{r}, {3 * m if batch else m}, KEEP);")
            return " ".join(s)

        def call(args, case, batch=False, count="3"):
            lead = f"{count}, " if batch else ""
            line = f'    {setup(batch)} rc = {fn}{"_batch" if batch else ""}({lead}{", ".join(args)}); printf("{key} {case} %d'
            fmt, vals = "", []
            for r, m in zip(outs, osz):
                arr = args[len(ins) + outs.index(r)]
                if batch:
                    for s in range(3):
                        fmt += " %s"
                        vals.append(f"state({arr} + {s * m}, {m})" if arr != "0" else f"state(0, {m})")
                else:
                    fmt += " %s"
                    vals.append(f"state({arr}, {m})")
            return line + fmt + '\\n", rc, ' + ", ".join(vals) + ");"

        names = list(ins) + list(outs)
        bnames = [f"b_{x}" for x in names]
        # a valid call, printing its outputs too
        L.append(call(names, "ok"))
        L.append(f'    printf("{key} values");')
        for r, m in zip(outs, osz):
            L.append(f'    {{ int k; for (k = 0; k < {m}; ++k) printf(" %.17g", {r}[k]); }}')
        L.append('    printf("\\n");')
        # the unchecked twin: the same numbers to the bit on valid input
        for r, m in zip(outs, osz):
            L.append(f"    reset(b_{r}, {m}, KEEP);")
        L.append(f"    rc = {fn}_unchecked({', '.join(list(ins) + [f'b_{r}' for r in outs])});")
        same = " && ".join(f"memcmp({r}, b_{r}, sizeof {r}) == 0" for r in outs)
        L.append(f'    printf("{key} unchecked %d %s\\n", rc, {same} ? "same" : "differs");')
        for i, p in enumerate(names):
            args = [("0" if j == i else x) for j, x in enumerate(names)]
            L.append(call(args, f"null:{p}"))
            bargs = [("0" if j == i else x) for j, x in enumerate(bnames)]
            L.append(call(bargs, f"batch_null:{p}", batch=True))
        for i, (a, m) in enumerate(zip(ins, isz)):
            for k in sorted({0, m - 1}):
                for tag, v in (("nan", "NAN"), ("inf", "INFINITY"), ("-inf", "-INFINITY")):
                    L.append(call(names, f"{tag}:{a}[{k}]").replace(f" rc = {fn}(", f" {a}[{k}] = {v}; rc = {fn}("))
            # the middle sample of a batch of 3 is bad: sample 0 computed, 1 and 2 NaN
            L.append(call(bnames, f"batch_nan:{a}", batch=True)
                     .replace(f" rc = {fn}_batch(", f" b_{a}[{m + m // 2}] = NAN; rc = {fn}_batch("))
        L.append(call(bnames, "batch_ok", batch=True))
        L.append(call(bnames, "batch_count:-1", batch=True, count="-1"))
        L.append(call(bnames, "batch_count:0", batch=True, count="0"))
        L.append("  }")
    L += ["  return 0;", "}", ""]
    return "\n".join(L)


def expected(key: str, case: str, outs: list[str], codes: dict[str, int]) -> tuple[int, list[str]]:
    """What the header promises for one line of the harness."""
    kind, _, what = case.partition(":")
    if kind == "ok":
        return codes["OK"], ["fin"] * len(outs)
    if kind == "null":
        return codes["ERR_NULL"], ["null" if r == what else "nan" for r in outs]
    if kind in ("nan", "inf", "-inf"):
        return codes["ERR_NOT_FINITE"], ["nan"] * len(outs)
    if kind == "batch_null":
        return codes["ERR_NULL"], [s for r in outs for s in (["null"] * 3 if r == what else ["nan"] * 3)]
    if kind == "batch_nan":
        return codes["ERR_NOT_FINITE"], ["fin", "nan", "nan"] * len(outs)
    if kind == "batch_ok":
        return codes["OK"], ["fin"] * 3 * len(outs)
    if case == "batch_count:-1":
        return codes["ERR_COUNT"], ["keep"] * 3 * len(outs)
    if case == "batch_count:0":
        return codes["OK"], ["keep"] * 3 * len(outs)
    raise AssertionError(f"unknown case {case}")


def run_harness(gen: Path, name: str, tmp: Path, flags: list[str], fast: bool = False) -> list[str]:
    (tmp / "harness.c").write_text(harness_source(gen, name))
    exe = compile_c([tmp / "harness.c", *sources(gen, name, fast)], tmp / "harness", flags=C_FLAGS + flags + [f"-I{gen}"])
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr[-2000:]
    return proc.stdout.splitlines()


def check_harness(lines: list[str], gen: Path, name: str) -> None:
    codes = header_codes(gen, name)
    protos = prototypes(gen, name)
    ref = load_dynamics(gen, backend="casadi")          # CasADi's VM on the serialized functions
    seen = set()
    for line in lines:
        key, case, *rest = line.split()
        ins, outs = protos[key]
        if case == "values":
            n = ref.n
            args = [np.array([0.1 * (k + 1) - 0.3 * i for k in range(n)]) for i in range(len(ins))]
            want = getattr(ref, key)(*args)
            want = np.concatenate([np.ravel(w) for w in (want if isinstance(want, tuple) else (want,))])
            np.testing.assert_allclose(np.array(rest, dtype=float), want, rtol=1e-12, atol=1e-12, err_msg=key)
            continue
        if case == "unchecked":
            assert rest == ["0", "same"], f"{name}_{key}_unchecked: {rest}"
            seen.add((key, case))
            continue
        rc, states = int(rest[0]), rest[1:]
        assert (rc, states) == expected(key, case, outs, codes), f"{name}_{key} {case}: {rc} {states}"
        seen.add((key, case.partition(":")[0]))
    # every entry point went through every kind of case
    kinds = {"ok", "unchecked", "null", "nan", "inf", "-inf", "batch_null", "batch_nan", "batch_ok", "batch_count"}
    assert seen == {(k, c) for k in protos for c in kinds}


def test_return_codes_are_distinct_and_documented():
    codes = header_codes(REPO / "generated" / "sdt", "sdt")
    assert codes["OK"] == 0 and len(set(codes.values())) == len(codes)
    readme = (REPO / "README.md").read_text()
    for c in CODES:
        assert f"SDT_{c}" in readme, f"README's C API section does not name SDT_{c}"


@pytest.fixture(scope="module")
def chain6(tmp_path_factory):
    gen = tmp_path_factory.mktemp("chain6") / "chain6"
    m = dataclasses.replace(chain_model(6, 11, "modified"), name="chain6")
    write_output(render(m), gen)
    return gen


@pytest.mark.slow
@pytest.mark.parametrize("which", ["sdt", "chain6"])
@pytest.mark.parametrize("sanitized", [False, True], ids=["O2", "asan-ubsan"])
def test_every_entry_point_keeps_the_header(which, sanitized, chain6, tmp_path):
    gen = REPO / "generated" / "sdt" if which == "sdt" else chain6
    lines = run_harness(gen, which, tmp_path, SANITIZE if sanitized else [])
    check_harness(lines, gen, which)


# ----------------------------------------------------------------------------- singular mass matrix
@pytest.fixture(scope="module")
def singular(tmp_path_factory):
    """A 6-joint chain whose last link has no mass and no inertia: d_66 = 0 at every q.

    Built as a RobotModel copy, so it does not depend on what the model reader accepts."""
    base = chain_model(6, 12, "standard")
    last = base.joints[-1]
    link = dataclasses.replace(last.link, mass=0.0, com=(0.0, 0.0, 0.0), inertia=((0.0,) * 3,) * 3)
    joints = base.joints[:-1] + (dataclasses.replace(last, link=link),)
    m = dataclasses.replace(base, name="singular", joints=joints, points=(), sha256="singular-last-link")
    gen = tmp_path_factory.mktemp("singular") / "singular"
    write_output(render(m), gen)
    rotor = dataclasses.replace(last.actuator, rotor_inertia=0.0)
    m0 = dataclasses.replace(m, name="singular0", sha256="singular-no-rotor",
                             joints=joints[:-1] + (dataclasses.replace(joints[-1], actuator=rotor),))
    gen0 = tmp_path_factory.mktemp("singular0") / "singular0"
    write_output(render(m0), gen0)
    return m, gen, gen0


def shared_lib(gen: Path, name: str, out: Path):
    so = compile_c([*sources(gen, name)], out, flags=C_FLAGS + [f"-I{gen}"], shared=True)
    return ctypes.CDLL(str(so))


@pytest.mark.slow
def test_forward_dynamics_reports_a_mass_matrix_that_is_not_positive_definite(singular, tmp_path):
    m, gen, gen0 = singular
    n = m.n
    codes = header_codes(gen, "singular")
    lib = shared_lib(gen, "singular", tmp_path / "libsingular.so")
    lib0 = shared_lib(gen0, "singular0", tmp_path / "libsingular0.so")
    dp = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd, tau = (rng.uniform(-1, 1, n) for _ in range(3))
        M = np.full(n * n, 7.0)
        assert lib.singular_mass_matrix(q.ctypes.data_as(dp), M.ctypes.data_as(dp)) == 0
        assert np.all(M.reshape(n, n)[-1] == 0.0)        # the premise: the last row of D is zero
        for lb, fn in ((lib, "singular_forward_dynamics"), (lib0, "singular0_forward_dynamics"),
                       (lib0, "singular0_motor_forward_dynamics")):
            out = np.zeros(n)
            rc = getattr(lb, fn)(q.ctypes.data_as(dp), qd.ctypes.data_as(dp), tau.ctypes.data_as(dp),
                                 out.ctypes.data_as(dp))
            assert rc == codes["ERR_NOT_POSITIVE_DEFINITE"], fn
            assert np.all(np.isnan(out)), fn
        # a rotor on the massless joint makes D + diag(J_m r^2) definite: no error, finite qdd
        out = np.zeros(n)
        rc = lib.singular_motor_forward_dynamics(q.ctypes.data_as(dp), qd.ctypes.data_as(dp),
                                                 tau.ctypes.data_as(dp), out.ctypes.data_as(dp))
        assert rc == 0 and np.all(np.isfinite(out))
    # and in Python: LinAlgError (a ValueError) naming the function and, in a batch, the sample
    dyn = load_dynamics(gen)
    assert dyn.backend == "c"
    q = np.zeros(n)
    with pytest.raises(np.linalg.LinAlgError, match=r"^singular.forward_dynamics: the mass matrix is not positive "
                                                    r"definite at this q \(an L D L\^T pivot is not > 0\)$"):
        dyn.forward_dynamics(q, q, q)
    with pytest.raises(np.linalg.LinAlgError, match="at sample 0 "):
        dyn.forward_dynamics(np.zeros((4, n)), np.zeros((4, n)), np.zeros((4, n)))
    assert np.all(np.isfinite(dyn.motor_forward_dynamics(q, q, q)))


def test_binding_names_the_bad_element_from_the_c_code():
    dyn = load_dynamics("sdt")
    Q = np.zeros((5, 4))
    Q[3, 2] = -np.inf
    with pytest.raises(ValueError, match=r"^sdt.velocity_terms: qd\[3, 2\] is not finite \(-inf\)$"):
        dyn.velocity_terms(np.zeros((5, 4)), Q)
    with pytest.raises(ValueError, match=r"^sdt.forward_dynamics: tau\[0\] is not finite \(nan\)$"):
        dyn.forward_dynamics(np.zeros(4), np.zeros(4), np.array([np.nan, 0, 0, 0]))


# ----------------------------------------------------------------------------- controller, many joints
CONTROLLER_HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "{name}_controller.h"
#define N {NAME}_DOF
/* stdin: feedforward, then per joint: error (q_ref - q) and rated torque.
   stdout: rc, clipped[0..N-1], tau[0..N-1]; then the same call with a NaN in qd,
   with a NULL output and with clipped = NULL, and with a NaN gain. */
int main(void) {
  {name}_config cfg = {name}_default_config;
  double qr[N], qdr[N], qddr[N], q[N], qd[N], tau[N];
  unsigned char clipped[N];
  int k, rc;
  if (scanf("%d", &cfg.feedforward) != 1) return 2;
  for (k = 0; k < N; ++k) {
    double e;
    if (scanf("%lf %lf", &e, &cfg.rated_torque[k]) != 2) return 2;
    cfg.kp[k] = 10.0, cfg.kd[k] = 1.0, cfg.gear_ratio[k] = 2.0;
    qr[k] = 0.01 * k, qdr[k] = 0.0, qddr[k] = 0.0, q[k] = qr[k] - e, qd[k] = 0.0;
  }
  rc = {name}_controller_step(&cfg, qr, qdr, qddr, q, qd, tau, clipped);
  printf("%d", rc);
  for (k = 0; k < N; ++k) printf(" %d", clipped[k]);
  for (k = 0; k < N; ++k) printf(" %.17g", tau[k]);
  printf("\n");
  qd[N - 1] = NAN;
  for (k = 0; k < N; ++k) clipped[k] = 7, tau[k] = 5.0;
  rc = {name}_controller_step(&cfg, qr, qdr, qddr, q, qd, tau, clipped);
  printf("%d", rc);
  for (k = 0; k < N; ++k) printf(" %d", clipped[k]);
  for (k = 0; k < N; ++k) printf(" %.17g", tau[k]);
  printf("\n");
  qd[N - 1] = 0.0;
  printf("%d %d\n", {name}_controller_step(&cfg, qr, qdr, qddr, q, qd, 0, clipped),
         {name}_controller_step(&cfg, qr, qdr, qddr, q, qd, tau, 0));
  cfg.kp[N - 1] = NAN;
  printf("%d\n", {name}_controller_step(&cfg, qr, qdr, qddr, q, qd, tau, clipped));
  return 0;
}
"""


@pytest.fixture(scope="module", params=[31, 32])   # 32: where a 32-bit mask overflowed
def big_chain(request, tmp_path_factory):
    n = request.param
    name = f"chain{n}"
    gen = tmp_path_factory.mktemp(name) / name
    # prismatic joints with quarter-turn twists and three revolute joints at the tip: the
    # dynamics stay small enough to generate and compile in a test at 32 joints, past the
    # reader's MAX_JOINTS (whose bound is the compile of generic chains), so that bound is
    # lifted here: the generated C must handle any joint count
    import sdt_sym.model.robot as robot

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(robot, "MAX_JOINTS", 32)
        chain = chain_model(n, 7, "standard", prismatic=tuple(range(n - 3)), quarter=True)
    write_output(render(dataclasses.replace(chain, name=name), closed_form="never"), gen)
    tmp = gen.parent
    (tmp / "ctl.c").write_text(CONTROLLER_HARNESS.replace("{name}", name).replace("{NAME}", name.upper()))
    # The step needs the load torque and the effective inertia, not the n^3 Coriolis
    # coefficients: each wrapper in its own section, the linker drops those never called
    # (and with them the only references to the Coriolis file, which is not compiled).
    exe = compile_c([tmp / "ctl.c", gen / f"{name}_controller.c", (gen / f"{name}_dynamics.c", ["-ffunction-sections"]),
                     (gen / f"{name}_casadi.c", ["-O0", "-fno-sanitize=all", "-ffunction-sections"])], tmp / "ctl",
                    flags=C_FLAGS + SANITIZE + [f"-I{gen}"], extra=["-Wl,--gc-sections"])
    return n, exe


@pytest.mark.slow
def test_controller_step_reports_saturation_at_any_joint_count(big_chain):
    n, exe = big_chain
    rng = np.random.default_rng(n)
    hit = sorted({0, 29, 30, n - 1} | set(rng.choice(n, 6).tolist()))   # up to the 32nd joint: bit 31 and past
    err = np.where(np.isin(np.arange(n), hit), rng.choice([-1.0, 1.0], n) * 10.0, 1e-3)
    rated = np.full(n, 5.0)
    rated[1] = 0.0                                     # <= 0: never clipped
    err[1] = 100.0
    text = "0\n" + "\n".join(f"{e:.17g} {r:.17g}" for e, r in zip(err, rated)) + "\n"
    proc = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1"))
    assert proc.returncode == 0 and "runtime error" not in proc.stderr, proc.stderr[-2000:]
    first, bad, nulls, bad_gain = proc.stdout.splitlines()
    v = first.split()
    rc, clipped, tau = int(v[0]), [int(x) for x in v[1:1 + n]], np.array(v[1 + n:], dtype=float)
    # the law by hand: kp r e (qd errors are zero), clipped to +-5 where rated > 0
    u = 10.0 * 2.0 * err
    want = np.where(rated > 0, np.clip(u, -rated, rated), u)
    np.testing.assert_allclose(tau, want, rtol=1e-12)
    assert clipped == [1 if k in hit and k != 1 else 0 for k in range(n)]
    assert rc == sum(clipped) == len([k for k in hit if k != 1])
    v = bad.split()
    assert int(v[0]) == -1 and all(x == "0" for x in v[1:1 + n]) and all(float(x) == 0.0 for x in v[1 + n:])
    assert nulls.split() == ["-1", str(rc)]             # NULL tau: bad input; NULL clipped: allowed
    assert bad_gain == "-1"                              # a NaN gain is bad input too


def test_binding_takes_every_array_layout_to_the_same_result():
    """A C-contiguous float64 ndarray goes straight to the C (its data and shape read in
    place); lists, float32, strided, Fortran-order, byte-swapped and read-only arrays are
    converted first.  Every layout gives the result of the plain array, to the bit, one
    sample and a batch, and the result arrays are fresh and writable."""
    dyn = load_dynamics("sdt", backend="c")
    rng = np.random.default_rng(11)
    Q, QD, QDD = rng.uniform(-1, 1, (3, 7, 4)).astype(np.float32).astype(np.float64)   # float32-exact values
    want = dyn.inverse_dynamics(Q, QD, QDD)
    assert want.shape == (7, 4) and want.flags.c_contiguous and want.flags.writeable
    assert_batch_close(dyn.inverse_dynamics(Q[2], QD[2], QDD[2]), want[2], want, "one sample vs batch")
    wide = np.zeros((7, 8))
    wide[:, ::2] = Q
    swapped = Q.astype(Q.dtype.newbyteorder())
    readonly = Q.copy()
    readonly.flags.writeable = False
    for q in (Q.tolist(), Q.astype(np.float32), wide[:, ::2], np.asfortranarray(Q), swapped,
              readonly):
        np.testing.assert_array_equal(dyn.inverse_dynamics(q, QD, QDD), want)
    np.testing.assert_array_equal(dyn.inverse_dynamics(Q[2].tolist(), QD[2], QDD[2]),
                                  dyn.inverse_dynamics(Q[2], QD[2], QDD[2]))
    a, b = dyn.mass_matrix(Q[0]), dyn.mass_matrix(Q[0])
    assert a is not b and a.shape == (4, 4)
    with pytest.raises(ValueError, match=r"q must have shape \(4,\) or \(N, 4\), got \(7, 8\)"):
        dyn.inverse_dynamics(wide, QD, QDD)
