"""Optimal and receding-horizon (MPC) cueing against the classical washout, per bundled flight.

    python -m benchmarks.cueing              # writes benchmarks/cueing_results.md

Per bundled flight (``sdt_sym/flights``), in one run: the classical washout
(:func:`sdt_sym.control.cueing.washout`), the offline optimum (:func:`sdt_sym.control.optimal_cueing.optimal_cue`)
and MPC (:func:`~sdt_sym.control.optimal_cueing.mpc_cue`) with their defaults, each scored the same way:
``cueing.score`` of the perception model on the flight's cues against the SDT's along the 1 ms
trajectory (``pilot_cues``, ``perceive``), reduced to one number by
:func:`~sdt_sym.control.optimal_cueing.perception_error` (the cost's default weights, in just-noticeable
differences); the ratios to the washout's on the same flight.  Every trajectory is checked against every
limit and rating (``cueing.check_trajectory``) and run through the nonlinear closed loop with saturation
(``cueing.closed_loop``).  Times: the offline solve (set-up of the NLP and its derivatives, and IPOPT)
and each MPC step's solve, wall clock; the machine is shared, so the figures are those of a loaded
machine (the load average is printed).
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from sdt_sym import load_model
from sdt_sym.control.cueing import check_trajectory, closed_loop, flight_perception, score, sdt_perception, washout
from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.optimal_cueing import CueOptions, mpc_cue, optimal_cue, perception_error
from sdt_sym.model.flight import bundled_flights, load_flight

from .harness import machine

HERE = Path(__file__).resolve().parent
GOAL_OPTIMAL, GOAL_MPC = 0.5, 0.7


def evaluate(model, dyn, flight, res):
    sc = score(flight_perception(flight), sdt_perception(model, dyn, res.traj))
    violations = check_trajectory(model, dyn, res.traj)
    loop = closed_loop(model, dyn, res.traj)
    return perception_error(sc), sc, violations, loop


def main(argv=None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or bundled_flights()
    model = load_model("sdt")
    dyn = dynamics_for(model)
    opt = CueOptions()
    no_prerun = dataclasses.replace(opt, prerun=0.0)
    rows, channel_rows, timing, checks = [], [], [], []
    load0 = os.getloadavg()
    for name in names:
        flight = load_flight(name)
        out = {}
        for method in ("washout", "optimal", "mpc", "mpc_rest"):
            t0 = time.perf_counter()
            res = {"washout": lambda: washout(model, dyn, flight), "optimal": lambda: optimal_cue(model, dyn, flight, opt),
                   "mpc": lambda: mpc_cue(model, dyn, flight, opt),
                   "mpc_rest": lambda: mpc_cue(model, dyn, flight, no_prerun)}[method]()
            wall = time.perf_counter() - t0
            err, sc, violations, loop = evaluate(model, dyn, flight, res)
            out[method] = (res, err, sc, wall)
            checks.append(f"| {name} | {method} | {res.traj.t[0]:.1f} | {res.traj.t[-1]:.1f} | {len(violations)} | "
                          f"{loop.status} | "
                          f"{'yes' if loop.saturated else 'no'} | "
                          + ", ".join("n/a" if m is None else f"{100 * m:.1f}" for m in loop.torque_margin) + " |")
            print(checks[-1], file=sys.stderr, flush=True)
            channel_rows.append(f"| {name} | {method} | " + " | ".join(f"{c.rms:.3g}" for c in sc.channels)
                                + f" | {err:.3g} |")
        ew = out["washout"][1]
        ro, rm, rr = out["optimal"][1] / ew, out["mpc"][1] / ew, out["mpc_rest"][1] / ew
        rows.append(f"| {name} | {flight.duration:.0f} | {ew:.3g} | {out['optimal'][1]:.3g} | {ro:.3f} "
                    f"{'yes' if ro <= GOAL_OPTIMAL else 'NO'} | {out['mpc'][1]:.3g} | {rm:.3f} "
                    f"{'yes' if rm <= GOAL_MPC else 'NO'} | {out['mpc_rest'][1]:.3g} | {rr:.3f} |")
        print(rows[-1], file=sys.stderr, flush=True)
        so, sm = out["optimal"][0].stats, out["mpc"][0].stats
        steps, cpu = sm["step_seconds"], sm["step_cpu_seconds"]
        timing.append(f"| {name} | {flight.duration:.0f} | {so['nodes']} ({so['prerun_nodes']}) | "
                      f"{so['build_seconds']:.2f} | {so['solve_seconds']:.2f} | "
                      f"{so['iterations']} | {out['optimal'][3]:.1f} | {len(steps)} | {1e3 * np.median(steps):.1f} | "
                      f"{1e3 * np.percentile(steps, 99):.1f} | {1e3 * steps.max():.1f} | {1e3 * np.median(cpu):.1f} | "
                      f"{1e3 * np.percentile(cpu, 99):.1f} | {1e3 * sm['period']:.0f} | "
                      f"{'yes' if np.percentile(steps, 99) < sm['period'] else 'NO'} | {np.median(sm['iterations']):.0f} / "
                      f"{sm['iterations'].max()} | {sm['fallbacks']} | {sm.get('prerun_seconds', 0.0):.1f} | "
                      f"{out['mpc'][3]:.1f} |")
        print(timing[-1], file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    channels = ["perceived roll rate [deg/s]", "perceived pitch rate [deg/s]", "perceived yaw rate [deg/s]",
                "perceived roll [deg]", "perceived pitch [deg]", "Gx [g]", "Gy [g]", "Gz [g]"]
    w = opt.weights
    lines = [
        "# Optimal and MPC cueing against the classical washout", "",
        f"Machine: {machine()}. Load average (1, 5, 15 min) {', '.join(f'{x:.2f}' for x in load0)} at the start, "
        f"{', '.join(f'{x:.2f}' for x in load1)} at the end: the machine (2 cores) was shared with other work, so "
        "the times are those of a loaded machine; the ratios come from one run.", "",
        "Written by `python -m benchmarks.cueing`. Every method with its defaults (`WashoutParameters()`, "
        f"`CueOptions()`: step {opt.step:g} s, margin {opt.margin:g}, lock margin {math.degrees(opt.lock_margin):g} deg, "
        f"start {opt.start} (the offline set-up, solve and iterations below are the sums over its solves); "
        f"MPC at {1 / opt.period:g} Hz over {opt.horizon:g} s, steps of {opt.mpc_step:g} s after the first period, "
        f"at most {opt.mpc_max_iter} IPOPT iterations a step, tolerance {opt.mpc_tol:g}; run-out {opt.runout:g} s; "
        f"pre-run {opt.prerun:g} s at {opt.prerun_step:g} s from the boarding pose at rest, weight "
        f"{opt.weights.prerun:g}: the optimal plan and MPC, which starts from the offline optimum's pre-run; "
        "'MPC, no pre-run' is MPC with `prerun = 0`, its first solve at rest at angles it picks; the classical "
        "washout has none: it starts at rest at the flight's initial tilt with its filters as if that had held "
        "for ever, the adapted state a pre-run would aim for).", "",
        "The scores are over the flight only (its samples, t from 0), the SDT's perception running from the "
        "trajectory's first sample (the pre-run's start).", "",
        "## Perception error", "",
        "`perception_error`: sqrt(sum over the perceived roll, pitch and yaw rates of (RMS / 2 deg/s)^2 + sum "
        "over the perceived roll and pitch of the vertical of (RMS / 1.66 deg)^2 + "
        f"{w.force:g} x sum over Gx, Gy, Gz of (RMS / {w.force_scale:g} g)^2), the RMS being `cueing.score`'s "
        "(SDT minus flight over the flight's time, head frame H; the perception model of docs/perception.md "
        "on both). Goal: optimal at most 0.5 of the washout's, MPC at most 0.7.", "",
        "| flight | duration [s] | washout | optimal | optimal / washout (goal <= 0.5) | MPC | MPC / washout "
        "(goal <= 0.7) | MPC, no pre-run | its / washout |", "|---|---|---|---|---|---|---|---|---|", *rows, "",
        "Per channel, the RMS of SDT minus flight:", "",
        "| flight | method | " + " | ".join(channels) + " | perception error |",
        "|---|---|" + "---|" * (len(channels) + 1), *channel_rows, "",
        "## Solve times", "",
        "Offline: set-up (the NLP over mapped SX functions of the generated ones, with CasADi's derivatives) and "
        "IPOPT's solve, s; wall: the whole call including the 1 ms sampling. MPC (its NLP expanded to SX): each "
        "control period's IPOPT solve, ms, wall clock (the real-time criterion) and the process's CPU time (what "
        "the step costs on a core of its own; the machine was shared), against the control period; iterations "
        "median / max; fallbacks: periods whose solve gave no usable plan (the previous plan's next period "
        "applied).", "",
        "| flight | duration [s] | offline nodes (pre-run's) | offline set-up [s] | offline solve [s] | iterations | "
        "offline wall [s] | MPC steps "
        "| median [ms] | p99 [ms] | max [ms] | CPU median [ms] | CPU p99 [ms] | period [ms] | p99 < period | iterations "
        "| fallbacks | MPC pre-run plan [s] | MPC wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|", *timing, "",
        "## Limits and the closed loop", "",
        "Every trajectory (1 ms, the pre-run and the run-out to rest included: start and end times) against every "
        "limit and rating "
        "(`check_limits`: joint speed and acceleration, motor speed and torque of eq. (2)), and the nonlinear "
        "closed loop (generated PD with the inverse-dynamics feedforward, saturation at the rated torques, the "
        "cabin scenario's load error), its status after a hold and whether any period saturated; torque margin "
        "1 - peak / rating per joint (planetary, yaw, roll, pitch), %.", "",
        "| flight | method | start [s] | end [s] | limits exceeded | closed loop | saturated | torque margin [%] |",
        "|---|---|---|---|---|---|---|---|", *checks, ""]
    if list(names) == bundled_flights():
        (HERE / "cueing_results.md").write_text("\n".join(lines))
    else:
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
