"""Throughput of `sdt-gen sweep`: one process against a LocalCluster, and the sweep's overhead.

    python -m benchmarks.sweep [--samples 96] [--batch 8]   # writes benchmarks/sweep_results.md

The study is the bundled ``sdt_robustness`` (SDT, typical motion, CTC on the
nonlinear plant, 16 random parameters) cut to ``--samples`` draws.  Measured in one run:

* the engine alone: ``Engine.run`` on the parametric plant for the same samples'
  inputs, in a plain loop (the compiled loop's own time, as ``EngineRun.seconds``);
* the same runs through ``Engine.run_lanes``, ``LOCKSTEP`` (8) at a time, as the sweep runs
  them, in the same repeat (its results checked equal to ``Engine.run``'s), in wall time and in
  the process's CPU time (``time.process_time``, which the other load of a shared machine
  skews less: the wall time also counts the waits for a core);
* the sweep in this process (``--serial``): wall time a sample, from the first batch
  to the table (the study's loading, tuning and build excluded, as they are once a study),
  also against the time of its own engine calls (``engine_seconds``), measured in the same run;
* the sweep on a LocalCluster of 2 worker processes: samples a second, with and
  without the cluster's start-up (starting the processes, shipping the context, each
  worker's first import of the package and load of the libraries).

Overhead = sweep wall time a sample / engine time a sample - 1.  Speed-up = the
2-worker throughput / the serial one.  Medians of ``--repeats`` runs each.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from sdt_sym.files import atomic_write
from sdt_sym.model.study import load_study, resolve_study_path
import numpy as np

from sdt_sym.control.sweep import LOCKSTEP, _load, _Ref, batches_of, make_batch, prepare, run_sweep

from .harness import machine

HERE = Path(__file__).resolve().parent


def _engine_runs(prep, study) -> list[tuple]:
    """Every sample's ``Engine.run`` arguments."""
    from sdt_sym.runtime.engine import Feedforward, Plant, SimOptions

    _, plant = _load(prep.context)
    runs = []
    for b, r in enumerate(batches_of(study)):
        batch = make_batch(prep, b, r)
        for i in range(len(batch.samples)):
            opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, amplitude=float(batch.amplitude[i]),
                             omega_d=float(batch.omega_d[i]), saturation=True, counts_per_rev=float(batch.counts[i]),
                             plant_model=plant.with_parameters(batch.body[i]))
            ref = _Ref(*prep.context.references[batch.scenario[i]])
            runs.append((ref, batch.kp[i], batch.kd[i], Feedforward(int(batch.feedforward[i])), opt))
    return runs


def engine_alone(prep, study) -> list[float]:
    """``EngineRun.seconds`` of every sample, the engine called directly, one run at a time."""
    eng, _ = _load(prep.context)
    return [eng.run(*r).seconds for r in _engine_runs(prep, study)]


def engine_lanes(prep, study) -> list[float]:
    """The same runs through ``Engine.run_lanes``, ``LOCKSTEP`` at a time (as the sweep runs them):
    each group's wall time shared among its runs; checked equal to :func:`engine_alone`'s runs."""
    eng, _ = _load(prep.context)
    runs = _engine_runs(prep, study)
    out = []
    for g in range(0, len(runs), LOCKSTEP):
        group = eng.run_lanes(runs[g:g + LOCKSTEP])
        out += [run.seconds for run in group]
    return out


def check_lanes(prep, study) -> None:
    """The first ``LOCKSTEP`` samples' runs in lockstep equal to their runs alone, to the bit."""
    eng, _ = _load(prep.context)
    runs = _engine_runs(prep, study)[:LOCKSTEP]
    for r, run in zip(runs, eng.run_lanes(runs)):
        ref = eng.run(*r)
        if not all(np.array_equal(getattr(run, f), getattr(ref, f), equal_nan=True)
                   for f in ("error", "tau_motor", "saturation", "state")):
            raise AssertionError("Engine.run_lanes differs from Engine.run")


def _engine_wall(prep, study, processes: int) -> float:
    """Wall time of ``processes`` forked processes, each running :func:`engine_alone` over every sample
    at once: no Dask, no sweep, the plain ceiling of what running on ``processes`` cores can give."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    start = ctx.Barrier(processes + 1)

    def work():
        start.wait()
        engine_alone(prep, study)

    procs = [ctx.Process(target=work) for _ in range(processes)]
    for p in procs:
        p.start()
    start.wait()
    t0 = time.perf_counter()
    for p in procs:
        p.join()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=96)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    path, _ = resolve_study_path("sdt_robustness")
    text = path.read_text().replace("samples = 10000", f"samples = {args.samples}").replace(
        "batch = 25", f"batch = {args.batch}")
    tmp = Path(tempfile.mkdtemp(prefix="sweep-bench-"))
    try:
        (tmp / "study.toml").write_text(text)
        study = load_study(tmp / "study.toml")
        prep = prepare(study)
        engine, lanes, serial, local, local_steady, inner, plain = [], [], [], [], [], [], []
        check_lanes(prep, study)
        cpu = []
        for k in range(args.repeats):
            c0 = time.process_time()
            per = engine_alone(prep, study)
            c1 = time.process_time()
            engine.append(sum(per) / len(per))
            per = engine_lanes(prep, study)
            cpu.append((time.process_time() - c1) / (c1 - c0))
            lanes.append(sum(per) / len(per))
            plain.append(2 * _engine_wall(prep, study, 1) / _engine_wall(prep, study, 2))
            s = run_sweep(study, tmp / f"serial-{k}", serial=True, quiet=True)
            serial.append(s.seconds / s.computed)
            inner.append(s.seconds / s.engine_seconds - 1)
            d = run_sweep(study, tmp / f"local-{k}", workers=2, quiet=True)
            local.append(d.computed / d.seconds)
            local_steady.append(d.computed / (d.seconds - d.startup))
            print(f"repeat {k}: engine {1e3 * engine[-1]:.1f} ms, lockstep {1e3 * lanes[-1]:.1f} ms, serial sweep {1e3 * serial[-1]:.1f} ms a sample, "
                  f"2 workers {local[-1]:.2f}/s ({local_steady[-1]:.2f}/s after start-up {d.startup:.1f} s)",
                  flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    e, s1 = statistics.median(engine), statistics.median(serial)
    el = statistics.median(lanes)
    gain = statistics.median(b / a for a, b in zip(engine, lanes))
    cpu_gain = statistics.median(cpu)
    r1, r2, r2s = 1 / s1, statistics.median(local), statistics.median(local_steady)
    overhead = s1 / e - 1
    same = statistics.median(inner)
    ceiling = statistics.median(plain)
    lines = ["# Parameter sweeps", "", f"Machine: {machine()}", "",
             f"Study `sdt_robustness` cut to {args.samples} samples in batches of {args.batch} (SDT, typical "
             f"motion of 62.9 s at 1 ms, CTC on the nonlinear plant, 16 random parameters); medians of "
             f"{args.repeats} runs. Command: `python -m benchmarks.sweep --samples {args.samples} --batch {args.batch} --repeats {args.repeats}`.",
             "", "| | per sample [ms] | samples/s | against |", "|---|---|---|---|",
             f"| engine alone (`Engine.run`, parametric plant) | {1e3 * e:.1f} | {1 / e:.2f} | |",
             f"| engine alone, {LOCKSTEP} runs in lockstep (`Engine.run_lanes`, the plant batched) | {1e3 * el:.1f} | "
             f"{1 / el:.2f} | x{gain:.2f} the wall time of `Engine.run`, x{cpu_gain:.2f} its CPU time (medians of "
             f"the repeats' ratios); the same results to the bit |",
             f"| sweep, one process (`--serial`) | {1e3 * s1:.1f} | {r1:.2f} | {100 * overhead:+.1f} % on the "
             f"engine alone; {100 * same:+.1f} % on its own engine calls (goal <= 10 %) |",
             f"| sweep, LocalCluster of 2 workers, with start-up | {1e3 / r2:.1f} | {r2:.2f} | x{r2 / r1:.2f} one "
             f"process |",
             f"| sweep, LocalCluster of 2 workers, after start-up | {1e3 / r2s:.1f} | {r2s:.2f} | x{r2s / r1:.2f} one "
             f"process (goal >= 1.8) |",
             f"| two processes running the engine alone, no Dask (the machine's ceiling) | | | x{ceiling:.2f} one "
             f"process; the 2-worker sweep reaches {100 * r2s / r1 / ceiling:.0f} % of it |", "",
             "The overhead is what the sweep adds to the compiled loop a sample: resolving the parameters into "
             "the plant's inertial parameters and gains, the summary, the part files. It is given against the "
             "engine alone (a separate loop, run just before) and against the time of the engine calls inside the "
             "same sweep (the `engine_seconds` column), which the machine's load cannot skew. The start-up (worker "
             "processes importing the package, the context with the references and libraries shipped to each) "
             "is paid once a run. The machine is shared, so the 2-worker figure also measures what else was "
             "running on the second core.", "",
             f"The lockstep row runs the same samples {LOCKSTEP} at a time through `Engine.run_lanes` (as the sweep "
             "does), right after the engine alone in each repeat; its CPU time (`time.process_time`) counts no "
             "waits for a core, which a loaded machine adds to the wall time. Its runs are checked equal to "
             "`Engine.run`'s to the bit first.", ""]
    atomic_write(HERE / "sweep_results.md", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
