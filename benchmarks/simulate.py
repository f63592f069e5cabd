"""Speed of the compiled closed-loop engine against real time and the Python reference.

    python -m benchmarks.simulate          # writes benchmarks/simulate_results.md

The whole typical motion (62.9 s at 1 kHz) on the nonlinear plant (the generated
controller, discrete, saturating; the generated drive-train plant; one RK4 step per
period), PD and computed torque, and the paper's LTI runs: each the median of 9 runs,
as a multiple of real time.  The baseline is ``simulate_nonlinear_reference`` (the
tests' oracle, ``tests/oracle.py``), the same closed loop as a plain numpy loop,
timed over the first 3 s and scaled per period; its ratio to the engine is taken in
the same run.  The masses-x1.1 run drives the model's parametric plant
(:mod:`sdt_sym.control.sweep_plant`) with its parameters scaled.
"""
from __future__ import annotations

import dataclasses
import statistics
import sys
import time
from pathlib import Path

from sdt_sym import load_dynamics, load_model
from sdt_sym.control.sweep_plant import parametric_plant
from sdt_sym.control.tuning import tune
from sdt_sym.files import atomic_write
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.runtime.engine import Feedforward, Plant, SimOptions, engine_for

from .__main__ import machine

HERE = Path(__file__).resolve().parent
REPEATS = 9
sys.path.insert(0, str(HERE.parent / "tests"))
from oracle import ControllerConfig, simulate_nonlinear_reference  # noqa: E402  (the tests' numpy oracle)


def main() -> int:
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    jmax = tuple(r.jeff_max for r in rows)
    eng = engine_for(dyn)
    periods = len(traj.t) - 1
    heavy, params = parametric_plant(m)
    heavy.set_parameters(1.1 * params)
    nl = SimOptions(plant=Plant.NONLINEAR, continuous=False, saturation=True)
    lti = SimOptions(plant=Plant.LTI, jeff=jmax)
    cases = [
        ("nonlinear, PD", Feedforward.NONE, nl),
        ("nonlinear, CTC (T^_L)", Feedforward.LOAD_TORQUE, nl),
        ("nonlinear, CTC, masses x1.1, A = 0.125", Feedforward.LOAD_TORQUE,
         dataclasses.replace(nl, amplitude=0.125, omega_d=100.0, plant_model=heavy)),
        ("nonlinear, PD, 2^20-count encoders", Feedforward.NONE, dataclasses.replace(nl, counts_per_rev=2.0**20)),
        ("LTI (paper), PD", Feedforward.NONE, lti),
        ("LTI (paper), CTC, A = 0.05", Feedforward.LOAD_TORQUE, dataclasses.replace(lti, amplitude=0.05, omega_d=100.0)),
    ]
    K = 3001
    short = dataclasses.replace(traj, t=traj.t[:K], q=traj.q[:K], qd=traj.qd[:K], qdd=traj.qdd[:K])
    ref_times = []
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_nonlinear_reference(dyn, short, ControllerConfig.for_model(m, kp, kd, 1))
        ref_times.append((time.perf_counter() - t0) / (K - 1))
    ref_per_period = statistics.median(ref_times)
    lines = ["# Closed-loop engine", "", f"Machine: {machine()}", "",
             f"Motion `typical`, {traj.duration:.1f} s at {1000 * traj.period:g} ms ({periods} periods), one RK4 "
             f"step per period; medians of {REPEATS} runs. Command: `python -m benchmarks.simulate`.", "",
             "| run | wall time [ms] | x real time | x faster than the numpy reference |", "|---|---|---|---|"]
    for label, ff, opt in cases:
        times = [eng.run(traj, kp, kd, ff, opt).seconds for _ in range(REPEATS)]
        med = statistics.median(times)
        speedup = ref_per_period * periods / med
        lines.append(f"| {label} | {1e3 * med:.1f} | {traj.duration / med:.0f} | {speedup:.0f} |")
        print(lines[-1], flush=True)
    lines += ["", f"The numpy reference (`simulate_nonlinear_reference`, CTC) takes {1e6 * ref_per_period:.0f} us "
              f"a period (median of 3 runs over the first 3 s): {traj.duration / (ref_per_period * periods):.2f}x "
              f"real time.", ""]
    atomic_write(HERE / "simulate_results.md", "\n".join(lines))
    print(f"wrote {HERE / 'simulate_results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
