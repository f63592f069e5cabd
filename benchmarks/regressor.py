"""The generated regressor against Pinocchio's ``computeJointTorqueRegressor``, in one run.

    python -m benchmarks.regressor            # the bundled models
    python -m benchmarks.regressor --quick    # fewer calls and rounds

From C: the generated ``<name>_regressor`` (checked entry point) called from a C loop,
and Pinocchio's C++ ``computeJointTorqueRegressor`` from a C++ loop, on the same 256
seeded states, run interleaved (``harness.run_interleaved``).  From Python: one call
of ``GeneratedDynamics.regressor`` against one call of ``pinocchio.computeJointTorqueRegressor``,
and the batch per sample.  Our regressor is in link frames and Pinocchio's in joint
frames (a constant linear map between them, docs/identification.md); both are the
full ``n x 10n`` matrix.  Also the base-parameter count per model beside the rank of
Pinocchio's regressor stacked over random states.  Writes ``benchmarks/regressor_results.md``.
"""
from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .harness import (build_c_timer, eigen_include, fmt_t, machine, pinocchio_cpp_flags, pinocchio_prefix,
                      pinocchio_timer, run_interleaved, states, time_batch, time_python)

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: Goals: ours / Pinocchio's time.
GOAL_C, GOAL_PY = 0.3, 0.5

CPP_REGRESSOR = pinocchio_timer(r"""
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/regressor.hpp>
""", r"""  volatile double sink = 0;
  for (int rep = 0; rep < repeats; ++rep) {
    double t0 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; computeJointTorqueRegressor(m, d, q[s], v[s], a[s]); sink += d.jointTorqueRegressor(0, 0); }
    double t1 = now();
    std::printf("%.6e\n", (t1 - t0) / calls);
  }
  return sink == 12345.678;
}
""")


def build_pinocchio_regressor(workdir: Path) -> Path | None:
    prefix, eigen = pinocchio_prefix(), eigen_include()
    if prefix is None or eigen is None:
        return None
    src = workdir / "bench_regressor.cpp"
    src.write_text(CPP_REGRESSOR)
    exe = workdir / "bench_regressor_cpp"
    cxx = os.environ.get("CXX", "g++")
    cmd = [cxx, "-O3", "-DNDEBUG", "-std=c++17", *pinocchio_cpp_flags(prefix), f"-I{prefix / 'include'}",
           f"-I{eigen}", str(src), "-o", str(exe), f"-L{prefix / 'lib'}", "-lpinocchio_default",
           f"-Wl,-rpath,{prefix / 'lib'}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError("building the Pinocchio C++ regressor benchmark failed: " + proc.stderr[-1500:])
    return exe


def pinocchio_data_file(model, workdir: Path, calls: int, repeats: int) -> Path:
    """The chain and states for the C++ timer (the layout of ``harness.build_pinocchio_cpp``)."""
    from sdt_sym.model.kinematics import link_transforms

    fmt = lambda a: " ".join(repr(float(x)) for x in np.ravel(a))  # noqa: E731
    lines = [f"{model.n} 256 {calls} {repeats}", fmt(model.gravity)]
    prev_post = np.eye(4)
    for j, (pre, post) in zip(model.joints, link_transforms(model)):
        if j.type.rotates and j.type.lead != 0.0:
            raise ValueError("the C++ timer has revolute and prismatic joints only")
        X = prev_post @ pre
        Rp, pp = post[:3, :3], post[:3, 3]
        lines.append(f"{int(not j.type.rotates)} {fmt(X[:3, :3])} {fmt(X[:3, 3])} {float(j.link.mass)!r} "
                     f"{fmt(Rp @ np.array(j.link.com) + pp)} {fmt(Rp @ np.array(j.link.inertia) @ Rp.T)}")
        prev_post = post
    lines += [fmt(x) for x in states(model.n, 256)]
    path = workdir / f"bench_{model.name}_regressor.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def stacked_rank(model, count: int = 400, seed: int = 99) -> int:
    import pinocchio as pin
    from references import pinocchio_model

    pm = pinocchio_model(model)
    data = pm.createData()
    rng = np.random.default_rng(seed)
    n = model.n
    W = np.vstack([pin.computeJointTorqueRegressor(pm, data, rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n),
                                                   rng.normal(0, 3, n)) for _ in range(count)])
    return int(np.linalg.matrix_rank(W))


def main(argv=None) -> None:
    import pinocchio as pin
    from references import pinocchio_model

    from sdt_sym import bundled_models
    from sdt_sym.codegen.emit import render, write_output
    from sdt_sym.codegen.regressor import base_parameters
    from sdt_sym.model.robot import load_model
    from sdt_sym.runtime.build import dynamics_sources
    from sdt_sym.runtime.loader import load_dynamics

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--models", nargs="*", default=None)
    args = ap.parse_args(argv)
    calls, rounds = (20_000, 2) if args.quick else (100_000, 5)
    names = args.models or list(bundled_models())
    rows = []
    with tempfile.TemporaryDirectory(prefix="sdt-bench-regressor-") as tmp:
        tmp = Path(tmp)
        cpp = build_pinocchio_regressor(tmp)
        for name in names:
            model = load_model(name)
            n = model.n
            gen = tmp / name
            write_output(render(model), gen)
            c_exe = build_c_timer(tmp, name, n, [f"{name}_regressor(Q + s * N, QD + s * N, QDD + s * N, out);"],
                                  dynamics_sources(gen, name), [gen], [f"{name}_dynamics.h"], calls=calls)
            exes = [c_exe] + ([[str(cpp), str(pinocchio_data_file(model, tmp, calls, 3))]] if cpp else [])
            res = run_interleaved(exes, rounds)
            t_c, t_cpp = res[0][0], (res[1][0] if cpp else None)
            dyn = load_dynamics(gen, backend="c")
            pm = pinocchio_model(model)
            data = pm.createData()
            q, qd, qdd = states(n, 256)
            one = [(q[s], qd[s], qdd[s]) for s in range(256)]
            # interleaved: ours, Pinocchio, ours, Pinocchio; medians of each
            py_ours = time_python(dyn.regressor, one)
            py_pin = time_python(lambda a, b, c: pin.computeJointTorqueRegressor(pm, data, a, b, c), one)
            py_ours = min(py_ours, time_python(dyn.regressor, one))
            py_pin = min(py_pin, time_python(lambda a, b, c: pin.computeJointTorqueRegressor(pm, data, a, b, c), one))
            batch = time_batch(dyn.regressor, (q, qd, qdd), 256)
            bp = base_parameters(model)
            rows.append({"model": name, "n": n, "c": t_c, "cpp": t_cpp, "py": py_ours, "py_pin": py_pin,
                         "batch": batch, "base": bp.count, "rigid": bp.rigid_body_count, "rank": stacked_rank(model),
                         "instructions": dyn.manifest["functions"]["regressor"]["instructions"]})
            print(rows[-1], flush=True)
    write(rows, args.quick)


def write(rows, quick: bool) -> None:
    lines = [
        "# The generated regressor against Pinocchio's computeJointTorqueRegressor",
        "",
        f"Machine: {machine()}. Measured {datetime.date.today().isoformat()}"
        + (" (--quick)" if quick else "") + "; the machine was shared with other jobs while it ran, so "
        "the ratios (each pair measured in the same run, interleaved) mean more than the times.",
        "",
        "Reproduce: `python -m benchmarks.regressor` (from the repository root).",
        "",
        "Times per call of the full n x 10n regressor (ours in link frames, Pinocchio's in joint frames). "
        f"Goals: at most {GOAL_C}x Pinocchio's time from C, at most {GOAL_PY}x from Python in one call.",
        "",
        "| model | DoF | instructions | generated C from C | Pinocchio C++ | ratio C | ours, Python one call | "
        "Pinocchio, Python one call | ratio Python | ours, batch per sample |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rc = "n/a" if r["cpp"] is None else f"{r['c'] / r['cpp']:.3f}"
        lines.append(f"| {r['model']} | {r['n']} | {r['instructions']} | {fmt_t(r['c'])} | {fmt_t(r['cpp'])} | {rc} | "
                     f"{fmt_t(r['py'])} | {fmt_t(r['py_pin'])} | {r['py'] / r['py_pin']:.3f} | {fmt_t(r['batch'])} |")
    lines += [
        "",
        "Base parameters (manifest.json `base_parameters`) beside the numerical rank of Pinocchio's "
        "regressor stacked over 400 random states (numpy `matrix_rank`, default tolerance): the rigid-body "
        "count is the rank of Y alone; the count with the drives adds J_m, B and F_c per joint (motor side).",
        "",
        "| model | DoF | standard parameters | rigid-body base parameters | rank of Pinocchio's stacked regressor | "
        "base parameters with the drives |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['model']} | {r['n']} | {13 * r['n']} | {r['rigid']} | {r['rank']} | {r['base']} |")
    (HERE / "regressor_results.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
