"""Batches of the generated functions: the lane kernels (``sdt_sym.codegen.lanes``) and the
extension's threads.

The contract (``<name>_dynamics.h``): a batch result lies within ``BATCH_REL`` times the
largest magnitude of that output over the batch of the one-sample call's, whatever the
batch's size, a sample's result does not depend on its place in the batch or on the
threads, and a sample that the kernel cannot take (an input that is not finite, a sin or
cos argument past the vector reduction's range) is the scalar function's, to the bit.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from sdt_sym import load_dynamics
from sdt_sym.codegen.lanes import LANES, lane_kernel, lanes_supported

from helpers import BATCH_REL, assert_batch_close, needs_cc

pytestmark = [needs_cc, pytest.mark.cc]


@pytest.fixture(scope="module")
def sdt():
    return load_dynamics("sdt", backend="c")


def _args(spec, count: int, rng, spread: float = 3.0):
    return [rng.uniform(-spread, spread, (count, m[0])) for m in spec["inputs"].values()]


def _tuple(x):
    return x if isinstance(x, tuple) else (x,)


@pytest.mark.parametrize("count", [0, 1, LANES - 1, LANES, 203])
def test_every_function_of_the_manifest_in_lanes_matches_the_scalar_call(sdt, count):
    """Every function of the manifest, batches of 0, 1, a short block, a whole block and
    203 samples (25 blocks and 3), against the one-sample call at each sample."""
    rng = np.random.default_rng(count + 7)
    assert sdt.extension.LANES == LANES
    for key, spec in sdt.manifest["functions"].items():
        args = _args(spec, count, rng)
        got = _tuple(getattr(sdt, key)(*args))
        shapes = [tuple(s) for s in spec["outputs"].values()]
        assert [g.shape for g in got] == [(count, *s) for s in shapes], key
        for s in range(count):
            one = _tuple(getattr(sdt, key)(*[a[s] for a in args]))
            for name, a, b in zip(spec["outputs"], one, got):
                assert_batch_close(a, b[s], b, f"{key}.{name} sample {s} of {count}")


def test_a_samples_result_does_not_depend_on_its_place_or_the_threads(sdt):
    """The same rows in another order, in a batch of another size, and split over 1, 2
    or 3 threads (past three times the functions' BATCH_THREAD_SAMPLES): the same bits."""
    rng = np.random.default_rng(3)
    per = sdt.extension.BATCH_THREAD_SAMPLES
    assert set(per) == set(sdt.manifest["functions"]) and min(per.values()) >= sdt.extension.BATCH_THREAD_MIN
    count = 3 * max(per["forward_dynamics"], per["drive_terms"]) + 77
    Q, QD, TAU = (rng.uniform(-2, 2, (count, 4)) for _ in range(3))
    TAU *= 1e3
    before = sdt.batch_threads()
    try:
        runs = []
        for threads in (1, 2, 3):
            assert sdt.set_batch_threads(threads) >= 1
            assert sdt.batch_threads() == threads
            runs.append((sdt.forward_dynamics(Q, QD, TAU), sdt.drive_terms(Q, QD)))
    finally:
        sdt.set_batch_threads(before)
    for fd, (M, bias) in runs[1:]:
        np.testing.assert_array_equal(fd, runs[0][0])
        np.testing.assert_array_equal(M, runs[0][1][0])
        np.testing.assert_array_equal(bias, runs[0][1][1])
    perm = rng.permutation(count)[:301]
    np.testing.assert_array_equal(sdt.forward_dynamics(Q[perm], QD[perm], TAU[perm]), runs[0][0][perm])


def test_samples_past_the_vector_trigonometry_are_the_scalar_functions(sdt):
    """Angles past the lane kernel's range reduction (4e5 rad) or huge, at every joint: those samples are
    computed by the scalar function (libm's sin and cos), to the bit; the others in their
    block stay within the bound."""
    rng = np.random.default_rng(5)
    Q, QD, QDD = (rng.uniform(-1, 1, (19, 4)) for _ in range(3))
    Q[3], Q[8], Q[9] = 4.5e5 + Q[3], -1e12 * (2 + Q[8]), 3.0e300
    got = sdt.inverse_dynamics(Q, QD, QDD)
    for s in range(19):
        one = sdt.inverse_dynamics(Q[s], QD[s], QDD[s])
        if s in (3, 8, 9):
            np.testing.assert_array_equal(got[s], one)
        else:
            assert_batch_close(one, got[s], got[[k for k in range(19) if k not in (3, 8, 9)]], f"sample {s}")


def test_vector_sine_and_cosine_are_within_an_ulp_of_libm(tmp_path):
    """The kernels' sin and cos, compiled from a function of one angle, against Python's
    math.sin and math.cos (the C library's) at angles up to 4e5 rad, multiples of pi/2
    among them: at most one unit in the last place of the reference apart."""
    import casadi as ca

    from sdt_sym.codegen.lanes import lane_kernels
    from sdt_sym.runtime.build import C_FLAGS, compile_c

    x = ca.SX.sym("x", 1)
    f = ca.Function("probe_trig", [x], [ca.vertcat(ca.sin(x), ca.cos(x))])
    assert lanes_supported(f)
    kernels = lane_kernels([(f, False)])
    assert kernels.count("Lane_sincos(&s0, &c0") == 1          # one reduction for the pair
    rng = np.random.default_rng(17)
    xs = np.concatenate([rng.uniform(-1, 1, 2000), rng.uniform(-100, 100, 2000), rng.uniform(-4e5, 4e5, 2000),
                         np.arange(-2000, 2000) * (math.pi / 2), [0.0, -0.0, 5e-324, 1e-300, 0.7853981633974483,
                                                                 2.356194490192345, -3.9269908169872414, 399999.99]])
    (tmp_path / "xs.txt").write_text("\n".join(float(v).hex() for v in xs) + "\n")
    (tmp_path / "trig.c").write_text(kernels + r"""
#include <stdio.h>
int main(void) {
  double x[8], y[16];
  int m = 0, l;
  const double *arg[1] = {x};
  double *res[1] = {y};
  while (scanf("%la", &x[m]) == 1)
    if (++m == 8) {
      if (probe_trig_lanes(8, arg, res) != 0) return 3;
      for (l = 0; l < 8; ++l) printf("%a %a\n", y[2 * l], y[2 * l + 1]);
      m = 0;
    }
  return m != 0;
}
""")
    if not __import__("os").environ.get("SDT_SYM_SCALAR_BATCH"):
        exe = compile_c([tmp_path / "trig.c"], tmp_path / "trig", flags=C_FLAGS + ["-D_POSIX_C_SOURCE=200809L"])
        out = __import__("subprocess").run([str(exe)], stdin=open(tmp_path / "xs.txt"), capture_output=True, text=True,
                                          check=True).stdout.split()
        got = np.array([float.fromhex(v) for v in out]).reshape(-1, 2)
        n = len(got)
        ref = np.array([[math.sin(v), math.cos(v)] for v in xs[:n]])
        ulps = np.abs(got - ref) / np.vectorize(math.ulp)(ref)
        assert n == len(xs) and ulps.max() <= 1.0, f"worst {ulps.max():.2f} ulp at x = {xs[:n][ulps.max(axis=1).argmax()]!r}"
        assert 0.0 < np.mean(ulps > 0) < 0.5            # the kernel is its own code, not libm's


def test_batch_bad_input_names_the_sample_and_writes_nothing_of_the_callers(sdt):
    """Batches that disagree, of the wrong shape or dtype, or with a value that is not
    finite: the binding's one-line error; the caller's arrays are untouched."""
    rng = np.random.default_rng(9)
    Q, QD, QDD = (rng.uniform(-1, 1, (40, 4)) for _ in range(3))
    keep = [a.copy() for a in (Q, QD, QDD)]
    Q[21, 2] = np.nan
    with pytest.raises(ValueError, match=r"^sdt\.inverse_dynamics: q\[21, 2\] is not finite \(nan\)$"):
        sdt.inverse_dynamics(Q, QD, QDD)
    Q[21, 2] = keep[0][21, 2]
    with pytest.raises(ValueError, match=r"qd has 39 samples, q has 40"):
        sdt.inverse_dynamics(Q, QD[:39], QDD)
    with pytest.raises(ValueError, match=r"qdd must have shape \(4,\) or \(N, 4\), got \(40, 3\)"):
        sdt.inverse_dynamics(Q, QD, QDD[:, :3])
    with pytest.raises(TypeError, match=r"must be real numbers"):
        sdt.inverse_dynamics(Q.astype(complex), QD, QDD)
    QD[39, 0] = -np.inf
    with pytest.raises(ValueError, match=r"qd\[39, 0\] is not finite \(-inf\)"):
        sdt.inverse_dynamics(Q, QD, QDD)
    QD[39, 0] = keep[1][39, 0]
    for a, b in zip((Q, QD, QDD), keep):
        np.testing.assert_array_equal(a, b)
    for bad in (0, -1, 257, True):
        with pytest.raises(ValueError, match=r"set_batch_threads: the count must be an integer from 1 to 256"):
            sdt.set_batch_threads(bad)
    with pytest.raises(TypeError):
        sdt.set_batch_threads(1.5)


def test_a_batch_releases_the_gil(sdt):
    """While one Python thread runs batches on one thread of its own, another Python
    thread keeps running: it records times inside the middle half of the calls, which it
    could not with the GIL held."""
    rng = np.random.default_rng(2)
    Q, QD, QDD = (rng.uniform(-1, 1, (200_000, 4)) for _ in range(3))
    before = sdt.set_batch_threads(1)
    ticks, windows, done = [], [], threading.Event()

    def spin():
        while not done.is_set():
            ticks.append(time.perf_counter())

    other = threading.Thread(target=spin)
    other.start()
    try:
        for _ in range(10):
            t0 = time.perf_counter()
            sdt.inverse_dynamics(Q, QD, QDD)
            windows.append((t0, time.perf_counter()))
    finally:
        done.set()
        other.join()
        sdt.set_batch_threads(before)
    t = np.array(ticks)
    inside = sum(int(np.count_nonzero((t > a + (b - a) / 4) & (t < b - (b - a) / 4))) for a, b in windows)
    assert inside > 0, f"no tick inside {len(windows)} calls of {np.median([b - a for a, b in windows]) * 1e3:.1f} ms"


def test_batch_bound_is_the_documented_one():
    """The tests' bound is the header's: 1e-15 of the output's largest magnitude."""
    text = (__import__("pathlib").Path(__file__).resolve().parents[2] / "generated" / "sdt"
            / "sdt_dynamics.h").read_text()
    assert "by at most 1e-15" in " ".join(text.split()) and BATCH_REL == 1e-15
    assert math.isclose(BATCH_REL, 1e-15)


PROGRAM = r"""
#include <stdio.h>
#include <stdlib.h>
#include "sdt_dynamics.h"
#define N SDT_DOF
#define S 203
int main(void) {
  static double q[S * N], qd[S * N], tau[S * N], one[S * N], all[S * N];
  int s, same = 0, rc;
  srand(7);
  for (s = 0; s < S * N; ++s) q[s] = 4.0 * rand() / RAND_MAX - 2, qd[s] = 2.0 * rand() / RAND_MAX - 1,
                              tau[s] = 2e3 * rand() / RAND_MAX - 1e3;
  for (s = 0; s < S; ++s)
    if (sdt_forward_dynamics(q + s * N, qd + s * N, tau + s * N, one + s * N) != SDT_OK) return 3;
  rc = sdt_forward_dynamics_batch(S, q, qd, tau, all);
  for (s = 0; s < S * N; ++s) same += one[s] == all[s];
  printf("%d %d %d\n", rc, same, S * N);
  return 0;
}
"""


@pytest.mark.slow
@pytest.mark.parametrize("scalar", [False, True])
def test_the_c_batch_without_lanes_is_the_scalar_loop(tmp_path, scalar):
    """The committed C compiled as it is (lanes on this AVX-512 machine: some elements differ
    in their last bits) and with SDT_SYM_SCALAR_BATCH (the loop over the scalar function:
    every element equal), called from C."""
    import pathlib
    import subprocess

    from sdt_sym.runtime.build import C_FLAGS, compile_c, dynamics_sources

    gen = pathlib.Path(__file__).resolve().parents[2] / "generated" / "sdt"
    (tmp_path / "p.c").write_text(PROGRAM)
    flags = C_FLAGS + [f"-I{gen}"] + (["-DSDT_SYM_SCALAR_BATCH"] if scalar else [])
    exe = compile_c([tmp_path / "p.c", *dynamics_sources(gen, "sdt")], tmp_path / "p", flags=flags)
    rc, same, total = map(int, subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split())
    assert rc == 0
    if scalar:
        assert same == total
    else:
        has_avx512 = " avx512f" in open("/proc/cpuinfo").read()
        assert (same < total) == has_avx512, (same, total)


def test_the_casadi_fallback_takes_the_thread_setting_and_has_one_thread():
    """Without the compiled extension there are no threads: the setting is checked the same
    way and the count is 1."""
    cs = load_dynamics("sdt", backend="casadi")
    assert cs.set_batch_threads(2) == 1 and cs.batch_threads() == 1 and cs.set_batch_threads(None) == 1
    with pytest.raises(ValueError, match=r"set_batch_threads: the count must be an integer from 1 to 256"):
        cs.set_batch_threads(0)
