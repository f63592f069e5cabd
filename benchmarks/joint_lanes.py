"""Where the joint-lane kernel pays: the forward dynamics' derivatives both ways, from C, chain by chain.

    python -m benchmarks.joint_lanes            # writes benchmarks/joint_lanes_results.md
    python -m benchmarks.joint_lanes --quick    # fewer calls and rounds, for a look

For generic chains of 3 to 8 joints (``benchmarks/chains.py``, seed 1, standard DH) and the SDT, the
generated ``forward_dynamics_derivatives`` and ``motor_forward_dynamics_derivatives`` are rendered
twice, as CasADi's straight-line code (``render(..., kernel_instructions=10**9)``) and as the
joint-lane kernel (``kernel_instructions=0``; ``sdt_sym.codegen.joint_lanes``), each called from C
as built (``harness.build_c_timer``, the binding's flags) on the same 256 seeded states, the two
executables run interleaved (``harness.run_interleaved``), medians.  The straight-line form's
CasADi instruction count is beside each row: ``joint_lanes.KERNEL_INSTRUCTIONS``, the count from
which ``render`` takes the kernel, is read off this table.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from sdt_sym import load_model
from sdt_sym.codegen.emit import render, write_output
from sdt_sym.codegen.joint_lanes import KERNEL_INSTRUCTIONS
from sdt_sym.files import atomic_write
from sdt_sym.runtime.build import dynamics_sources

from .chains import generic_chain_toml
from .harness import build_c_timer, fmt_t, machine, run_interleaved

HERE = Path(__file__).resolve().parent
KEYS = ("forward_dynamics_derivatives", "motor_forward_dynamics_derivatives")
FORMS = {"straight-line": 10 ** 9, "kernel": 0}


def _timer(gen: Path, name: str, n: int, tmp: Path, tag: str, calls: int) -> Path:
    a3 = "Q + s * N, QD + s * N, QDD + s * N"
    statements = [f"{name}_{key}({a3}, out, out + N * N, out + 2 * N * N);" for key in KEYS]
    return build_c_timer(tmp, f"{name}_{tag}", n, statements, dynamics_sources(gen, name), [gen],
                         [f"{name}_dynamics.h"], calls=calls, repeats=3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.joint_lanes", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 000 calls a repeat and 3 rounds instead of 100 000 and 7")
    ap.add_argument("--out", type=Path, default=HERE / "joint_lanes_results.md")
    args = ap.parse_args(argv)
    calls, rounds = (20_000, 3) if args.quick else (100_000, 7)
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        models = [load_model("sdt")]
        for n in range(3, 9):
            path = tmp / f"generic{n}.toml"
            path.write_text(generic_chain_toml(n, 1, "standard"))
            models.append(load_model(path))
        for model in models:
            print(f"joint lanes: {model.name}", file=sys.stderr)
            exes, counts = [], None
            for tag, threshold in FORMS.items():
                gen = tmp / tag / model.name
                write_output(render(model, kernel_instructions=threshold), gen)
                manifest = json.loads((gen / "manifest.json").read_text())
                counts = [manifest["functions"][k]["instructions"] for k in KEYS]
                exes.append(_timer(gen, model.name, model.n, tmp, tag.replace("-", "_"), calls))
            straight, kernel = run_interleaved(exes, rounds)
            rows.append((model, counts, straight, kernel))
    load1 = os.getloadavg()[0]
    cmd = "python -m benchmarks.joint_lanes" + (" --quick" if args.quick else "")
    lines = ["# The joint-lane kernel against CasADi's straight-line code, chain by chain", "",
             f"Machine: {machine()}", "", f"Reproduce: `{cmd}` (from the repository root)", "",
             f"Both forms of the forward dynamics' derivatives called from C as built, the same 256 seeded "
             f"states, {rounds} interleaved rounds of 3 repeats of {calls:,} calls, medians per call. Load "
             f"average (1 min) at the start and end: {load0:.1f} and {load1:.1f} on {os.cpu_count()} cores. "
             f"`render` takes the kernel from {KERNEL_INSTRUCTIONS} straight-line instructions "
             "(`sdt_sym.codegen.joint_lanes.KERNEL_INSTRUCTIONS`).", "",
             "| chain | joints | function | straight-line instructions | straight-line | kernel | kernel / straight-line | rendered as |",
             "|---|---|---|---|---|---|---|---|"]
    for model, counts, straight, kernel in rows:
        for k, key in enumerate(KEYS):
            taken = "kernel" if counts[k] >= KERNEL_INSTRUCTIONS else "straight-line"
            lines.append(f"| {model.name} | {model.n} | {key} | {counts[k]} | {fmt_t(straight[k])} | "
                         f"{fmt_t(kernel[k])} | {kernel[k] / straight[k]:.2f} | {taken} |")
    lines.append("")
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
