"""The generated derivatives of the dynamics against Pinocchio's, from C and C++ in one run.

    python -m benchmarks.derivatives            # writes benchmarks/derivatives_results.md
    python -m benchmarks.derivatives --quick    # fewer calls and rounds, for a look

On the SDT (committed ``generated/sdt``) and a generic 7-DoF chain
(``benchmarks/chains.py``, seed 1, standard DH, generated into a temporary folder):
the generated C's ``inverse_dynamics_derivatives`` (dID: dtau/dq, dtau/dqd) and
``forward_dynamics_derivatives`` (dFD: dqdd/dq, dqdd/dqd, D^-1), with
``inverse_dynamics`` and ``forward_dynamics`` beside them, called from C
(``harness.build_c_timer``, the binding's flags) twice: as built (the functions with a VEX
clone run it on a processor with AVX, ``sdt_sym.codegen.emit.vex_clones``, and the 7-DoF chain's
dFD, a joint-lane kernel, runs its AVX-512F or VEX code, ``sdt_sym.codegen.joint_lanes``) and with
``SDT_SYM_PORTABLE_SCALAR`` (the portable SSE2 code only, the instruction set of
Pinocchio's wheel), and Pinocchio's C++
``computeRNEADerivatives``, ``computeABADerivatives``, ``rnea`` and ``aba`` on a
model built from the same numbers, over the same 256 seeded states (the forward
dynamics' input torques are the same random vector on both sides), run interleaved
(``harness.run_interleaved``) so machine noise hits all three alike.  Every ratio is ours
/ Pinocchio from this run; the goal column judges the build as it is (what the library
runs on this machine), as Pinocchio's figures are its wheel's as installed, an SSE2 build
that cannot be rebuilt here; the portable ratio stands beside it.  The machine code's size
of each derivative function (``nm -S`` of ``<name>_casadi.c`` compiled at ``-O3``), portable
and clone (for a joint-lane kernel: CasADi's bodies with each of its three kernels), is listed
against the processor's instruction cache.  Before timing, the accuracy of every derivative is
measured against Pinocchio from Python on 20 states (largest error relative to the
largest entry of Pinocchio's matrix; the tests assert 1e-9).
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from sdt_sym import load_dynamics, load_model
from sdt_sym.codegen.emit import render, write_output
from sdt_sym.files import atomic_write
from sdt_sym.runtime.build import C_FLAGS, compiler, dynamics_sources

from .chains import generic_chain_toml
from .harness import build_c_timer, build_pinocchio_cpp, fmt_t, machine, pinocchio_timer, run_interleaved

HERE = Path(__file__).resolve().parent

#: Goals, ours / Pinocchio: (generic 7 DoF, SDT).
TARGETS = {"dID": (0.3, 0.15), "dFD": (0.3, 0.15)}

CPP_DERIVATIVES = pinocchio_timer(r"""
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/aba-derivatives.hpp>
""", r"""  Eigen::MatrixXd dq = Eigen::MatrixXd::Zero(n, n), dv = dq, da = dq, fq = dq, fv = dq, ft = dq;
  volatile double sink = 0;
  for (int rep = 0; rep < repeats; ++rep) {
    double t0 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; computeRNEADerivatives(m, d, q[s], v[s], a[s], dq, dv, da); sink += dq(0, 0); }
    double t1 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; computeABADerivatives(m, d, q[s], v[s], a[s], fq, fv, ft); sink += fq(0, 0); }
    double t2 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; rnea(m, d, q[s], v[s], a[s]); sink += d.tau[0]; }
    double t3 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; aba(m, d, q[s], v[s], a[s]); sink += d.ddq[0]; }
    double t4 = now();
    std::printf("%.6e %.6e %.6e %.6e\n", (t1 - t0) / calls, (t2 - t1) / calls, (t3 - t2) / calls, (t4 - t3) / calls);
  }
  return sink == 12345.678;
}
""")

C_COLUMNS = ("dID", "dFD", "ID", "FD")


def accuracy(gen: Path, model, count: int = 20) -> dict:
    """Largest relative error of each derivative against Pinocchio, from Python."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    import pinocchio as pin

    from references import pinocchio_model

    dyn = load_dynamics(gen, backend="c")
    pm = pinocchio_model(model)
    data = pm.createData()
    rng = np.random.default_rng(3)
    worst: dict[str, float] = {}

    def rel(what, got, ref):
        ref = np.array(ref)
        worst[what] = max(worst.get(what, 0.0), float(np.max(np.abs(got - ref)) / np.max(np.abs(ref))))

    n = model.n
    for _ in range(count):
        q, qd, u = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        dq, dqd = dyn.inverse_dynamics_derivatives(q, qd, u)
        rq, rv, _ = pin.computeRNEADerivatives(pm, data, q, qd, u)
        rel("dtau/dq", dq, rq)
        rel("dtau/dqd", dqd, rv)
        fq, fv, ft = dyn.forward_dynamics_derivatives(q, qd, u)
        aq, av, at = (np.array(x) for x in pin.computeABADerivatives(pm, data, q, qd, u))
        rel("dqdd/dq", fq, aq)
        rel("dqdd/dqd", fv, av)
        rel("dqdd/dtau", ft, np.triu(at) + np.triu(at, 1).T)
    return worst


#: Defined for the portable build: the scalar functions without their VEX clones.
PORTABLE = "-DSDT_SYM_PORTABLE_SCALAR"


def timer(gen: Path, name: str, n: int, tmp: Path, calls: int, repeats: int, portable: bool = False) -> Path:
    a3 = "Q + s * N, QD + s * N, QDD + s * N"
    statements = [f"{name}_inverse_dynamics_derivatives({a3}, out, out + N * N);",
                  f"{name}_forward_dynamics_derivatives({a3}, out, out + N * N, out + 2 * N * N);",
                  f"{name}_inverse_dynamics({a3}, out);", f"{name}_forward_dynamics({a3}, out);"]
    sources = dynamics_sources(gen, name)
    if portable:
        sources = [(p, [PORTABLE]) if not isinstance(p, tuple) else (p[0], [*p[1], PORTABLE]) for p in sources]
    return build_c_timer(tmp, f"{name}_derivatives{'_portable' if portable else ''}", n, statements, sources, [gen],
                         [f"{name}_dynamics.h"], calls=calls, repeats=repeats)


def code_sizes(gen: Path, name: str, tmp: Path) -> dict[str, tuple[int, int | None]]:
    """Bytes of machine code of the two derivative functions in ``<name>_casadi.c`` compiled
    with the contract flags (``-O3``): ``{key: (portable, VEX clone or None)}``, from ``nm -S``
    of CasADi's function behind each entry point (``casadi_fK``, ``casadi_fK_vex``)."""
    text = (gen / f"{name}_casadi.c").read_text()
    obj = tmp / f"{name}_casadi_size.o"
    subprocess.run([compiler() or "cc", *C_FLAGS, "-DSDT_SYM_SCALAR_BATCH", "-c", str(gen / f"{name}_casadi.c"), "-o", str(obj)],
                   check=True)
    sizes: dict[str, int] = {}
    for line in subprocess.run(["nm", "-S", str(obj)], capture_output=True, text=True, check=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4:
            sizes[parts[3].split(".")[0]] = int(parts[1], 16)
    def casadi_code(wrapper: str) -> tuple[int, int | None]:
        m = re.search(rf"^int {wrapper}\(const casadi_real[^{{]*\{{[^}}]*?return (casadi_f\d+)\(", text, re.M)
        inner = m.group(1)
        # CasADi's static function (named through CASADI_PREFIX), or the entry point it was inlined into
        return sizes.get(f"{name}_casadi_{inner[len('casadi_'):]}") or sizes[wrapper], sizes.get(f"{inner}_vex")

    out = {}
    for key in ("inverse_dynamics_derivatives", "forward_dynamics_derivatives"):
        if re.search(rf"^/\* {key}: arg q, qd", text, re.M):
            # the joint-lane kernel (sdt_sym.codegen.joint_lanes): CasADi's bodies and the entry point, with
            # the portable kernel, the VEX one and the AVX-512F one (only one of which runs)
            common = casadi_code(f"{name}_cs_joint_bodies")[0] + sizes[f"{name}_cs_{key}"]
            out[key] = tuple(common + sizes.get(k, 0) for k in ("Joint_lanes", "Joint_lanes_vex", "Joint_lanes_wide"))
        else:
            out[key] = casadi_code(f"{name}_cs_{key}")
    return out


def _size_text(key: str, sz: tuple) -> str:
    if len(sz) == 3:
        return (f"{key} (joint-lane kernel, with CasADi's bodies) {sz[0] / 1024:.1f} KiB portable, {sz[1] / 1024:.1f} "
                f"KiB VEX, {sz[2] / 1024:.1f} KiB AVX-512F")
    return f"{key} {sz[0] / 1024:.1f} KiB portable" + (f", {sz[1] / 1024:.1f} KiB VEX clone" if sz[1] else ", no clone")


def icache() -> str:
    """The L1 instruction cache per core, as the kernel reports it."""
    try:
        return (Path("/sys/devices/system/cpu/cpu0/cache/index1/size").read_text().strip().replace("K", " KiB")
                if Path("/sys/devices/system/cpu/cpu0/cache/index1/type").read_text().strip() == "Instruction"
                else "unknown")
    except OSError:
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.derivatives", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 000 calls a repeat and 3 rounds instead of 100 000 and 7")
    ap.add_argument("--out", type=Path, default=HERE / "derivatives_results.md")
    args = ap.parse_args(argv)
    calls, rounds = (20_000, 3) if args.quick else (100_000, 7)
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        path = tmp / "generic7.toml"
        path.write_text(generic_chain_toml(7, 1, "standard"))
        chain = load_model(path)
        write_output(render(chain), tmp / chain.name)
        cases = [("SDT, 4 DoF", (HERE.parent / "generated" / "sdt").resolve(), load_model("sdt"), 1),
                 (f"generic 7 DoF ({chain.name})", tmp / chain.name, chain, 0)]
        for label, gen, model, t in cases:
            print(f"derivatives: {label}", file=sys.stderr)
            acc = accuracy(gen, model)
            c_exe = timer(gen, model.name, model.n, tmp, calls, 3)
            c_portable = timer(gen, model.name, model.n, tmp, calls, 3, portable=True)
            cpp = build_pinocchio_cpp(model, tmp, calls, 3, source=CPP_DERIVATIVES)
            if cpp is None:
                raise SystemExit("benchmarks.derivatives: Pinocchio's C++ headers or Eigen's are missing")
            ours, portable, pins = run_interleaved([c_exe, c_portable, cpp], rounds)
            form = load_dynamics(gen).manifest["functions"]
            rows.append((label, model, t, acc, dict(zip(C_COLUMNS, ours)), dict(zip(C_COLUMNS, pins)),
                         {k: form[k]["form"] for k in ("inverse_dynamics_derivatives", "forward_dynamics_derivatives")},
                         {k: form[k]["instructions"] for k in ("inverse_dynamics", "inverse_dynamics_derivatives",
                                                               "forward_dynamics", "forward_dynamics_derivatives")},
                         dict(zip(C_COLUMNS, portable)), code_sizes(gen, model.name, tmp)))
    load1 = os.getloadavg()[0]
    cmd = "python -m benchmarks.derivatives" + (" --quick" if args.quick else "")
    lines = ["# Derivatives of the dynamics: generated C against Pinocchio's C++", "",
             f"Machine: {machine()}", "", f"Reproduce: `{cmd}` (from the repository root)", "",
             f"The generated C (called from C, `-O3`) and Pinocchio's C++ (`-O3 -DNDEBUG`) on the same 256 seeded "
             f"states, {rounds} interleaved rounds of 3 repeats of {calls:,} calls; times are medians per call. "
             "dID is `inverse_dynamics_derivatives` against `computeRNEADerivatives` (which also returns "
             "dtau/dqdd = D), dFD is `forward_dynamics_derivatives` against `computeABADerivatives` (which also "
             "returns D^-1, as ours does). ID and FD are the dynamics themselves (`rnea`, `aba`), for scale. "
             f"Load average (1 min) at the start and end: {load0:.1f} and {load1:.1f} on {os.cpu_count()} cores "
             "(the machine was shared: absolute times are inflated; the ratios compare runs seconds apart).", "",
             "Ours twice: as built (**ours**: the functions that have a VEX clone, marked in the header, run it "
             "on this processor, which has AVX, and a joint-lane kernel runs its AVX-512F or VEX code, "
             "`sdt_sym.codegen.joint_lanes`) and with `-DSDT_SYM_PORTABLE_SCALAR` (**portable**: SSE2 code "
             "only, the instruction set of Pinocchio's wheel). The goal column judges **ours**, the library as it "
             "runs here, against Pinocchio's wheel as installed: that is an SSE2 build (its algorithms are "
             "instantiated in the precompiled library, and a harness compiled with `-mavx` breaks its ABI), so an "
             "AVX build of Pinocchio could not be measured; the portable ratio shows the same instruction set on "
             "both sides.", "",
             "## Speed", "",
             "| chain | function | ours | portable | Pinocchio | ours / Pinocchio | portable / Pinocchio | goal "
             "(ours / Pinocchio) | ours / our dynamics |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, model, t, acc, ours, pins, forms, instr, port, _ in rows:
        for k, base in (("dID", "ID"), ("dFD", "FD"), ("ID", None), ("FD", None)):
            goal = f"<= {TARGETS[k][t]}" if k in TARGETS else ""
            met = "" if not goal else (" (met)" if ours[k] / pins[k] <= TARGETS[k][t] else " (not met)")
            lines.append(f"| {label} | {k} | {fmt_t(ours[k])} | {fmt_t(port[k])} | {fmt_t(pins[k])} | "
                         f"{ours[k] / pins[k]:.3f} | {port[k] / pins[k]:.3f} | {goal}{met} | "
                         + (f"{ours[k] / ours[base]:.2f} |" if base else " |"))
    lines += ["", "Pinocchio's own cost of its derivatives against its dynamics in the same run: " +
              "; ".join(f"{label}: computeRNEADerivatives / rnea {pins['dID'] / pins['ID']:.2f}, "
                        f"computeABADerivatives / aba {pins['dFD'] / pins['FD']:.2f}"
                        for label, _, _, _, _, pins, _, _, _, _ in rows) + ".", "",
              "Forms (manifest `functions.<key>.form`) and CasADi instruction counts: " +
              "; ".join(f"{label}: dID {forms['inverse_dynamics_derivatives']} ({instr['inverse_dynamics_derivatives']} "
                        f"against {instr['inverse_dynamics']} for ID), dFD {forms['forward_dynamics_derivatives']} "
                        f"({instr['forward_dynamics_derivatives']} against {instr['forward_dynamics']} for FD)"
                        for label, _, _, _, _, _, forms, instr, _, _ in rows) + ".", "",
              f"Machine code of the derivative functions (`nm -S`, `-O3`, GCC) against this processor's L1 "
              f"instruction cache of {icache()} per core; a function whose code is larger is fetched again from "
              "the second-level cache at every call: " +
              "; ".join(f"{label}: " + ", ".join(
                  _size_text(k, sz) for k, sz in (("dID", sizes["inverse_dynamics_derivatives"]),
                                                  ("dFD", sizes["forward_dynamics_derivatives"])))
                        for label, *_, sizes in rows) + ".", "",
              "## Accuracy against Pinocchio", "",
              "Largest |ours - Pinocchio| / max |Pinocchio| over 20 seeded states, from Python "
              "(q uniform in [-pi, pi], qd in [-2, 2], qdd and tau in [-5, 5]).", "",
              "| chain | dtau/dq | dtau/dqd | dqdd/dq | dqdd/dqd | dqdd/dtau |", "|---|---|---|---|---|---|"]
    for label, _, _, acc, *_ in rows:
        lines.append(f"| {label} | " + " | ".join(f"{acc[k]:.1e}" for k in
                                                 ("dtau/dq", "dtau/dqd", "dqdd/dq", "dqdd/dqd", "dqdd/dtau")) + " |")
    lines.append("")
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
