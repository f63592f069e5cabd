"""Batches of the generated functions: the scalar C call, the lane kernels of ``<function>_batch``
(one core), the Python batch call, and its speed-up over two threads as users get it.

    python -m benchmarks.batch              # writes benchmarks/batch_results.md
    python -m benchmarks.batch --quick      # fewer repeats, for a look

For the SDT and a generic 7-DoF chain (``benchmarks/chains.py``, seed 1, standard DH),
inverse dynamics, the mass matrix and forward dynamics, at seeded random states (q, qd,
qdd uniform in [-1, 1]; forward dynamics on the torques of those states, so the
accelerations are realistic).

One C executable per model, built with the generator's flags, times in each repeat a loop
of scalar calls over ``STATES`` states (``<name>_<function>``), one
``<name>_<function>_batch`` call over them, and, for the work's own scaling, the CPU time
(``CLOCK_THREAD_CPUTIME_ID``) of a ``BIG``-state batch on one thread against the larger of
the two threads' CPU times when it is split in two halves.

The thread speed-up is measured through the model's extension (``load_dynamics``), the
way a user calls it: the same call timed with ``set_batch_threads(1)`` and with
``set_batch_threads(2)``, alternately (the order swapped every repeat), on ``MEDIUM``
and on ``BIG`` states, calls back to back (as in an MPC horizon or a sweep), and on
``MEDIUM`` states with ``GAP`` of sleep before each call (the pool's worker asleep and
its processor idle).  A third C program measures the thread start latencies the
extension's pool is built around.  Figures are medians over repeats; ratios are medians
of the ratios within each repeat, so the machine's drift cancels.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sdt_sym import load_dynamics, load_model
from sdt_sym.codegen.emit import render, write_output
from sdt_sym.files import atomic_write
from sdt_sym.runtime.build import C_FLAGS, compile_c, dynamics_sources

from .__main__ import machine
from .chains import generic_chain_toml

HERE = Path(__file__).resolve().parent
STATES = 4096
MEDIUM = 16384
BIG = 131072
GAP = 0.002
FUNCTIONS = ("inverse_dynamics", "mass_matrix", "forward_dynamics")

PROGRAM = r"""
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{name}_dynamics.h"
#define N {NAME}_DOF
static double *Q, *QD, *X3, *TAU, *OUT;
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}
static int run(int fn, long start, int count) {{
  switch (fn) {{
  case 0: return {name}_inverse_dynamics_batch(count, Q + start * N, QD + start * N, X3 + start * N, OUT + start * N * N);
  case 1: return {name}_mass_matrix_batch(count, Q + start * N, OUT + start * N * N);
  default: return {name}_forward_dynamics_batch(count, Q + start * N, QD + start * N, TAU + start * N, OUT + start * N * N);
  }}
}}
static int scalar(int fn, long s) {{
  switch (fn) {{
  case 0: return {name}_inverse_dynamics(Q + s * N, QD + s * N, X3 + s * N, OUT + s * N * N);
  case 1: return {name}_mass_matrix(Q + s * N, OUT + s * N * N);
  default: return {name}_forward_dynamics(Q + s * N, QD + s * N, TAU + s * N, OUT + s * N * N);
  }}
}}
static double cpu(void) {{ struct timespec t; clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}
typedef struct {{ int fn; long start; int count; int rc; double cpu; }} Job;
static void *thread(void *p) {{
  Job *j = (Job *)p;
  double c0 = cpu();
  j->rc = run(j->fn, j->start, j->count);
  j->cpu = cpu() - c0;
  return NULL;
}}
static double split_cpu;                    /* the larger of the two threads' CPU times, of the last split */
static int split(int fn, int count) {{      /* two threads, the halves in multiples of 8 */
  pthread_t t;
  Job a, b;
  int half = (count / 2 + 7) / 8 * 8;
  a.fn = b.fn = fn, a.start = 0, a.count = half, b.start = half, b.count = count - half;
  if (pthread_create(&t, NULL, thread, &b) != 0) return -1;
  thread(&a);
  pthread_join(t, NULL);
  split_cpu = a.cpu > b.cpu ? a.cpu : b.cpu;
  return a.rc | b.rc;
}}
static double *load(const char *path, long count) {{
  double *x = malloc(sizeof(double) * count);
  FILE *f = fopen(path, "rb");
  if (!x || !f || fread(x, sizeof(double), count, f) != (size_t)count) exit(3);
  fclose(f);
  return x;
}}
int main(int argc, char **argv) {{
  int repeats, r, fn, rc = 0;
  long s, S, big;
  if (argc != 8) return 2;
  S = atol(argv[1]), big = atol(argv[2]), repeats = atoi(argv[3]);
  Q = load(argv[4], big * N), QD = load(argv[5], big * N), X3 = load(argv[6], big * N), TAU = load(argv[7], big * N);
  OUT = malloc(sizeof(double) * big * N * N);
  if (!OUT) return 3;
  for (r = 0; r < repeats; ++r)
    for (fn = 0; fn < 3; ++fn) {{
      double t[3], c1;
      t[0] = now();
      for (s = 0; s < S; ++s) rc |= scalar(fn, s);
      t[1] = now();
      rc |= run(fn, 0, (int)S);
      t[2] = now();
      c1 = cpu();
      rc |= run(fn, 0, (int)big);
      c1 = cpu() - c1;
      rc |= split(fn, (int)big);
      printf("%d %.6e %.6e %.6e %.6e\n", fn, (t[1] - t[0]) / S, (t[2] - t[1]) / S, c1 / big, split_cpu / big);
    }}
  return rc != 0;
}}
"""


def generic_chain(tmp: Path):
    path = tmp / "generic7.toml"
    path.write_text(generic_chain_toml(7, 1, "standard"))
    return load_model(path)


def states(dyn, n: int, count: int):
    rng = np.random.default_rng(20261218)
    q, qd, qdd = (rng.uniform(-1, 1, (count, n)) for _ in range(3))
    tau = dyn.inverse_dynamics(q, qd, qdd)
    return q, qd, qdd, tau


def build(gen: Path, name: str, tmp: Path) -> Path:
    src = tmp / f"{name}_batch_bench.c"
    src.write_text(PROGRAM.format(name=name, NAME=name.upper()))
    flags = C_FLAGS + ["-D_POSIX_C_SOURCE=199309L", f"-I{gen}"]
    return compile_c([src, *dynamics_sources(gen, name)], tmp / f"{name}_batch_bench", flags=flags,
                     extra=["-pthread"])


def measure_c(exe: Path, files, repeats: int) -> dict:
    out = subprocess.run([str(exe), str(STATES), str(BIG), str(repeats), *map(str, files)], capture_output=True,
                         text=True, check=True).stdout
    rows = np.array([[float(x) for x in line.split()] for line in out.splitlines()])
    res = {}
    for k, f in enumerate(FUNCTIONS):
        a = rows[rows[:, 0] == k, 1:]
        scalar, batch, cpu1, cpu2 = a.T
        res[f] = {"scalar": float(np.median(scalar)), "batch": float(np.median(batch)),
                  "ratio": float(np.median(batch / scalar)), "cpu_speedup": float(np.median(cpu1 / cpu2))}
    return res


def measure_python(dyn, data, repeats: int) -> dict:
    calls = _calls(dyn, data, STATES)
    before = dyn.set_batch_threads(1)
    try:
        res = {}
        for f, call in calls.items():
            call()
            ts = []
            for _ in range(repeats * 5):
                t0 = time.perf_counter()
                call()
                ts.append(time.perf_counter() - t0)
            res[f] = statistics.median(ts) / STATES
    finally:
        dyn.set_batch_threads(before)
    return res


def _calls(dyn, data, count: int) -> dict:
    q, qd, qdd, tau = (x[:count] for x in data)
    return {"inverse_dynamics": lambda: dyn.inverse_dynamics(q, qd, qdd), "mass_matrix": lambda: dyn.mass_matrix(q),
            "forward_dynamics": lambda: dyn.forward_dynamics(q, qd, tau)}


def thread_speedup(dyn, call, repeats: int, gap: float = 0.0, block: int = 5) -> dict:
    """``call`` timed with one batch thread and with two: in each repeat a block of ``block``
    calls with each setting (the order swapped every repeat; the first call of a block, right
    after the setting changed, is not counted), ``gap`` seconds of sleep before each call.
    The median times, and the median over repeats of the ratio of the blocks' medians (one
    thread's over two threads')."""
    t = {1: [], 2: []}
    ratios = []
    before = dyn.set_batch_threads(2)
    try:
        call()
        for r in range(repeats):
            med = {}
            for th in ((1, 2) if r % 2 else (2, 1)):
                dyn.set_batch_threads(th)
                call()
                ts = []
                for _ in range(block):
                    if gap:
                        time.sleep(gap)
                    t0 = time.perf_counter()
                    call()
                    ts.append(time.perf_counter() - t0)
                med[th] = statistics.median(ts)
                t[th] += ts
            ratios.append(med[1] / med[2])
    finally:
        dyn.set_batch_threads(before)
    return {"one": statistics.median(t[1]), "two": statistics.median(t[2]), "speedup": statistics.median(ratios)}


def measure_threads(dyn, data, repeats: int) -> dict:
    """Per function: back-to-back calls on MEDIUM and BIG states, and MEDIUM states GAP apart."""
    res = {}
    medium, big = _calls(dyn, data, MEDIUM), _calls(dyn, data, BIG)
    for f in FUNCTIONS:
        res[f] = {"medium": thread_speedup(dyn, medium[f], repeats),
                  "big": thread_speedup(dyn, big[f], repeats),
                  "gap": thread_speedup(dyn, medium[f], repeats, GAP)}
    return res


LATENCY = r"""
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static void pause_for(double s) {                  /* < 0: busy, > 0: asleep */
  if (s < 0) { double t = now(); while (now() - t < -s) {} }
  else { struct timespec ts = {0, (long)(s * 1e9)}; nanosleep(&ts, NULL); }
}
static double t_first;
static void *first(void *p) { (void)p; t_first = now(); return NULL; }
static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cv = PTHREAD_COND_INITIALIZER;
static atomic_int gen, seen_gen, spin;
static double t_wake;
static void *worker(void *p) {                     /* waits for gen to move: spinning if spin, else on cv */
  int seen = 0, g;
  (void)p;
  for (;;) {
    if (atomic_load(&spin)) while ((g = atomic_load(&gen)) == seen) {}
    pthread_mutex_lock(&mu);
    while ((g = atomic_load(&gen)) == seen) pthread_cond_wait(&cv, &mu);
    pthread_mutex_unlock(&mu);
    t_wake = now();
    seen = g;
    atomic_store(&seen_gen, g);
    if (g < 0) return NULL;
  }
}
int main(int argc, char **argv) {
  const int R = atoi(argv[1]);
  const double gaps[] = {-100e-6, 1e-3, 10e-3};
  int kind, k, r;
  pthread_t w;
  if (argc != 2 || R < 1) return 2;
  for (kind = 0; kind < 3; ++kind) {                /* 0: pthread_create, 1: cv wake, 2: spinning thread */
    if (kind) {
      atomic_store(&spin, kind == 2), atomic_store(&gen, 0), atomic_store(&seen_gen, 0);
      if (pthread_create(&w, NULL, worker, NULL) != 0) return 3;
    }
    for (k = 0; k < 3; ++k)
      for (r = 0; r < R; ++r) {
        double t0;
        pause_for(gaps[k]);
        if (kind == 0) {
          pthread_t t;
          t0 = now();
          if (pthread_create(&t, NULL, first, NULL) != 0) return 3;
          pthread_join(t, NULL);
          printf("%d %d %.9f\n", kind, k, t_first - t0);
        } else {
          int g = atomic_load(&gen) + 1;
          t0 = now();
          pthread_mutex_lock(&mu);
          atomic_store(&gen, g);
          pthread_cond_signal(&cv);
          pthread_mutex_unlock(&mu);
          while (atomic_load(&seen_gen) != g) {}
          printf("%d %d %.9f\n", kind, k, t_wake - t0);
        }
      }
    if (kind) {
      pthread_mutex_lock(&mu);
      atomic_store(&gen, -1);
      pthread_cond_signal(&cv);
      pthread_mutex_unlock(&mu);
      pthread_join(w, NULL);
    }
  }
  return 0;
}
"""
LATENCY_KINDS = ("`pthread_create` to the new thread's first instruction",
                 "condition-variable signal to the sleeping thread's return from `pthread_cond_wait`",
                 "store to a spinning thread seeing it")
LATENCY_GAPS = ("100 us busy", "1 ms asleep", "10 ms asleep")


def measure_latency(tmp: Path, repeats: int) -> np.ndarray:
    """Rows (kind, gap, seconds) of the LATENCY program: ``repeats`` samples of each kind after each gap."""
    src = tmp / "thread_latency.c"
    src.write_text(LATENCY)
    exe = compile_c([src], tmp / "thread_latency", flags=["-std=c11", "-O2", "-Wall", "-D_POSIX_C_SOURCE=199309L"],
                    extra=["-pthread"])
    out = subprocess.run([str(exe), str(repeats)], capture_output=True, text=True, check=True, timeout=600).stdout
    return np.array([[float(x) for x in line.split()] for line in out.splitlines()])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.batch", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="5 repeats instead of 31")
    ap.add_argument("--out", type=Path, default=HERE / "batch_results.md")
    args = ap.parse_args(argv)
    repeats = 5 if args.quick else 31
    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        print("batch: thread latencies", file=sys.stderr)
        lat = measure_latency(tmp, 40 if args.quick else 200)
        chain = generic_chain(tmp)
        chain_gen = tmp / chain.name
        write_output(render(chain), chain_gen)
        for label, gen, model in (("SDT, 4 DoF", (HERE.parent / "generated" / "sdt").resolve(), load_model("sdt")),
                                  (f"generic 7 DoF ({chain.name})", chain_gen, chain)):
            print(f"batch: {label}", file=sys.stderr)
            dyn = load_dynamics(gen, backend="c")
            data = states(dyn, model.n, BIG)
            files = []
            for nm, x in zip(("q", "qd", "qdd", "tau"), data):
                p = tmp / f"{model.name}_{nm}.bin"
                np.ascontiguousarray(x).tofile(p)
                files.append(p)
            exe = build(gen, model.name, tmp)
            c = measure_c(exe, files, repeats)
            py = measure_python(dyn, data, repeats)
            th = measure_threads(dyn, data, repeats)
            share = {f: dyn.extension.BATCH_THREAD_SAMPLES[f] for f in FUNCTIONS}
            th["output"] = {f: BIG * 8 * sum(int(np.prod(s)) for s in dyn.manifest["functions"][f]["outputs"].values())
                            for f in FUNCTIONS}
            rows.append((label, c, py, th, share))
    load1 = os.getloadavg()[0]
    cmd = "python -m benchmarks.batch" + (" --quick" if args.quick else "")
    lines = ["# Batches: lane kernels and threads", "",
             f"Machine: {machine()}", "", f"Reproduce: `{cmd}` (from the repository root)", "",
             f"Load average (1 min) at the start and end: {load0:.1f} and {load1:.1f} on {os.cpu_count()} cores. "
             "Other work on the machine inflates the absolute times and lowers the two-thread figures most (the "
             "second thread competes with it for the second core).", "",
             "## One core: scalar C, lane kernels, Python", "",
             f"Per-sample times, medians over {repeats} repeats of one C executable per model (each repeat runs the "
             "columns one right after the other); ratios are medians of the per-repeat ratios. "
             f"`scalar C`: a loop of `<name>_<function>` calls over {STATES} states; `batch, 1 core`: one "
             "`<name>_<function>_batch` call over them (the AVX-512 lane kernels); `Python batch`: the extension's "
             f"call on the {STATES} states with one batch thread (`set_batch_threads(1)`), median over "
             f"{5 * repeats} calls, per sample.", "",
             "| chain | function | scalar C | batch, 1 core | batch / scalar | Python batch | Python / C batch |",
             "|---|---|---|---|---|---|---|"]
    for label, c, py, _, _ in rows:
        for f in FUNCTIONS:
            r = c[f]
            lines.append(f"| {label} | {f} | {r['scalar'] * 1e9:.1f} ns | {r['batch'] * 1e9:.1f} ns | "
                         f"{r['ratio']:.3f} | {py[f] * 1e9:.1f} ns | {py[f] / r['batch']:.3f} |")
    lines += ["", "## Two threads, through the extension", "",
              "Each figure: one Python call of the extension (`dyn.inverse_dynamics(q, qd, qdd)` etc., (N, n) "
              "arrays, a new output array per call), timed with `set_batch_threads(1)` and with "
              f"`set_batch_threads(2)`: {repeats} repeats, each a block of 5 timed calls with each setting (the "
              "order swapped every repeat; the call right after the setting changed is not timed); the speed-up "
              "is the median over repeats of the one-thread block's median wall time (`time.perf_counter`) over "
              f"the two-thread block's. `{MEDIUM}` and `{BIG}`: batches of that many states, calls back to back "
              f"(as in an MPC horizon or a sweep); `{MEDIUM}, {GAP * 1e3:g} ms apart`: {GAP * 1e3:g} ms of sleep "
              "before each call (the pool's worker has gone to sleep and its processor idles); `1 thread, "
              f"{BIG}`: the one-thread call's median time, per sample; `split from`: the smallest batch the "
              "extension splits over two threads (twice `BATCH_THREAD_SAMPLES[function]`), below which both "
              f"settings run the same code; `CPU time, {BIG}`: from the C executable, a {BIG}-state batch's CPU "
              "time on one thread over the larger of the two threads' CPU times (`CLOCK_THREAD_CPUTIME_ID`) when "
              "it is split in two halves: how well the work itself splits, what two free cores would give; "
              f"`output, {BIG}`: the bytes of the call's new output array (past 32 MiB glibc maps each one afresh, and "
              "the threads' first writes fault in and zero its pages, work of the kernel that splits less well).", "",
              f"| chain | function | split from | 1 thread, {BIG} | speed-up, {MEDIUM} | speed-up, {BIG} | "
              f"speed-up, {MEDIUM}, {GAP * 1e3:g} ms apart | CPU time, {BIG} | output, {BIG} |",
              "|---|---|---|---|---|---|---|---|---|"]
    for label, c, _, th, share in rows:
        for f in FUNCTIONS:
            r = th[f]
            lines.append(f"| {label} | {f} | {2 * share[f]} | {r['big']['one'] / BIG * 1e9:.1f} ns | "
                         f"{r['medium']['speedup']:.2f} | {r['big']['speedup']:.2f} | {r['gap']['speedup']:.2f} | "
                         f"{c[f]['cpu_speedup']:.2f} | {th['output'][f] / 2**20:.1f} MiB |")
    lines += ["", "## Thread start latency", "",
              f"From a C program: {int(len(lat) / 9)} samples of each, after each kind of pause of the calling "
              "thread (busy, or asleep in `nanosleep`), in microseconds (`CLOCK_MONOTONIC`): the start of a "
              "thread made per call, the wake-up of a thread asleep on a condition variable (the pool's worker "
              "when no batch came for a while) and of a spinning one (the pool's worker just after a batch).", "",
              "| what | after | median | 10 % | 90 % | max |", "|---|---|---|---|---|---|"]
    for k, what in enumerate(LATENCY_KINDS):
        for g, after in enumerate(LATENCY_GAPS):
            v = lat[(lat[:, 0] == k) & (lat[:, 1] == g), 2] * 1e6
            lines.append(f"| {what} | {after} | {np.median(v):.1f} us | {np.percentile(v, 10):.1f} us | "
                         f"{np.percentile(v, 90):.1f} us | {v.max():.1f} us |")
    worst = max(c[f]["ratio"] for _, c, _, _, _ in rows for f in FUNCTIONS)
    slow = min(th[f]["big"]["speedup"] for _, _, _, th, _ in rows for f in FUNCTIONS)
    slow_m = min(th[f]["medium"]["speedup"] for _, _, _, th, _ in rows for f in FUNCTIONS)
    slow_g = min(th[f]["gap"]["speedup"] for _, _, _, th, _ in rows for f in FUNCTIONS)
    slow_cpu = min(c[f]["cpu_speedup"] for _, c, _, _, _ in rows for f in FUNCTIONS)
    pyw = max(py[f] / c[f]["batch"] for _, c, py, _, _ in rows for f in FUNCTIONS)
    lines += ["", f"Largest batch / scalar ratio: {worst:.3f} (goal: at most 0.4). Smallest two-thread speed-up "
              f"through the extension: {slow:.2f} at {BIG} states (goal: at least 1.7), {slow_m:.2f} at {MEDIUM}, "
              f"{slow_g:.2f} at {MEDIUM} with {GAP * 1e3:g} ms between calls (goal: not below 1, no split slower "
              f"than one thread); the work's CPU-time speed-up: at least {slow_cpu:.2f}. Largest Python / C batch "
              f"ratio: {pyw:.3f} (goal: at most 1.3).", "",
              "The scalar C call is the checked one (pointers, finiteness, pivots), as the batch is; the batch's "
              "results lie within 1e-15 of the scalar call's relative to the output's largest magnitude over the "
              "batch (`tests/runtime/test_batch.py`), and are the same bits for any thread count "
              "(`tests/runtime/test_batch_threads.py`).", ""]
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
