"""What the generated C's argument checks cost: inverse and forward dynamics with and without them.

    python -m benchmarks.c_checks              # writes benchmarks/c_checks_results.md
    python -m benchmarks.c_checks --quick      # fewer runs, for a look

Each public function of ``<name>_dynamics.c`` checks its pointers, the finiteness of
its inputs and, for forward dynamics, the ``L D L^T`` pivots before it returns;
``<name>_<function>_unchecked`` is the same computation without them
(``<name>_dynamics.h``).  One executable, built with the generator's flags (``-O3``,
the Coriolis file at ``-O1``), times both in turn: each repeat runs a loop of
``CALLS`` calls over 1000 seeded random states through the checked function, then
the same loop through the unchecked one (forward dynamics on the torques of those
states, so the accelerations are realistic), so both see the same machine within
milliseconds.  Figures are medians over every repeat of every run; the ratio is
checked / unchecked, the median of the ratios of each repeat, so the machine's
drift cancels.  On the SDT and a generic 7-DoF chain (``benchmarks/chains.py``,
seed 1, standard DH).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime.build import C_FLAGS, compile_c, dynamics_sources
from sdt_sym.codegen.emit import render, write_output
from sdt_sym.files import atomic_write

from .__main__ import machine
from .chains import generic_chain_toml
from .harness import _c_array

HERE = Path(__file__).resolve().parent
STATES = 1000
FUNCTIONS = ("inverse_dynamics", "forward_dynamics")

PROGRAM = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{name}_dynamics.h"
#define N {NAME}_DOF
#define S {S}
{arrays}
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}
#define LOOP(call) do {{ for (c = 0; c < calls; ++c) {{ const int s = (int)(c % S); rc |= call; sink += out[0]; }} }} while (0)
int main(int argc, char **argv) {{
  long calls, c;
  int repeats, r, rc = 0;
  double out[N];
  volatile double sink = 0;
  if (argc != 3) return 2;
  calls = atol(argv[1]);
  repeats = atoi(argv[2]);
  for (r = 0; r < repeats; ++r) {{
    double t[5];
    t[0] = now();
    LOOP({name}_inverse_dynamics(Q + s * N, QD + s * N, QDD + s * N, out));
    t[1] = now();
    LOOP({name}_inverse_dynamics_unchecked(Q + s * N, QD + s * N, QDD + s * N, out));
    t[2] = now();
    LOOP({name}_forward_dynamics(Q + s * N, QD + s * N, TAU + s * N, out));
    t[3] = now();
    LOOP({name}_forward_dynamics_unchecked(Q + s * N, QD + s * N, TAU + s * N, out));
    t[4] = now();
    printf("%.6e %.6e %.6e %.6e\n", (t[1] - t[0]) / calls, (t[2] - t[1]) / calls, (t[3] - t[2]) / calls,
           (t[4] - t[3]) / calls);
  }}
  return rc != 0 || sink == 12345.678;
}}
"""


def generic_chain(tmp: Path):
    path = tmp / "generic7.toml"
    path.write_text(generic_chain_toml(7, 1, "standard"))
    return load_model(path)


def build(gen: Path, name: str, n: int, tmp: Path) -> Path:
    """The timing executable, on seeded random states."""
    rng = np.random.default_rng(20261214)
    q, qd, qdd = (rng.uniform(-1, 1, (STATES, n)) for _ in range(3))
    tau = load_dynamics(gen).inverse_dynamics(q, qd, qdd)
    arrays = (_c_array("Q", q) + _c_array("QD", qd) + _c_array("QDD", qdd) + _c_array("TAU", tau))
    src = tmp / f"{name}_bench.c"
    src.write_text(PROGRAM.format(name=name, NAME=name.upper(), S=STATES, arrays=arrays))
    flags = C_FLAGS + ["-D_POSIX_C_SOURCE=199309L", f"-I{gen}"]
    return compile_c([src, *dynamics_sources(gen, name)], tmp / f"{name}_bench", flags=flags)


def measure(exe: Path, runs: int, calls: int, repeats: int) -> dict:
    rows = []
    for _ in range(runs):
        out = subprocess.run([str(exe), str(calls), str(repeats)], capture_output=True, text=True, check=True)
        rows += [[float(x) for x in line.split()] for line in out.stdout.splitlines()]
    a = np.array(rows)
    res = {}
    for i, f in enumerate(FUNCTIONS):
        checked, unchecked = a[:, 2 * i], a[:, 2 * i + 1]
        r = checked / unchecked
        res[f] = {"checked": float(np.median(checked)), "unchecked": float(np.median(unchecked)),
                  "ratio": float(np.median(r)), "q1": float(np.percentile(r, 25)), "q3": float(np.percentile(r, 75))}
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.c_checks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 runs of 5 repeats instead of 7 of 15")
    ap.add_argument("--out", type=Path, default=HERE / "c_checks_results.md")
    args = ap.parse_args(argv)
    runs, calls, repeats = (3, 50_000, 5) if args.quick else (7, 100_000, 15)
    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        chain = generic_chain(tmp)
        chain_gen = tmp / chain.name
        write_output(render(chain), chain_gen)
        for label, gen, model in (("SDT, 4 DoF", (HERE.parent / "generated" / "sdt").resolve(), load_model("sdt")),
                                  (f"generic 7 DoF ({chain.name})", chain_gen, chain)):
            print(f"c_checks: {label}", file=sys.stderr)
            res = measure(build(gen, model.name, model.n, tmp), runs, calls, repeats)
            rows.append((label, res))
    load1 = os.getloadavg()[0]
    cmd = "python -m benchmarks.c_checks" + (" --quick" if args.quick else "")
    lines = ["# Cost of the generated C's argument checks", "",
             f"Machine: {machine()}", "", f"Reproduce: `{cmd}` (from the repository root)", "",
             f"{runs} runs of one executable; each run times {repeats} repeats, each repeat a loop of {calls:,} "
             f"calls over {STATES} random states through the checked function and then through "
             "`<function>_unchecked`. Times are medians per call over every repeat; the ratio is the median over "
             "repeats of checked / unchecked within the repeat, with its quartiles beside it. "
             f"Load average (1 min) at the start and end: {load0:.1f} and {load1:.1f} on {os.cpu_count()} cores; "
             "other work on the machine inflates the absolute times and widens the quartiles, while the ratio "
             "compares loops run milliseconds apart.", "",
             "| chain | function | checked | unchecked | ratio (quartiles) |", "|---|---|---|---|---|"]
    for label, res in rows:
        for f in FUNCTIONS:
            r = res[f]
            lines.append(f"| {label} | {f} | {r['checked'] * 1e9:.1f} ns | {r['unchecked'] * 1e9:.1f} ns | "
                         f"{r['ratio']:.3f} ({r['q1']:.3f} - {r['q3']:.3f}) |")
    worst = max(res[f]["ratio"] for _, res in rows for f in FUNCTIONS)
    lines += ["", "What the checks are: a NULL test per pointer, a finiteness test per input element "
              "(branch-free on the exponent bits, vectorised), and for forward dynamics a sign test per L D L^T pivot, "
              "which the CasADi function returns beside the accelerations. The NaN fill runs only on failure.",
              "", f"Largest median ratio: {worst:.3f}" + (" (over 1.05)." if worst > 1.05 else " (within 5 %)."), ""]
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
