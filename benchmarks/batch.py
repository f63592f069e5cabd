"""Batches of the generated functions: the scalar C call, the lane kernels of ``<function>_batch``
(one core), the same over two POSIX threads, and the Python batch call.

    python -m benchmarks.batch              # writes benchmarks/batch_results.md
    python -m benchmarks.batch --quick      # fewer repeats, for a look

For the SDT and a generic 7-DoF chain (``benchmarks/chains.py``, seed 1, standard DH),
inverse dynamics, the mass matrix and forward dynamics, each at ``STATES`` seeded random
states (q, qd, qdd uniform in [-1, 1]; forward dynamics on the torques of those states,
so the accelerations are realistic).  One C executable per model, built with the
generator's flags, times in each repeat, one right after the other: a loop of scalar
calls over the states (``<name>_<function>``), one ``<name>_<function>_batch`` call over
them, the same batch split in two halves over two threads, and for the thread speed-up
one batch of ``BIG`` states on one thread and then split over two.  The Python figure is
the model's extension (``load_dynamics``) called on the same ``STATES`` states with one
batch thread.  Figures are medians over repeats, per sample; ratios are medians of the
ratios within each repeat, so the machine's drift cancels.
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
BIG = 131072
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
      double t[6], c1;
      t[0] = now();
      for (s = 0; s < S; ++s) rc |= scalar(fn, s);
      t[1] = now();
      rc |= run(fn, 0, (int)S);
      t[2] = now();
      rc |= split(fn, (int)S);
      t[3] = now();
      c1 = cpu();
      rc |= run(fn, 0, (int)big);
      c1 = cpu() - c1;
      t[4] = now();
      rc |= split(fn, (int)big);
      t[5] = now();
      printf("%d %.6e %.6e %.6e %.6e %.6e %.6e %.6e\n", fn, (t[1] - t[0]) / S, (t[2] - t[1]) / S, (t[3] - t[2]) / S,
             (t[4] - t[3]) / big, (t[5] - t[4]) / big, c1 / big, split_cpu / big);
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
        scalar, batch, split, big1, big2, cpu1, cpu2 = a.T
        res[f] = {"scalar": float(np.median(scalar)), "batch": float(np.median(batch)),
                  "split": float(np.median(split)), "big1": float(np.median(big1)), "big2": float(np.median(big2)),
                  "ratio": float(np.median(batch / scalar)), "speedup_small": float(np.median(batch / split)),
                  "speedup": float(np.median(big1 / big2)), "cpu_speedup": float(np.median(cpu1 / cpu2))}
    return res


def measure_python(dyn, data, repeats: int) -> dict:
    q, qd, qdd, tau = (x[:STATES] for x in data)
    calls = {"inverse_dynamics": lambda: dyn.inverse_dynamics(q, qd, qdd),
             "mass_matrix": lambda: dyn.mass_matrix(q), "forward_dynamics": lambda: dyn.forward_dynamics(q, qd, tau)}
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
            rows.append((label, c, py))
    load1 = os.getloadavg()[0]
    cmd = "python -m benchmarks.batch" + (" --quick" if args.quick else "")
    lines = ["# Batches: lane kernels and threads", "",
             f"Machine: {machine()}", "", f"Reproduce: `{cmd}` (from the repository root)", "",
             f"Per-sample times, medians over {repeats} repeats of one executable per model (each repeat runs "
             "the columns one right after the other); ratios are medians of the per-repeat ratios. "
             f"`scalar C`: a loop of `<name>_<function>` calls over {STATES} states; `batch, 1 core`: one "
             f"`<name>_<function>_batch` call over them (the AVX-512 lane kernels); `2 threads`: that batch split in "
             f"two halves over two POSIX threads; `speed-up`: a batch of {BIG} states on one thread over the same "
             "split in two (the extension's split, `set_batch_threads`), in wall time; `the same in CPU time`: the "
             "one-thread run's CPU time over the larger of the two threads' CPU times (`CLOCK_THREAD_CPUTIME_ID`), "
             "the speed-up two free cores would give for this split, which the wall-time figure reaches only when "
             "nothing else runs; `Python`: the extension's call on the "
             f"{STATES} states, one batch thread (`set_batch_threads(1)`), per sample. "
             f"Load average (1 min) at the start and end: {load0:.1f} and {load1:.1f} on {os.cpu_count()} cores: "
             "the machine was shared with other work while this ran, which inflates the absolute times and lowers "
             "the two-thread figures most (the second thread competes with the other work for the second core).", "",
             "| chain | function | scalar C | batch, 1 core | batch / scalar | 2 threads (4096) | "
             f"speed-up, 2 threads ({BIG}) | the same in CPU time | Python batch | Python / C batch |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for label, c, py in rows:
        for f in FUNCTIONS:
            r = c[f]
            lines.append(f"| {label} | {f} | {r['scalar'] * 1e9:.1f} ns | {r['batch'] * 1e9:.1f} ns | "
                         f"{r['ratio']:.3f} | {r['split'] * 1e9:.1f} ns | {r['speedup']:.2f} | {r['cpu_speedup']:.2f} | "
                         f"{py[f] * 1e9:.1f} ns | {py[f] / r['batch']:.3f} |")
    worst = max(c[f]["ratio"] for _, c, _ in rows for f in FUNCTIONS)
    slow = min(c[f]["speedup"] for _, c, _ in rows for f in FUNCTIONS)
    slow_cpu = min(c[f]["cpu_speedup"] for _, c, _ in rows for f in FUNCTIONS)
    pyw = max(py[f] / c[f]["batch"] for _, c, py in rows for f in FUNCTIONS)
    lines += ["", f"Largest batch / scalar ratio: {worst:.3f} (goal: at most 0.4). Smallest two-thread speed-up: "
              f"{slow:.2f} in wall time (goal: at least 1.7), {slow_cpu:.2f} in CPU time. Largest Python / C batch ratio: {pyw:.3f} (goal: at most 1.3).", "",
              "The scalar C call is the checked one (pointers, finiteness, pivots), as the batch is; the batch's "
              "results lie within 1e-15 of the scalar call's relative to the output's largest magnitude over the "
              "batch (`tests/runtime/test_batch.py`).", ""]
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
