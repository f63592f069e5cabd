"""``sdt-gen``: regenerate, check and use the generated dynamics of a model.

    sdt-gen [generate] [--model NAME|PATH] [--out DIR] [-q]   write generated/<name>/
    sdt-gen check [--model ...] [--out DIR]                   exit 1 and a diff when stale
    sdt-gen --check                                           the same
    sdt-gen trajectory [--motion typical] [--scenario nominal] [--csv F] [--plot F.png]
    sdt-gen tune [--motion typical] [--scenario nominal] [--json F] [--rule paper|everywhere]
    sdt-gen simulate [--scenario ...] [--plant lti|nonlinear] [--out DIR] [--json F]   Figs. 5-9
    sdt-gen report [--out DIR]                                Markdown + HTML report of the paper's results
    sdt-gen calibrate [--write]                               fit the SDT's masses to Table 1
    sdt-gen sil [--motion typical] [--feedforward] [--csv F]  controller + plant in C (software in the loop)
    sdt-gen export --urdf FILE [--model ...] [--force]        the model as URDF (+ FILE's side file)
    sdt-gen sweep STUDY --out DIR [--workers N|--scheduler ADDR]   a parameter study (docs/study-format.md)
    sdt-gen report --study DIR [--out DIR]                    its distributions, worst cases, sensitivities

``--model robot.urdf`` reads a URDF, with ``--base LINK``, ``--tip LINK`` and
``--actuators FILE`` (the side file) wherever ``--model`` is accepted.

Exit codes: 0 success, 1 stale output (check), 2 bad input (model file, options),
3 a build failure.  Errors are one line each on stderr, without a traceback.
"""
from __future__ import annotations

import argparse
import sys
import warnings
import time
from pathlib import Path

from .model import ModelError, load_model

EXIT_STALE, EXIT_INPUT, EXIT_BUILD = 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # argparse's own errors are bad input too: exit 2, one line
        self.print_usage(sys.stderr)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_INPUT)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="sdt", help="bundled model name or model file, .toml or .urdf (default: sdt)")
    p.add_argument("--base", default=None, metavar="LINK", help="URDF: the chain's base link (default: the root)")
    p.add_argument("--tip", default=None, metavar="LINK", help="URDF: the chain's tip link (default: the only leaf)")
    p.add_argument("--actuators", default=None, metavar="FILE",
                   help="URDF: side file with actuators, limits, omega_r and points (TOML)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def _motion_options(p: argparse.ArgumentParser) -> None:
    from .runtime.trajectory import SCENARIOS

    _motion_arg(p)
    p.add_argument("--scenario", default="nominal", choices=sorted(SCENARIOS))


def _motion_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--motion", default="typical", help="bundled motion name or motion file (default: typical)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sdt-gen", description="Symbolic dynamics code generator for serial manipulators.")
    parser.add_argument("--check", action="store_true", help="same as `sdt-gen check`")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for name, help_ in (("generate", "derive, emit and compile generated/<name>/ (the default)"),
                        ("check", "regenerate into a temporary folder and diff against the output")):
        p = sub.add_parser(name, help=help_)
        _common(p)
        p.add_argument("--out", type=Path, default=None, help="output folder (default: generated/<name>)")
        p.add_argument("--closed-form", choices=["auto", "always", "never"], default=None if name == "check" else "auto",
                       help="expand the exact closed forms of D, h, g: while compact (auto, the default), always "
                            "(may take minutes on generic geometry) or never" + (
                                "; default: as recorded in the output's manifest" if name == "check" else ""))
        if name == "generate":
            p.add_argument("--no-compile", action="store_true", help="do not compile the C after writing")
    p = sub.add_parser("trajectory", help="sample a motion program (the paper's Fig. 2)")
    _common(p)
    _motion_options(p)
    p.add_argument("--csv", type=Path, help="write t, q_<joint>, qd_<joint>, qdd_<joint> (SI units)")
    p.add_argument("--plot", type=Path, help="write the q, qd, qdd plot (PNG)")
    p.add_argument("--strict", action="store_true", help="exit 2 when a limit or rating is exceeded")
    p = sub.add_parser("tune", help="effective inertias and PD gains (the paper's Table 1)")
    _common(p)
    _motion_options(p)
    p.add_argument("--rule", default="paper", choices=["paper", "everywhere"],
                   help="K_P from J_eff,max (eq. 8, paper) or from J_eff,min (omega_n <= omega_r/2 everywhere)")
    p.add_argument("--json", type=Path, help="write the tuning as JSON")
    p.add_argument("--no-worst-case", action="store_true", help="skip the search over the whole joint range")
    p = sub.add_parser("sil", help="run the generated controller against the generated plant in C")
    _common(p)
    _motion_options(p)
    p.add_argument("--feedforward", action="store_true", help="computed torque: add T^_L of eq. (3)")
    p.add_argument("--substeps", type=int, default=1, help="RK4 steps per interpolation period (default 1)")
    p.add_argument("--csv", type=Path, help="write t, e_<joint>, tau_<joint>, saturation per period")
    p = sub.add_parser("simulate", help="closed loop, PD against computed torque (the paper's Figs. 5-9)")
    _common(p)
    _motion_arg(p)
    p.add_argument("--scenario", nargs="+", default=None, metavar="NAME",
                   help="nominal, vel_x20, acc_x50 (default: all three)")
    p.add_argument("--plant", default="lti", choices=["lti", "nonlinear"],
                   help="lti: eq. (5) per joint, the paper's; nonlinear: the coupled chain, discrete controller, "
                        "saturation (default: lti)")
    p.add_argument("--mass-scale", type=float, default=1.0,
                   help="nonlinear plant: link masses and inertias times this; the controller keeps the model's")
    p.add_argument("--plant-model", default=None, metavar="NAME|PATH",
                   help="nonlinear plant: another model file with the same joints as the plant (a payload, other "
                        "mass properties); the controller keeps --model's")
    p.add_argument("--encoder-counts", type=float, default=0.0,
                   help="nonlinear plant: motor encoder counts per revolution (default: exact readings)")
    p.add_argument("--substeps", type=int, default=1, help="RK4 steps per interpolation period (default 1)")
    p.add_argument("--out", type=Path, help="write <scenario>.csv and the plots (PNG) here")
    p.add_argument("--json", type=Path, help="write the summary as JSON")
    p = sub.add_parser("report", help="Markdown and HTML report: Table 1, Figs. 2 and 5-9, and past the paper")
    _common(p)
    _motion_arg(p)
    p.add_argument("--out", type=Path, default=Path("report"), help="output folder (default: report/)")
    p.add_argument("--study", type=Path, default=None, metavar="DIR",
                   help="report on the sweep in DIR instead: study.md and PNGs in --out")
    p = sub.add_parser("calibrate", help="fit the SDT's masses and inertias to Table 1's J_eff,max")
    _common(p)
    _motion_arg(p)
    p.add_argument("--write", action="store_true", help="rewrite the model file's masses and inertias")
    p = sub.add_parser("export", help="write the model as URDF, with a side file for what URDF cannot hold")
    _common(p)
    p.add_argument("--urdf", type=Path, required=True, metavar="FILE",
                   help="the URDF to write; its side file is FILE's name with .actuators.toml for .urdf")
    p.add_argument("--force", action="store_true", help="overwrite files that sdt-gen export did not write")
    p = sub.add_parser("sweep", help="run a parameter study of the closed loop (docs/study-format.md)")
    p.add_argument("study", metavar="STUDY", help="study file (TOML) or the name of a bundled study")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="results folder: parts/ as they arrive, then results.parquet; rerun to resume")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running Dask scheduler, tcp://host:port")
    p.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    p.add_argument("--csv", action="store_true", help="also write results.csv")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    return parser


def load(args, model: str | None = None):
    """The model of ``--model`` (or ``model``) with ``--base``, ``--tip``, ``--actuators``;
    the reader's warnings printed as one line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if model is None:
            m = load_model(args.model, base=getattr(args, "base", None), tip=getattr(args, "tip", None),
                           actuators=getattr(args, "actuators", None))
        else:
            m = load_model(model)
    for w in caught:
        print(f"sdt-gen: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
    return m


def _log(quiet: bool):
    return (lambda msg: None) if quiet else (lambda msg: print(f"sdt-gen: {msg}", file=sys.stderr, flush=True))


def cmd_generate(args) -> int:
    from .codegen.build import BuildError, build_extension, compiler
    from .codegen.emit import OutputError, render, write_output

    log = _log(args.quiet)
    t0 = time.perf_counter()
    model = load(args)
    out = args.out or Path("generated") / model.name
    files = render(model, log=log, closed_form=args.closed_form)
    try:
        write_output(files, out)
    except OutputError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    log(f"wrote {len(files)} files to {out}")
    if not args.no_compile:
        if compiler() is None:
            log("no C compiler found: skipped compiling (load_dynamics will use CasADi)")
        else:
            t1 = time.perf_counter()
            try:
                so = build_extension(out, model.name)
            except BuildError as exc:
                print(f"sdt-gen: {out}: {exc}", file=sys.stderr)
                return EXIT_BUILD
            log(f"compiled in {time.perf_counter() - t1:.2f} s ({so.name}, cached)")
    log(f"done in {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_check(args) -> int:
    from .codegen.emit import check_output

    model = load(args)
    out = args.out or Path("generated") / model.name
    result = check_output(model, out, log=_log(args.quiet), closed_form=args.closed_form)
    if result.fresh:
        _log(args.quiet)(f"{out} is up to date")
        return 0
    sys.stdout.write(result.diff)
    print(f"sdt-gen: {out} is stale: run `sdt-gen --model {args.model}`", file=sys.stderr)
    return EXIT_STALE


def _load_program(args, model):
    """The motion program of ``--motion`` for the model's joints, warning when written for another model."""
    from .runtime.trajectory import load_motion

    limits = {j.name: j.q_limits for j in model.joints}
    prog = load_motion(args.motion, model.joint_names, limits)
    if prog.model and prog.model != model.name:
        print(f"sdt-gen: warning: motion '{prog.name}' is written for model '{prog.model}', not "
              f"'{model.name}'", file=sys.stderr)
    return prog


def _load_motion(args, model):
    from .runtime.trajectory import sample

    prog = _load_program(args, model)
    return prog, sample(prog, model.joint_names, args.scenario)


def cmd_trajectory(args) -> int:
    import numpy as np

    from .runtime.loader import dynamics_for
    from .runtime.report_io import atomic_write
    from .runtime.trajectory import check_limits

    log = _log(args.quiet)
    model = load(args)
    prog, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    sc = traj.scenario
    log(f"{prog.name} / {sc.name} (velocity limits x{sc.velocity_scale:g}, acceleration limits "
        f"x{sc.acceleration_scale:g}, end points kept): {traj.duration:.3f} s, {len(traj.t)} samples "
        f"at {1000 * traj.period:g} ms")
    print(f"{'joint':12s} {'q min':>9s} {'q max':>9s} {'|qd| max':>9s} {'|qdd| max':>10s}   [rad, rad/s, rad/s^2]")
    for k, name in enumerate(model.joint_names):
        print(f"{name:12s} {traj.q[:, k].min():9.4f} {traj.q[:, k].max():9.4f} {np.abs(traj.qd[:, k]).max():9.4f} "
              f"{np.abs(traj.qdd[:, k]).max():10.4f}")
    violations = check_limits(traj, model, dyn)
    for v in violations:
        print(f"sdt-gen: {'error' if args.strict else 'warning'}: {prog.source} ({sc.name}): {v}", file=sys.stderr)
    if violations and args.strict:
        return EXIT_INPUT
    if args.csv:
        names = model.joint_names
        header = ",".join(["t"] + [f"q_{n}" for n in names] + [f"qd_{n}" for n in names] + [f"qdd_{n}" for n in names])
        data = np.column_stack([traj.t, traj.q, traj.qd, traj.qdd])
        lines = [header] + [",".join(map(repr, row)) for row in data.tolist()]   # shortest exact decimals
        atomic_write(args.csv, "\n".join(lines) + "\n")
        log(f"wrote {args.csv}")
    if args.plot:
        from .runtime.plots import plot_trajectory

        atomic_write(args.plot, plot_trajectory(traj))
        log(f"wrote {args.plot}")
    return 0


def tuning_result(model, traj, dyn, rule: str, worst_case: bool) -> dict:
    """The tuning of a motion as the JSON document `sdt-gen tune --json` writes."""
    from .runtime.tuning import PAPER_TABLE1, tune, worst_case_inertia

    if model.lowest_natural_frequency is None:
        raise ValueError(f"{model.source}: [structure] lowest_natural_frequency is needed for tuning")
    omega_r = model.lowest_natural_frequency
    jeff = dyn.effective_inertia(traj.q)
    rows = tune(jeff, traj.t, model.joint_names, omega_r, rule)
    doc = {"model": model.name, "motion": traj.motion, "scenario": traj.scenario.name, "rule": rule,
           "omega_r": omega_r, "joints": []}
    whole = worst_case_inertia(dyn, [j.q_limits for j in model.joints]) if worst_case else None
    for k, r in enumerate(rows):
        d = {"name": r.name, "jeff_max": r.jeff_max, "jeff_min": r.jeff_min, "variation": r.variation,
             "kp": r.kp, "kd": r.kd, "omega_n_max": r.omega_n_max, "zeta_min": r.zeta_min,
             "omega_n_at_jeff_max": r.omega_n_at_jmax, "t_jeff_max": r.t_jmax, "t_jeff_min": r.t_jmin}
        if model.name == "sdt" and k < len(PAPER_TABLE1):
            d["paper"] = dict(PAPER_TABLE1[k], variation=PAPER_TABLE1[k]["variation"] / 100)
        if whole:
            jmax, jmin, qmax, qmin = whole[k]
            d["whole_range"] = {"jeff_max": jmax, "jeff_min": jmin, "variation": (jmax - jmin) / jmax,
                                "q_at_max": list(qmax), "q_at_min": list(qmin)}
        doc["joints"].append(d)
    return doc


def cmd_tune(args) -> int:
    import json

    from .runtime.loader import dynamics_for
    from .runtime.report_io import atomic_write

    log = _log(args.quiet)
    model = load(args)
    _, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    try:
        doc = tuning_result(model, traj, dyn, args.rule, not args.no_worst_case)
    except ValueError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    wr = doc["omega_r"]
    print(f"Table 1 for {model.name}, motion {traj.motion}, scenario {traj.scenario.name}; omega_r = {wr:g} rad/s; "
          f"gains by eqs. (7), (8) ({args.rule} rule); paper's values in brackets")
    print(f"{'k':2s} {'joint':10s} {'J_eff,max':>22s} {'variation [%]':>18s} {'actuator TF':>16s} "
          f"{'K_P':>20s} {'K_D':>20s}")
    for k, j in enumerate(doc["joints"], 1):
        p = j.get("paper")
        br = (lambda v, f: f" [{v:{f}}]") if p else (lambda v, f: "")
        print(f"{k:<2d} {j['name']:10s} {j['jeff_max']:10.5g}{br(p and p['jeff_max'], '.5g'):>12s} "
              f"{100 * j['variation']:7.2f}{br(p and 100 * p['variation'], '.2f'):>11s} "
              f"{'1/(' + format(j['jeff_max'], '.5g') + ' s^2)':>16s} "
              f"{j['kp']:9.3g}{br(p and p['kp'], '.3g'):>11s} {j['kd']:9.4g}{br(p and p['kd'], '.4g'):>11s}")
    print()
    print("Closed loop (6) with python-control: at J_eff,max and J_eff,min")
    for j in doc["joints"]:
        ok_z = j["zeta_min"] >= 1 - 1e-9
        ok_w = j["omega_n_max"] <= wr / 2 * (1 + 1e-9)
        print(f"  {j['name']:10s} zeta_min = {j['zeta_min']:.4f} ({'>= 1' if ok_z else 'UNDERDAMPED'}), omega_n = "
              f"{j['omega_n_at_jeff_max']:.3f} at J_max, {j['omega_n_max']:.3f} at J_min rad/s "
              f"({'<=' if ok_w else '>'} omega_r/2 = {wr / 2:.3f})")
    if any(j["omega_n_max"] > wr / 2 * (1 + 1e-9) for j in doc["joints"]):
        print("  note: with eq. (8) omega_n = omega_r/2 holds at J_eff,max only; `--rule everywhere` takes K_P "
              "from J_eff,min")
    if "whole_range" in doc["joints"][0]:
        print()
        print("Over the whole joint range (dense sampling + IPOPT), beside the motion's:")
        for j in doc["joints"]:
            w = j["whole_range"]
            print(f"  {j['name']:10s} J_eff in [{w['jeff_min']:.5g}, {w['jeff_max']:.5g}] (variation "
                  f"{100 * w['variation']:.2f} %); along the motion [{j['jeff_min']:.5g}, {j['jeff_max']:.5g}]")
    if args.json:
        atomic_write(args.json, json.dumps(doc, indent=2) + "\n")
        log(f"wrote {args.json}")
    return 0


def cmd_sil(args) -> int:
    """Build <name>_sil (cached by content) and run it over a motion with the tuned gains."""
    import subprocess

    import numpy as np

    from .codegen.build import C_FLAGS, BuildError, compile_cached, dynamics_sources
    from .runtime.loader import dynamics_for
    from .runtime.report_io import atomic_write
    from .runtime.simulate import sil_stdin
    from .runtime.tuning import tune

    log = _log(args.quiet)
    if args.substeps < 1:
        print("sdt-gen: --substeps must be >= 1", file=sys.stderr)
        return EXIT_INPUT
    model = load(args)
    _, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    if model.lowest_natural_frequency is None:
        print(f"sdt-gen: {model.source}: [structure] lowest_natural_frequency is needed for the gains",
              file=sys.stderr)
        return EXIT_INPUT
    rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    gen, name = dyn.directory.resolve(), model.name
    srcs = [gen / f"{name}_{part}.c" for part in ("sil", "controller")] + dynamics_sources(gen, name)
    try:
        exe = compile_cached(name, "sil", srcs, [gen / f"{name}_{part}.h" for part in ("controller", "dynamics")],
                             f"{name}_sil", C_FLAGS + [f"-I{gen}"])
    except BuildError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_BUILD
    stdin = sil_stdin(traj, [r.kp for r in rows], [r.kd for r in rows], args.feedforward, args.substeps,
                      print_rows=bool(args.csv))
    proc = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"sdt-gen: {proc.stderr.strip() or f'{exe.name} failed ({proc.returncode})'}", file=sys.stderr)
        return EXIT_BUILD
    lines = proc.stdout.strip().splitlines()
    maxe, rms = (np.array(line.split()[1:], dtype=float) for line in lines[-2:])
    law = "PD + feedforward of T^_L (computed torque)" if args.feedforward else "decentralised PD"
    print(f"{name}: {law}, motion {traj.motion} / {traj.scenario.name}, nonlinear plant in C (RK4, "
          f"{args.substeps} step(s) per {1000 * traj.period:g} ms period), gains by eqs. (7), (8)")
    print(f"{'joint':12s} {'max |e| [rad]':>14s} {'rms e [rad]':>14s}")
    for k, jn in enumerate(model.joint_names):
        print(f"{jn:12s} {maxe[k]:14.4e} {rms[k]:14.4e}")
    if args.csv:
        names = model.joint_names
        header = ",".join(["t"] + [f"e_{n}" for n in names] + [f"tau_{n}" for n in names] + ["saturation"])
        atomic_write(args.csv, header + "\n" + "\n".join(line.replace(" ", ",") for line in lines[:-2]) + "\n")
        log(f"wrote {args.csv}")
    return 0


def _progress(quiet: bool):
    """Per-run progress on stderr when it is a terminal (runs take a fraction of a second)."""
    if quiet or not sys.stderr.isatty():
        return None

    def show(scenario, key, fraction):
        sys.stderr.write(f"\rsdt-gen: {scenario}: {100 * fraction:5.1f} % ")
        sys.stderr.flush()
    return show


def scenario_files(res) -> dict[str, bytes | str]:
    """The CSV (10 significant digits) and the plots of one scenario, by file name."""
    import io

    import numpy as np

    from .runtime.plots import plot_errors, plot_tracking

    names = res.traj.joint_names
    keys = list(res.runs)
    first = res.runs[keys[0]]
    cols, header = [first.t, first.q_ref], ["t"] + [f"q_ref_{n}" for n in names]
    for key in keys:
        run = res.runs[key]
        cols += [run.error, run.tau_motor, run.saturation[:, None]]
        header += [f"e_{key}_{n}" for n in names] + [f"tau_{key}_{n}" for n in names] + [f"sat_{key}"]
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(cols), fmt="%.10g", delimiter=",", header=",".join(header), comments="")
    files = {f"{res.name}.csv": buf.getvalue()}
    files[f"{res.name}_tracking.png"] = plot_tracking(res, "pd")
    title = (f"Errors, PD (blue) and CTC (red), A = {res.A:g}, omega_D = {res.omega_d:g} rad/s, "
             f"{res.plant} plant, scenario '{res.name}'")
    files[f"{res.name}_errors_pd_ctc.png"] = plot_errors(res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red")],
                                                         title)
    if "pd_jmin" in res.runs:
        files[f"{res.name}_errors_jmax_jmin.png"] = plot_errors(
            res, [("pd", "J_eff,max", "tab:blue"), ("pd_jmin", "J_eff,min", "tab:red")],
            f"Errors with PD, LTI plant at J_eff,max (blue) and J_eff,min (red), scenario '{res.name}'")
    return files


def cmd_simulate(args) -> int:
    import json

    from .runtime.closedloop import RUN_LABELS, check_scenarios, run_scenario, summary
    from .runtime.engine import SimulationError
    from .runtime.loader import dynamics_for
    from .runtime.report_io import atomic_write
    from .runtime.trajectory import SCENARIOS

    log = _log(args.quiet)
    if args.substeps < 1:
        print("sdt-gen: --substeps must be >= 1", file=sys.stderr)
        return EXIT_INPUT
    model = load(args)
    scenarios = check_scenarios(args.scenario if args.scenario is not None else list(SCENARIOS))
    prog = _load_program(args, model)
    dyn = dynamics_for(model)
    plant_dyn = None
    if args.plant_model is not None:
        plant_model = load(args, args.plant_model)
        if plant_model.joint_names != model.joint_names:
            print(f"sdt-gen: {plant_model.source}: joints {', '.join(plant_model.joint_names)} differ from "
                  f"{model.source}'s {', '.join(model.joint_names)}", file=sys.stderr)
            return EXIT_INPUT
        log(f"plant: {plant_model.source} ({plant_model.name}); controller: {model.source}")
        plant_dyn = dynamics_for(plant_model)
    show = _progress(args.quiet)
    results = []
    try:
        for sc in scenarios:
            res = run_scenario(model, dyn, prog, sc, plant=args.plant, mass_scale=args.mass_scale,
                               counts_per_rev=args.encoder_counts, substeps=args.substeps, plant_dynamics=plant_dyn,
                               progress=show)
            if show:
                sys.stderr.write("\r")
            took = sum(r.seconds for r in res.runs.values())
            log(f"{sc}: {len(res.runs)} runs of {res.traj.duration:.1f} s ({len(res.traj.t) - 1} periods) in "
                f"{took:.2f} s of compiled engine, {len(res.runs) * res.traj.duration / took:.0f}x real time")
            results.append(res)
    except SimulationError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    doc = summary(results, model)
    plant = "LTI actuators (5), continuous PD" if args.plant == "lti" else (
        "nonlinear chain, discrete controller, saturation, "
        + (f"plant model {args.plant_model}" if args.plant_model else f"mass scale {args.mass_scale:g}")
        + (f", encoder {args.encoder_counts:g} counts/rev" if args.encoder_counts else ""))
    print(f"{model.name}: motion {prog.name}, {plant}; max |e| [mrad] per joint "
          f"({', '.join(model.joint_names)})")
    for res in results:
        print(f"  {res.name} (A = {res.A:g}, omega_D = {res.omega_d:g} rad/s)")
        for key, run in res.runs.items():
            cells = " ".join(f"{1e3 * v:9.4f}" for v in run.max_abs_error)
            sat = int((run.saturation != 0).sum())
            print(f"    {RUN_LABELS[key]:24s} {cells}" + (f"   ({sat} periods saturated)" if sat else ""))
    if args.out:                     # the CSV and plots are rendered only when they are to be written
        files = {}
        for res in results:
            files.update(scenario_files(res))
        args.out.mkdir(parents=True, exist_ok=True)
        for fn, data in files.items():
            atomic_write(args.out / fn, data)
        log(f"wrote {len(files)} files to {args.out}")
    if args.json:
        atomic_write(args.json, json.dumps(doc, indent=2) + "\n")
        log(f"wrote {args.json}")
    return 0


def cmd_sweep(args) -> int:
    from .codegen.build import BuildError
    from .study import StudyError, load_study
    from .sweep import SweepError, run_sweep

    log = _log(args.quiet)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        print("sdt-gen: --workers must be between 1 and 1024", file=sys.stderr)
        return EXIT_INPUT
    if args.scheduler is not None and (args.workers is not None or args.serial):
        print("sdt-gen: --scheduler runs on that cluster's workers; drop --workers and --serial", file=sys.stderr)
        return EXIT_INPUT
    import signal

    def stop(signum, frame):           # `kill` as Ctrl-C: the cluster is shut down, the parts kept
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        study = load_study(args.study)
        s = run_sweep(study, args.out, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                      write_csv=args.csv, quiet=args.quiet, log=log)
    except StudyError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return EXIT_INPUT
    except SweepError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return exc.code
    except BuildError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_BUILD
    except KeyboardInterrupt:
        print("sdt-gen: interrupted; the parts written are kept: rerun the same command to finish", file=sys.stderr)
        return 130
    rate = f", {s.rate:.1f} samples/s on {s.workers} worker{'s' * (s.workers != 1)}" if s.computed else ""
    print(f"{study.name}: {s.total} samples, {s.computed} computed in {s.seconds:.1f} s{rate}; "
          f"{s.table or 'not finished'}")
    return 0


def cmd_report(args) -> int:
    from .runtime.engine import SimulationError
    from .runtime.report import write_report

    if args.study is not None:
        from .runtime.study_report import study_report_cli

        return study_report_cli(args)

    model = load(args)
    try:
        paths = write_report(model, args.motion, args.out, log=_log(args.quiet))
    except (SimulationError, ValueError) as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    for p in paths:
        print(p)
    return 0


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate, write_calibrated
    from .model import resolve_model_path
    from .runtime.report_io import atomic_write

    model = load(args)
    if args.write and model.convention == "urdf":
        print(f"sdt-gen: {model.source}: calibrate --write rewrites TOML model files only", file=sys.stderr)
        return EXIT_INPUT
    cal = calibrate(model, args.motion)
    print(cal.report())
    if args.write:
        path, _ = resolve_model_path(args.model)
        atomic_write(path, write_calibrated(path, cal))
        load_model(path)                      # the result must still be a valid model file
        _log(args.quiet)(f"wrote {path}; run `sdt-gen --model {args.model}` to regenerate")
    return 0


def cmd_export(args) -> int:
    from .runtime.report_io import atomic_write
    from .urdf import export_side_file, export_urdf, side_file_path, written_by_sdt_gen

    log = _log(args.quiet)
    model = load(args)
    target, side = args.urdf, side_file_path(args.urdf)
    if target.suffix.lower() != ".urdf":
        print(f"sdt-gen: {target}: the URDF file name must end in .urdf", file=sys.stderr)
        return EXIT_INPUT
    for path in (target, side):
        if path.is_dir():
            print(f"sdt-gen: {path}: is a folder", file=sys.stderr)
            return EXIT_INPUT
        if path.exists() and not args.force and not written_by_sdt_gen(path):
            print(f"sdt-gen: {path}: exists and was not written by sdt-gen export; use --force to overwrite",
                  file=sys.stderr)
            return EXIT_INPUT
    urdf, side_text = export_urdf(model), export_side_file(model)
    atomic_write(side, side_text)
    atomic_write(target, urdf)
    log(f"wrote {target} and {side} (sdt-gen --model {target} --actuators {side} gives the model back)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    commands = {"generate", "check", "trajectory", "tune", "calibrate", "sil", "simulate", "report", "export", "sweep"}
    if "--check" in argv:                                  # `sdt-gen --check [opts]`
        argv.remove("--check")
        argv = ["check"] + argv
    if not argv or argv[0] not in commands and argv[0] not in ("-h", "--help"):
        argv = ["generate"] + argv
    args = parser.parse_args(argv)
    from .runtime.trajectory import MotionError

    handlers = {"generate": cmd_generate, "check": cmd_check, "trajectory": cmd_trajectory, "tune": cmd_tune,
                "calibrate": cmd_calibrate, "sil": cmd_sil, "simulate": cmd_simulate, "report": cmd_report,
                "export": cmd_export, "sweep": cmd_sweep}
    try:
        return handlers[args.command](args)
    except (ModelError, MotionError) as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:                # `sdt-gen tune | head`: the reader left, not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
