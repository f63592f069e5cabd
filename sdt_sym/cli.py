"""``sdt-gen``: regenerate, check and use the generated dynamics of a model.

    sdt-gen [generate] [--model NAME|PATH] [--out DIR] [--force] [-q]   write generated/<name>/
    sdt-gen check [--model ...] [--out DIR]                   exit 1 and a diff when stale
    sdt-gen --check                                           the same
    sdt-gen trajectory [--motion typical] [--scenario nominal] [--csv F] [--plot F.png]
    sdt-gen tune [--motion typical] [--scenario nominal] [--json F] [--rule paper|everywhere]
    sdt-gen simulate [--scenario ...] [--plant lti|nonlinear] [--out DIR] [--json F]   Figs. 5-9
    sdt-gen report [--out DIR]                                Markdown + HTML report of the paper's results
    sdt-gen calibrate [--target J=V ...|--targets F] [--write] fit link masses to J_eff,max (SDT: Table 1)
    sdt-gen sil [--motion typical] [--feedforward] [--csv F]  controller + plant in C (software in the loop)
    sdt-gen export --urdf FILE [--model ...] [--force]        the model as URDF (+ FILE's side file)

``--model robot.urdf`` reads a URDF, with ``--base LINK``, ``--tip LINK`` and
``--actuators FILE`` (the side file) wherever ``--model`` is accepted.

Exit codes: 0 success, 1 stale output (check), 2 bad input (model file, options),
3 a build failure.  Errors are one line each on stderr, without a traceback.

``generate`` compiles in a temporary folder and then renames it into place; it
replaces only an empty folder or its own output for the same model (``--force``:
another model's, or edited generated files), never a file its manifest does not
list or the model file it reads.  ``simulate --out`` and ``report --out`` overwrite
only files they recorded writing (``sdt-gen-files.json``), others with ``--force``.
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
        p.add_argument("--out", type=Path, default=None, help="output folder (default: generated/<name>)" + (
            "; replaced whole, and only when it is empty or holds nothing but sdt-gen's output for this model "
            "(its manifest.json and the files it lists)" if name == "generate" else ""))
        p.add_argument("--closed-form", choices=["auto", "always", "never"], default=None if name == "check" else "auto",
                       help="expand the exact closed forms of D, h, g: while compact (auto, the default), always "
                            "(may take minutes on generic geometry) or never" + (
                                "; default: as recorded in the output's manifest" if name == "check" else ""))
        if name == "generate":
            p.add_argument("--no-compile", action="store_true", help="do not compile the C (by default it is "
                           "compiled before the output replaces the old one, so a failure leaves the old one)")
            p.add_argument("--force", action="store_true",
                           help="replace a folder sdt-gen wrote for another model, or generated files edited since "
                                "(files its manifest does not list are never removed)")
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
    from .runtime.report_io import RECORD as RESULT_RECORD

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
    p.add_argument("--out", type=Path, help="write <scenario>.csv and the plots (PNG) here: a new folder or one "
                   f"sdt-gen wrote results into (it records them in {RESULT_RECORD})")
    p.add_argument("--force", action="store_true",
                   help="overwrite files in --out that sdt-gen did not write, or that changed since")
    p.add_argument("--json", type=Path, help="write the summary as JSON")
    p = sub.add_parser("report", help="Markdown and HTML report: Table 1, Figs. 2 and 5-9, and past the paper")
    _common(p)
    _motion_arg(p)
    p.add_argument("--out", type=Path, default=Path("report"),
                   help="output folder (default: report/): a new folder or one sdt-gen wrote results into "
                        f"(it records them in {RESULT_RECORD})")
    p.add_argument("--force", action="store_true",
                   help="overwrite files in --out that sdt-gen did not write, or that changed since")
    p = sub.add_parser("calibrate", help="fit the link masses and inertias to target J_eff,max (the SDT: Table 1)")
    _common(p)
    _motion_arg(p)
    p.add_argument("--target", action="append", default=[], metavar="JOINT=VALUE",
                   help="target J_eff,max of a joint along the motion [kg m^2, motor side]; repeat per joint "
                        "(default for the bundled sdt: the paper's Table 1)")
    p.add_argument("--targets", type=Path, default=None, metavar="FILE",
                   help="TOML file with a [jeff_max] table of joint = value; --target overrides it")
    p.add_argument("--write", action="store_true", help="rewrite the model file's masses and inertias")
    p = sub.add_parser("export", help="write the model as URDF, with a side file for what URDF cannot hold")
    _common(p)
    p.add_argument("--urdf", type=Path, required=True, metavar="FILE",
                   help="the URDF to write; its side file is FILE's name with .actuators.toml for .urdf")
    p.add_argument("--force", action="store_true", help="overwrite files that sdt-gen export did not write")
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
    from .codegen.emit import OutputError, check_replaceable, render, shown, write_output
    from .model import resolve_model_path

    log = _log(args.quiet)
    t0 = time.perf_counter()
    model = load(args)
    out = args.out or Path("generated") / model.name
    protect = [resolve_model_path(args.model)[0], args.actuators]      # the files this run reads
    try:
        check_replaceable(out, model.name, protect, args.force)        # before minutes of derivation
    except OutputError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    files = render(model, log=log, closed_form=args.closed_form)
    build, built = None, []
    if not args.no_compile:
        if compiler() is None:
            log("no C compiler found: skipped compiling (load_dynamics will use CasADi)")
        else:
            def build(tmp: Path) -> None:      # in the temporary folder, before it replaces the output
                t1 = time.perf_counter()
                try:
                    built.append(build_extension(tmp, model.name))
                except BuildError as exc:
                    raise BuildError(str(exc).replace(str(tmp.resolve()), str(out))) from None
                built.append(time.perf_counter() - t1)
    try:
        write_output(files, out, force=args.force, protect=protect, build=build)
    except OutputError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:             # a parent that is a file, no permission, a full disk: nothing replaced
        print(f"sdt-gen: {shown(exc.filename or out)}: cannot write the output ({exc.strerror or exc}); the "
              "previous output is left as it was", file=sys.stderr)
        return EXIT_INPUT
    except BuildError as exc:
        print(f"sdt-gen: {shown(out)}: {shown(exc)}; the previous output is left as it was", file=sys.stderr)
        return EXIT_BUILD
    if built:
        log(f"compiled in {built[1]:.2f} s ({built[0].name}, cached)")
    log(f"wrote {len(files)} files to {out}")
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

    from .runtime.closedloop import RUN_LABELS, check_scenarios, run_scenario, summary, torque_exceedances
    from .runtime.engine import SimulationError
    from .runtime.loader import dynamics_for
    from .runtime.report_io import FolderError, atomic_write, check_result_folder, write_result_folder
    from .runtime.trajectory import SCENARIOS

    log = _log(args.quiet)
    if args.substeps < 1:
        print("sdt-gen: --substeps must be >= 1", file=sys.stderr)
        return EXIT_INPUT
    model = load(args)
    scenarios = check_scenarios(args.scenario if args.scenario is not None else list(SCENARIOS))
    if args.out:                     # the files it will write, checked before the runs
        suffixes = [".csv", "_tracking.png", "_errors_pd_ctc.png"] + (
            ["_errors_jmax_jmin.png"] if args.plant == "lti" else [])
        try:
            check_result_folder(args.out, [sc + sfx for sc in scenarios for sfx in suffixes], args.force,
                                "sdt-gen simulate")
        except FolderError as exc:
            print(f"sdt-gen: {exc}", file=sys.stderr)
            return EXIT_INPUT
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
    warn = []
    for res in results:
        print(f"  {res.name} (A = {res.A:g}, omega_D = {res.omega_d:g} rad/s)")
        for key, run in res.runs.items():
            cells = " ".join(f"{1e3 * v:9.4f}" for v in run.max_abs_error)
            sat = int((run.saturation != 0).sum())
            check = res.checks[key]
            notes = ([f"{sat} periods saturated"] if sat else []) + ([] if check.settled else ["NOT SETTLED"])
            print(f"    {RUN_LABELS[key]:24s} {cells}" + (f"   ({'; '.join(notes)})" if notes else ""))
            warn += [f"{res.name}: {RUN_LABELS[key]}: {p}" for p in check.problems]
        margins = [[c.torque_margin[k] for c in res.checks.values()] for k in range(model.n)]
        cells = " ".join(f"{'n/a':>9s}" if None in m else f"{100 * min(m):9.1f}" for m in margins)
        print(f"    {'torque margin [%]':24s} {cells}   (1 - max |tau_m| / rated, worst run)")
        for x in torque_exceedances(res, model):
            runs = ", ".join(RUN_LABELS[k] for k in x["runs"])
            if x["saturated"]:
                warn.append(f"{res.name}: joint '{x['joint']}': motor torque held at its rating {x['rating']:.4g} "
                            f"N m by saturation in up to {100 * x['saturated_share']:.1f} % of the periods ({runs})")
            else:
                warn.append(f"{res.name}: joint '{x['joint']}': peak motor torque {x['peak']:.4g} N m above its "
                            f"rating {x['rating']:.4g} N m ({runs})")
    for line in warn:
        print(f"sdt-gen: warning: {line}", file=sys.stderr)
    if args.out:                     # the CSV and plots are rendered only when they are to be written
        files = {}
        for res in results:
            files.update(scenario_files(res))
        try:
            write_result_folder(args.out, files, args.force, "sdt-gen simulate")
        except FolderError as exc:
            print(f"sdt-gen: {exc}", file=sys.stderr)
            return EXIT_INPUT
        except OSError as exc:
            print(f"sdt-gen: {exc.filename or args.out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
            return EXIT_INPUT
        log(f"wrote {len(files)} files to {args.out}")
    if args.json:
        atomic_write(args.json, json.dumps(doc, indent=2) + "\n")
        log(f"wrote {args.json}")
    return 0


def cmd_report(args) -> int:
    from .runtime.engine import SimulationError
    from .runtime.report import write_report

    model = load(args)
    try:
        paths = write_report(model, args.motion, args.out, log=_log(args.quiet), force=args.force)
    except (SimulationError, ValueError) as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:             # a parent that is a file, no permission, a full disk
        print(f"sdt-gen: {exc.filename or args.out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
        return EXIT_INPUT
    for p in paths:
        print(p)
    return 0


def cmd_calibrate(args) -> int:
    from .calibrate import CalibrationError, calibrate, read_targets, write_calibrated
    from .model import resolve_model_path
    from .runtime.report_io import atomic_write

    model = load(args)
    if args.write and model.convention == "urdf":
        print(f"sdt-gen: {model.source}: calibrate --write rewrites TOML model files only", file=sys.stderr)
        return EXIT_INPUT
    try:
        targets = (read_targets(model.joint_names, args.target, args.targets)
                   if args.target or args.targets is not None else None)
        cal = calibrate(model, args.motion, targets=targets)
        print(cal.report())
        if args.write:
            path, display = resolve_model_path(args.model)
            text = write_calibrated(path, cal, display)      # validated by the model reader before writing
            atomic_write(path, text)
            _log(args.quiet)(f"wrote {display}; run `sdt-gen --model {args.model}` to regenerate")
    except CalibrationError as exc:
        print(f"sdt-gen: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        print(f"sdt-gen: {args.model}: cannot rewrite the model file ({exc.strerror or exc}); left unchanged",
              file=sys.stderr)
        return EXIT_INPUT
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
    commands = {"generate", "check", "trajectory", "tune", "calibrate", "sil", "simulate", "report", "export"}
    if "--check" in argv:                                  # `sdt-gen --check [opts]`
        argv.remove("--check")
        argv = ["check"] + argv
    if not argv or argv[0] not in commands and argv[0] not in ("-h", "--help"):
        argv = ["generate"] + argv
    args = parser.parse_args(argv)
    from .runtime.trajectory import MotionError

    handlers = {"generate": cmd_generate, "check": cmd_check, "trajectory": cmd_trajectory, "tune": cmd_tune,
                "calibrate": cmd_calibrate, "sil": cmd_sil, "simulate": cmd_simulate, "report": cmd_report,
                "export": cmd_export}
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
