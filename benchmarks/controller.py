"""Step time of the generated real-time controller core (computed torque on).

    python -m benchmarks.controller        # writes benchmarks/controller_results.md

1 000 000 calls of ``sdt_controller_step`` with feedforward, each timed with
``clock_gettime(CLOCK_MONOTONIC)`` on states cycled from the typical motion;
reports the median, 99.9th percentile and worst step.  The clock's own cost is
measured the same way and reported beside them (it is included in each figure).
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime.build import compiler
from sdt_sym.files import atomic_write
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.control.tuning import tune

from .__main__ import machine
from .harness import _c_array

HERE = Path(__file__).resolve().parent
STEPS = 1_000_000

PROGRAM = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "sdt_controller.h"
#define N SDT_DOF
#define S {S}
{arrays}
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }}
static int cmp(const void *a, const void *b) {{ double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y); }}
static double dt[{steps}], clk[{steps}];
int main(void) {{
  sdt_config cfg = sdt_default_config;
  double tau[N];
  volatile double sink = 0;
  int k; long i;
  for (k = 0; k < N; ++k) {{ cfg.kp[k] = KP[k]; cfg.kd[k] = KD[k]; }}
  cfg.feedforward = 1;
  for (i = 0; i < {steps}; ++i) {{
    int s = (int)(i % S);
    double t0 = now();
    sdt_controller_step(&cfg, QR + s * N, QDR + s * N, QDDR + s * N, Q + s * N, QD + s * N, tau, NULL);
    double t1 = now();
    dt[i] = t1 - t0; sink += tau[0];
  }}
  for (i = 0; i < {steps}; ++i) {{ double t0 = now(); double t1 = now(); clk[i] = t1 - t0; }}
  qsort(dt, {steps}, sizeof(double), cmp);
  qsort(clk, {steps}, sizeof(double), cmp);
  printf("%.1f %.1f %.1f %.1f %.1f\n", dt[{steps} / 2], dt[(long)({steps} * 0.999)], dt[{steps} - 1],
         clk[{steps} / 2], clk[{steps} - 1]);
  return sink == 12345.678;
}}
"""


def main() -> int:
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    idx = np.linspace(0, len(traj.t) - 1, 256).astype(int)
    rng = np.random.default_rng(5)
    arrays = (_c_array("QR", traj.q[idx]) + _c_array("QDR", traj.qd[idx]) + _c_array("QDDR", traj.qdd[idx])
              + _c_array("Q", traj.q[idx] + rng.normal(0, 1e-4, (256, 4)))
              + _c_array("QD", traj.qd[idx] + rng.normal(0, 1e-3, (256, 4)))
              + _c_array("KP", np.array([r.kp for r in rows])) + _c_array("KD", np.array([r.kd for r in rows])))
    gen = (HERE.parent / "generated" / "sdt").resolve()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "ctl.c"
        src.write_text(PROGRAM.format(S=256, arrays=arrays, steps=STEPS))
        exe = Path(tmp) / "ctl"
        subprocess.run([compiler(), "-std=c99", "-O3", "-D_POSIX_C_SOURCE=199309L", f"-I{gen}", str(src),
                        str(gen / "sdt_controller.c"), str(gen / "sdt_dynamics.c"), str(gen / "sdt_casadi.c"), str(gen / "sdt_casadi_cold.c"),
                        "-o", str(exe), "-lm"], check=True)
        for _ in range(5):
            out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
            results.append([float(x) for x in out])
    r = np.array(results)
    med = np.median(r, axis=0)
    text = "\n".join([
        "# Controller step time (SDT, computed torque on)", "",
        f"Machine: {machine()}", "",
        "Reproduce: `python -m benchmarks.controller` (from the repository root)", "",
        f"{STEPS:,} calls of `sdt_controller_step` (PD + eq. (3) feedforward + saturation), each timed with "
        "`clock_gettime`; 5 runs, medians of each statistic over the runs (worst: the largest over the runs).", "",
        "| statistic | step time | target |", "|---|---|---|",
        f"| median | {med[0]:.0f} ns | < 1 us: {'met' if med[0] < 1000 else 'missed'} |",
        f"| 99.9th percentile | {med[1]:.0f} ns | |",
        f"| worst of {5 * STEPS:,} | {r[:, 2].max() / 1000:.1f} us | |",
        f"| the clock pair alone, median / worst | {med[3]:.0f} ns / {r[:, 4].max() / 1000:.1f} us | |", "",
        "The step allocates nothing and its only data-dependent branches are the saturation tests. The worst "
        "cases on this shared 2-core VM come from preemption (the clock pair alone, with nothing between, "
        f"reaches {r[:, 4].max() / 1000:.0f} us); bounding them needs the target machine with an isolated core "
        "and a real-time kernel, which this benchmark does not claim.", ""])
    print(text)
    atomic_write(HERE / "controller_results.md", text)
    print(f"wrote {HERE / 'controller_results.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
