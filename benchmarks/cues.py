"""Pilot cues and time stretching along the bundled typical motion: medians and ratios.

    python -m benchmarks.cues            # writes benchmarks/cues_results.md

Per scenario of the `typical` motion on the SDT: the time of ``pilot_cues`` per sample
against the generated inverse dynamics over the same samples (batch), and the time of
``stretch_until_feasible`` (planning included) against one plan of the motion.
Medians of interleaved repeats; benchmarks are not tests.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

from sdt_sym import load_dynamics, load_model
from sdt_sym.control.cues import pilot_cues
from sdt_sym.control.feasibility import program_planner, stretch_until_feasible
from sdt_sym.model.motion import load_motion

from .harness import fmt_t, machine

HERE = Path(__file__).resolve().parent


def _median(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    repeats = 5
    model, dyn = load_model("sdt"), load_dynamics("sdt")
    prog = load_motion("typical", model.joint_names)
    rows = []
    for scenario in ("nominal", "vel_x20", "acc_x50"):
        plan = program_planner(prog, model.joint_names, scenario)
        traj = plan({})
        K = len(traj.t)
        cues = _median(lambda: pilot_cues(model, dyn, traj), repeats) / K
        inv = _median(lambda: dyn.inverse_dynamics(traj.q, traj.qd, traj.qdd), repeats) / K
        one = _median(lambda: plan({}), repeats)
        res = stretch_until_feasible(plan, model, dyn, "typical.toml")
        stretch = _median(lambda: stretch_until_feasible(plan, model, dyn, "typical.toml"), repeats)
        rows.append(f"| {scenario} | {K} | {fmt_t(cues)} | {fmt_t(inv)} | {cues / inv:.1f} | {len(res.stretch)} "
                    f"| {res.plans} | {fmt_t(stretch)} | {fmt_t(one)} | {stretch / one:.2f} |")
        print(rows[-1], file=sys.stderr)
    text = "\n".join(["# Pilot cues and time stretching", "", f"Machine: {machine()}", "",
                      "Reproduce: `python -m benchmarks.cues` (from the repository root). Medians of "
                      f"{repeats} repeats.", "",
                      "| scenario | samples | cues per sample | inverse dynamics per sample (batch) | ratio "
                      "| stretched segments | plans | stretch until feasible | one plan | ratio |",
                      "|---|---|---|---|---|---|---|---|---|---|", *rows]) + "\n"
    print(text)
    from sdt_sym.files import atomic_write

    atomic_write(HERE / "cues_results.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
