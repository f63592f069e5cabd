"""``sdt-gen``: regenerate, check and use the generated dynamics of a model.

    sdt-gen [generate] [--model NAME|PATH] [--out DIR] [--force] [-q]   write generated/<name>/
    sdt-gen check [--model ...] [--out DIR]                   exit 1 and a diff when stale
    sdt-gen --check                                           the same
    sdt-gen trajectory [--motion typical] [--scenario nominal] [--csv F] [--plot F.png]
    sdt-gen trajectory --cabin coordinated_turn [--csv F] [--plot F.png]   a cabin program (docs/cabin-format.md)
                       [--stretch] [--cues-csv F] [--cues-plot F.png]   margins, time stretching, pilot cues
                       [--perception-csv F]   what the pilot perceives (docs/perception.md), per segment
    sdt-gen trajectory --scenario acc_x50 --time-optimal      the fastest timing within every limit and rating
    sdt-gen tune [--motion typical] [--scenario nominal] [--json F] [--rule paper|everywhere]
    sdt-gen simulate [--scenario ...] [--plant lti|nonlinear] [--out DIR] [--json F]   Figs. 5-9
    sdt-gen report [--out DIR]                                Markdown + HTML report (the SDT: beside the paper's)
    sdt-gen calibrate [--target J=V ...|--targets F] [--write] fit link masses to J_eff,max (SDT: Table 1)
    sdt-gen sil [--motion typical] [--feedforward] [--csv F]  controller + plant in C (software in the loop)
    sdt-gen export --urdf FILE [--model ...] [--force]        the model as URDF (+ FILE's side file)
    sdt-gen sweep STUDY --out DIR [--workers N|--scheduler ADDR]   a parameter study (docs/study-format.md)
    sdt-gen report --study DIR [--out DIR]                    its distributions, worst cases, sensitivities
    sdt-gen readings [--part ...] [--json F] [--out DIR]      every reading of the scaled runs, J_eff(q(t)), sensitivity
    sdt-gen motion --out F.toml [--model ...] [--fraction 0.5] [--period S] [--force]   a safe motion from the limits
    sdt-gen identify --model M --data LOG.csv --out M_identified.toml [--cutoff HZ] [--json F]   fit the
                     base parameters to a logged motion; a physically consistent model (docs/identify.md)

``--model robot.urdf`` reads a URDF, with ``--base LINK``, ``--tip LINK`` and
``--actuators FILE`` (the side file) wherever ``--model`` is accepted.

Exit codes: 0 success, 1 stale output (check), 2 bad input (model, URDF, motion or
side file, an option, an output path, a generated folder that fails its manifest,
a closed loop that diverges), 3 a build failure (no C compiler, or it failed),
4 an internal error (a bug: please report it with the command line).

Errors are one line each on stderr, ``sdt-gen: <what and where>``, without a
traceback; a model or motion file gets one line per problem, each naming the file.
Warnings are one line each too.  ``SDT_SYM_DEBUG=1`` adds the traceback.
Numeric options are range-checked when parsed (``--substeps`` 1 to 1000,
``--mass-scale`` in (0, 100], ``--encoder-counts`` 0 to 2^32, all finite), and
output files (``--csv``, ``--json``, ``--plot``, ``--urdf``) are checked before any
computation: not a folder, in an existing writable folder, not one of the input
files.  Input files must be regular files of at most 32 MiB (a device or a pipe
could block or never end).  Misspelt commands, options and choices get a "did you mean".

``generate`` compiles in a temporary folder and then renames it into place; it
replaces only an empty folder or its own output for the same model (``--force``:
another model's, or edited generated files), never a file its manifest does not
list, a name it does not write for the model, or the model file it reads.
``simulate --out`` and ``report --out`` overwrite only files they recorded writing
(``sdt-gen-files.json``), others with ``--force``; a symbolic link at a name they
write, the record's included, is refused even then (nothing is written through a
link), and a run killed while writing leaves a folder the next run takes over.
"""
from __future__ import annotations

import argparse
import contextlib
import difflib
import math
import os
import re
import stat
import sys
import tempfile
import warnings
import time
from pathlib import Path

from sdt_sym.model.joints import csv_columns
from sdt_sym.model.robot import InputError, bundled_models, load_model

EXIT_STALE, EXIT_INPUT, EXIT_BUILD, EXIT_INTERNAL = 1, 2, 3, 4
COMMANDS = ("generate", "check", "trajectory", "tune", "sil", "simulate", "report", "calibrate", "export", "sweep",
            "readings", "motion", "excite", "identify", "cue")
#: Set to 1 to get the traceback with an error.
DEBUG_ENV = "SDT_SYM_DEBUG"
SUBSTEPS = (1, 1000)              # RK4 steps per interpolation period
MASS_SCALE_MAX = 100.0
ENCODER_COUNTS_MAX = 2.0 ** 32    # counts per motor revolution of a 32-bit encoder


class CommandError(Exception):
    """A command's failure as ``main`` shows it: ``lines`` on stderr, each as ``sdt-gen: <line>``, and
    ``exit_code`` (2 bad input unless given: 1 stale output, 3 a build failure, 130 interrupted).  Every
    command raises it, or another exception :func:`describe_error` maps, rather than printing an error
    and returning an exit code itself: ``main`` is the one place errors become messages and codes."""

    def __init__(self, *lines: str, exit_code: int = EXIT_INPUT):
        super().__init__(" | ".join(str(line) for line in lines))
        self.lines = [str(line) for line in lines]
        self.exit_code = exit_code


def _shown(text: str, limit: int = 80) -> str:
    """A user's string as it can be shown in a one-line message: as it is when printable and short, else
    quoted with its control characters escaped and cut to ``limit`` characters."""
    text = str(text)
    if text.isprintable() and text == text.strip() and 0 < len(text) <= limit:
        return text
    return repr(text if len(text) <= limit else text[:limit] + "...")


def _one_line(text: str) -> str:
    """A message as one line: its lines joined by " | ", other control characters escaped."""
    text = " | ".join(part.strip() for part in str(text).splitlines() if part.strip())
    return re.sub(r"[\x00-\x1f\x7f]", lambda m: repr(m.group())[1:-1], text)


def _did_you_mean(word: str, candidates, quote: str = "'") -> str:
    """`` (did you mean 'x'?)`` for the closest candidate (or the only one ``word`` begins), else ''."""
    candidates = [str(c) for c in candidates]
    near = [c for c in candidates if c.startswith(str(word))] if len(str(word).lstrip("-")) >= 2 else []
    if len(near) != 1:
        near = difflib.get_close_matches(str(word), candidates, n=1)
    return f" (did you mean {quote}{near[0]}{quote}?)" if near else ""


class _Parser(argparse.ArgumentParser):
    """argparse with sdt-gen's conventions: every error is one line and exit 2, with a "did you mean"."""

    subcommands: dict[str, argparse.ArgumentParser] = {}     # set on the top-level parser by build_parser

    def error(self, message):
        m = re.fullmatch(r"argument ([^:]+): (.*)", message, re.S)
        if m:                                  # "argument --substeps: must be >= 1" -> "--substeps must be >= 1"
            message = f"{m.group(1)} {m.group(2)}"
        elif message.startswith("the following arguments are required"):
            message += f" (see `{self.prog} --help`)"
        sys.stderr.write(f"sdt-gen: {_one_line(message)}\n")
        raise SystemExit(EXIT_INPUT)

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            names = [str(c) for c in action.choices]
            shown = f"'{value}'" if str(value).isprintable() and len(str(value)) <= 80 else _shown(value)
            raise argparse.ArgumentError(action, f"{shown} is not one of {', '.join(names)}"
                                                 f"{_did_you_mean(value, names)}")

    def parse_args(self, args=None, namespace=None):
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            self.error(self._unknown(ns, extras))
        return ns

    def _unknown(self, ns, extras: list[str]) -> str:
        """One line for arguments that no option took, with the closest option or command."""
        sub = self.subcommands.get(getattr(ns, "command", None), self)
        options = sorted({s for a in sub._actions for s in a.option_strings if s.startswith("--")})
        flags = [e for e in extras if e.startswith("-") and len(e) > 1]
        if not flags:
            word = extras[0]
            hint = _did_you_mean(word, COMMANDS)
            if word in COMMANDS:
                hint = f" (the command goes first: sdt-gen {word} ...)"
            elif hint:
                hint = f"{hint[:-2]}, which goes first?)"
            return f"unexpected argument {_shown(word)} for `{sub.prog}`{hint}"
        parts = [self._option_hint(f.split("=", 1)[0], options, sub) for f in flags]
        return (f"unknown option{'s' if len(parts) > 1 else ''} {', '.join(parts)} for `{sub.prog}` "
                f"(see `{sub.prog} --help`)")

    def _option_hint(self, flag: str, options: list[str], sub) -> str:
        """``--scenarion (did you mean --scenario?)``; for an option of other commands, which ones."""
        hint = _did_you_mean(flag, options, "")
        if not hint and flag.startswith("--"):
            where = {}
            for name, p in self.subcommands.items():
                for a in p._actions:
                    for o in a.option_strings:
                        if o.startswith("--") and p is not sub:
                            where.setdefault(o, []).append(name)
            near = _did_you_mean(flag, sorted(where), "")
            if flag in where:
                hint = f" ({flag} is an option of {', '.join(where[flag])})"
            elif near:
                opt = near[len(" (did you mean "):-2]
                hint = f" (did you mean {opt}, an option of {', '.join(where[opt])}?)"
        return f"{_shown(flag)}{hint}"


# ------------------------------------------------------------------ option types: one line when wrong
def int_in(lo: int, hi: int):
    """An argparse ``type=``: an integer in ``lo..hi``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, not {_shown(text)}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi}, not {_shown(text)}")
        return value
    parse.__name__ = "integer"
    return parse


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def float_in(lo: float, hi: float, lo_open: bool = False):
    """An argparse ``type=``: a finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, not {_shown(text)}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, not {_shown(text)}")
        if lo_open and value <= lo:
            raise argparse.ArgumentTypeError(
                f"must be {'positive' if lo == 0 else f'> {_num(lo)}'}, not {_shown(text)}")
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be >= {_num(lo)}, not {_shown(text)}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {_num(hi)}, not {_shown(text)}")
        return value
    parse.__name__ = "number"
    return parse


def _probe_folder(folder: Path) -> str | None:
    """Why no file can be created in ``folder`` (None if one can): tried, not guessed from mode bits."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".sdt-gen-probe.", dir=folder)
    except OSError as exc:
        return f"cannot write in the folder {_shown(folder)} ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(tmp)
    return None


def output_file_problem(path: Path, suffix: str | None = None) -> str | None:
    """Why ``path`` cannot take a result file (None if it can): a folder, a missing or read-only folder,
    a read-only file, a special file, a wrong suffix."""
    if str(path) in ("", "."):
        return "names no file"
    if suffix and path.suffix.lower() != suffix:
        return f"the file name must end in {suffix}"
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        return "a part of the path is a file, not a folder"
    except OSError as exc:
        return exc.strerror or str(exc)
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            return "is a folder, not a file"
        if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):          # /dev/null, /dev/stdout
            return None if os.access(path, os.W_OK) else "is not writable"
        if not stat.S_ISREG(st.st_mode):
            return "is a special file, not a regular file"
        if not os.access(path, os.W_OK):
            return "the file is read-only"
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    folder = target.parent
    if not folder.exists():
        return f"the folder {_shown(folder)} does not exist"
    if not folder.is_dir():
        return f"{_shown(folder)} is not a folder"
    return _probe_folder(folder)


def output_folder_problem(path: Path) -> str | None:
    """Why ``path`` cannot be made or written as an output folder (None if it can)."""
    if str(path) == "":
        return "names no folder"
    p = Path(path)
    if p.exists():
        return _probe_folder(p) if p.is_dir() else "is a file, not a folder"
    ancestor = p.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{_shown(ancestor)} is a file, not a folder"
    return _probe_folder(ancestor)


def require_output_file(path: Path, option: str) -> None:
    """Raise ValueError (exit 2, one line) when ``option`` could not write ``path``: checked before the work."""
    problem = output_file_problem(Path(path))
    if problem:
        raise ValueError(f"{option} {_shown(path)}: {problem}")


def output_file(suffix: str | None = None):
    """An argparse ``type=``: a path a result file can be written to, checked before any computation."""
    def parse(text: str) -> Path:
        problem = output_file_problem(Path(text), suffix)
        if problem:
            raise argparse.ArgumentTypeError(f"{_shown(text)}: {problem}")
        return Path(text)
    parse.__name__ = "file"
    return parse


def output_folder(text: str) -> Path:
    """An argparse ``type=``: a folder that exists and is writable, or can be created."""
    problem = output_folder_problem(Path(text))
    if problem:
        raise argparse.ArgumentTypeError(f"{_shown(text)}: {problem}")
    return Path(text)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="sdt", help="bundled model name or model file, .toml or .urdf (default: sdt)")
    p.add_argument("--base", default=None, metavar="LINK", help="URDF: the chain's base link (default: the root)")
    p.add_argument("--tip", default=None, metavar="LINK", help="URDF: the chain's tip link (default: the only leaf)")
    p.add_argument("--actuators", default=None, metavar="FILE",
                   help="URDF: side file with actuators, limits, omega_r and points (TOML)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def _motion_options(p: argparse.ArgumentParser) -> None:
    from sdt_sym.model.motion import SCENARIOS

    _motion_arg(p)
    p.add_argument("--scenario", default="nominal", choices=list(SCENARIOS))


def _motion_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--motion", default=None, help="bundled motion name or motion file (default: typical, the "
                   "SDT's; `sdt-gen motion` writes one for any model)")


def _natural_frequency_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--natural-frequency", type=float_in(0.0, 1e6, lo_open=True), default=None, metavar="RAD_S",
                   help="omega_r of eq. (8), the lowest structural frequency, rad/s (default: the model's "
                        "[structure] lowest_natural_frequency; without one it is estimated, with a warning)")


def build_parser() -> argparse.ArgumentParser:
    from sdt_sym.model.motion import SCENARIOS

    parser = _Parser(prog="sdt-gen", description="Symbolic dynamics code generator for serial manipulators.",
                     epilog="Exit codes: 0 ok, 1 stale (check), 2 bad input, 3 build failure, 4 internal error. "
                            f"{DEBUG_ENV}=1 adds tracebacks to errors.")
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
    p.add_argument("--csv", type=output_file(),
                   help="write t_s, q_<joint>_<unit>, qd_<joint>_<unit>_s, qdd_<joint>_<unit>_s2 (unit rad or m; "
                        "with --cabin also roll_L_rad, pitch_L_rad, heading_L_rad, g_command_g, g_level_g)")
    p.add_argument("--plot", type=output_file(".png"), help="write the q, qd, qdd plot (PNG, a .png file)")
    p.add_argument("--strict", action="store_true", help="exit 2 when a limit or rating is exceeded")
    p.add_argument("--cabin", default=None, metavar="FILE_OR_NAME",
                   help="plan a cabin program (attitude and G level, docs/cabin-format.md) instead of --motion")
    _cue_options(p)
    p = sub.add_parser("tune", help="effective inertias and PD gains (the SDT: beside the paper's Table 1)")
    _common(p)
    _motion_options(p)
    _natural_frequency_arg(p)
    p.add_argument("--rule", default="paper", choices=["paper", "everywhere"],
                   help="K_P from J_eff,max (eq. 8, paper) or from J_eff,min (omega_n <= omega_r/2 everywhere)")
    p.add_argument("--json", type=output_file(), help="write the tuning as JSON")
    p.add_argument("--no-worst-case", action="store_true", help="skip the search over the whole joint range")
    p = sub.add_parser("sil", help="run the generated controller against the generated plant in C")
    _common(p)
    _motion_options(p)
    _natural_frequency_arg(p)
    p.add_argument("--feedforward", action="store_true", help="computed torque: add T^_L of eq. (3)")
    p.add_argument("--substeps", type=int_in(*SUBSTEPS), default=1,
                   help="RK4 steps per interpolation period, 1 to 1000 (default 1)")
    p.add_argument("--csv", type=output_file(), help="write t_s, e_<joint>_<unit>, tau_m_<joint>_Nm, saturation_mask per period")
    from sdt_sym.files import RECORD as RESULT_RECORD

    p = sub.add_parser("simulate", help="closed loop, PD against computed torque (the paper's Figs. 5-9)")
    _common(p)
    _motion_arg(p)
    _natural_frequency_arg(p)
    p.add_argument("--scenario", nargs="+", default=None, metavar="NAME", choices=list(SCENARIOS),
                   help="nominal, vel_x20, acc_x50 (default: all three)")
    p.add_argument("--plant", default="lti", choices=["lti", "nonlinear"],
                   help="lti: eq. (5) per joint, the paper's; nonlinear: the coupled chain, discrete controller, "
                        "saturation (default: lti)")
    p.add_argument("--mass-scale", type=float_in(0.0, MASS_SCALE_MAX, lo_open=True), default=1.0,
                   help="nonlinear plant: link masses and inertias times this, in (0, 100]; the controller keeps "
                        "the model's")
    p.add_argument("--plant-model", default=None, metavar="NAME|PATH",
                   help="nonlinear plant: another model file with the same joints as the plant (a payload, other "
                        "mass properties); the controller keeps --model's")
    p.add_argument("--encoder-counts", type=float_in(0.0, ENCODER_COUNTS_MAX), default=0.0,
                   help="nonlinear plant: motor encoder counts per revolution, 0 to 2^32 (default 0: exact readings)")
    p.add_argument("--substeps", type=int_in(*SUBSTEPS), default=1,
                   help="RK4 steps per interpolation period, 1 to 1000 (default 1)")
    p.add_argument("--out", type=output_folder, help="write <scenario>.csv and the plots (PNG) here: a new folder or "
                   f"one sdt-gen wrote results into (it records them in {RESULT_RECORD})")
    p.add_argument("--force", action="store_true",
                   help="overwrite files in --out that sdt-gen did not write, or that changed since")
    p.add_argument("--json", type=output_file(), help="write the summary as JSON")
    p = sub.add_parser("report", help="Markdown and HTML report of the tuning and the closed-loop runs "
                                      "(the SDT: beside the paper's results)")
    _common(p)
    _motion_arg(p)
    _natural_frequency_arg(p)
    p.add_argument("--out", type=output_folder, default="report",
                   help="output folder (default: report/): a new folder or one sdt-gen wrote results into "
                        f"(it records them in {RESULT_RECORD})")
    p.add_argument("--force", action="store_true",
                   help="overwrite files in --out that sdt-gen did not write, or that changed since")
    p.add_argument("--study", type=Path, default=None, metavar="DIR",
                   help="report on the sweep in DIR instead: study.md and PNGs in --out")
    p.add_argument("--flight", default=None, metavar="FILE_OR_NAME",
                   help="add a motion-cueing section: the classical washout of this flight (docs/flight-format.md), "
                        "its perception score and closed loop")
    p = sub.add_parser("cue", help="motion cueing: a flight (docs/flight-format.md) to an SDT trajectory, its "
                                   "perception score and its nonlinear closed loop")
    _common(p)
    p.add_argument("flight", metavar="FLIGHT", help="flight file (.csv) or bundled flight name")
    p.add_argument("--method", default="washout", choices=["washout", "optimal", "mpc"],
                   help="classical washout (default), optimal or model-predictive cueing")
    p.add_argument("--washout", default=None, metavar="FILE",
                   help="washout parameters (TOML, the keys of sdt_sym.control.cueing.WashoutParameters)")
    p.add_argument("--prerun", default=None, metavar="SECONDS",
                   help="optimal and mpc: the pre-run before the flight, from the boarding pose at rest, in "
                        "[0, 600] s (default 120; 0: none, the flight starts at rest; docs/cueing.md)")
    p.add_argument("--out", type=output_folder, required=True,
                   help="write trajectory.csv, the perceived-against-flight plots (PNG) and score.json here: a new "
                        f"folder or one sdt-gen wrote results into (it records them in {RESULT_RECORD})")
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
    p.add_argument("--urdf", type=output_file(".urdf"), required=True, metavar="FILE",
                   help="the URDF to write; its side file is FILE's name with .actuators.toml for .urdf")
    p.add_argument("--force", action="store_true", help="overwrite files that sdt-gen export did not write")
    p = sub.add_parser("identify", help="identify the base parameters from a logged motion and write the physically "
                                        "consistent model (docs/identify.md)")
    _common(p)
    p.add_argument("--data", required=True, metavar="LOG.csv",
                   help="the log: t, q_<joint> (qd_, qdd_ optional), tau_<joint> or tau_m_<joint> (docs/identify.md)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE",
                   help="the identified model: .toml for a TOML model (its comments and layout kept), .urdf for a "
                        "URDF (with its side file)")
    p.add_argument("--cutoff", type=float_in(0.0, 1e6), default=None, metavar="HZ",
                   help="cut-off of the zero-phase low-pass filter, Hz (default 10; 0: no filter, the log must then "
                        "give qd_ and qdd_)")
    p.add_argument("--holdout", type=float_in(0.0, 0.9), default=None, metavar="F",
                   help="share of the log's rows, its last ones, kept out of the fit to measure the prediction "
                        "error (default 0.2)")
    p.add_argument("--json", type=output_file(".json"), default=None, metavar="F",
                   help="the estimates, standard deviations and held-out errors as JSON")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p = sub.add_parser("motion", help="write a safe point-to-point motion file from the model's limits and ratings")
    _common(p)
    p.add_argument("--out", type=output_file(".toml"), required=True, metavar="FILE",
                   help="the motion file to write (.toml, docs/motion-format.md)")
    p.add_argument("--fraction", type=float_in(0.0, 1.0, lo_open=True), default=None, metavar="F",
                   help="share of every joint's speed and acceleration limits the moves use, in (0, 1] (default 0.5)")
    p.add_argument("--period", type=float_in(1e-6, 1.0), default=None, metavar="S",
                   help="interpolation period of the motion, s (default: at most 0.001, short enough for a stable "
                        "discrete PD that holds the robot's weight)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p = sub.add_parser("excite", help="write an excitation motion for parameter identification: Fourier series "
                                      "optimised for the base regressor's condition number (docs/identification.md)")
    _common(p)
    p.add_argument("--duration", type=float_in(0.1, 3600.0), required=True, metavar="S",
                   help="the motion's duration and the series' base period, s (0.1 to 3600)")
    p.add_argument("--out", type=output_file(".toml"), required=True, metavar="FILE",
                   help="the motion file to write (.toml, docs/motion-format.md, \"Fourier joints\")")
    p.add_argument("--harmonics", type=int_in(1, 20), default=5, metavar="L",
                   help="harmonics per joint, 1 to 20 (default 5)")
    p.add_argument("--period", type=float_in(1e-6, 1.0), default=0.001, metavar="S",
                   help="interpolation period of the motion, s (default 0.001)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p = sub.add_parser("sweep", help="run a parameter study of the closed loop (docs/study-format.md)")
    p.add_argument("study", metavar="STUDY", help="study file (TOML) or the name of a bundled study")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="results folder: parts/ as they arrive, then results.parquet; rerun to resume")
    p.add_argument("--workers", type=int_in(1, 1024), default=None, help="local worker processes (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running Dask scheduler, tcp://host:port")
    p.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    p.add_argument("--csv", action="store_true", help="also write results.csv")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    _readings_parser(sub)
    parser.subcommands = dict(sub.choices)
    return parser


# ------------------------------------------------------------------ sdt-gen readings
def _readings_parser(sub) -> None:
    from sdt_sym.files import RECORD as RESULT_RECORD
    from sdt_sym.paper.findings import PARTS

    p = sub.add_parser("readings", help="the scaled runs under every reading of x20 and x50, the J_eff(q(t)) "
                                        "actuator of Fig. 6, the sensitivity to the mass properties")
    _common(p)
    _motion_arg(p)
    p.add_argument("--part", nargs="+", choices=list(PARTS), default=list(PARTS), metavar="PART",
                   help=f"what to compute: {', '.join(PARTS)} (default: all; sensitivity generates model copies)")
    p.add_argument("--json", type=output_file(), help="write the numbers as JSON")
    p.add_argument("--out", type=output_folder, help="write readings.md, readings.json and the plots here: a new "
                   f"folder or one sdt-gen wrote results into (it records them in {RESULT_RECORD})")
    p.add_argument("--force", action="store_true",
                   help="overwrite files in --out that sdt-gen did not write, or that changed since")


def cmd_readings(args) -> int:
    from sdt_sym.files import FolderError, atomic_write, check_result_folder, write_result_folder
    from sdt_sym.paper.findings import file_names, json_document, study

    require_compiler("readings")
    parts = list(dict.fromkeys(args.part))
    if args.out:
        try:
            check_result_folder(args.out, file_names(parts), args.force, "sdt-gen readings")
        except FolderError as exc:
            raise CommandError(f"{exc}")
    model = load(args)
    prog = _load_program(args, model)
    doc, md, plots = study(model, prog, parts, log=_log(args.quiet))
    sys.stdout.write(md)
    text = json_document(doc)
    if args.out:
        try:
            write_result_folder(args.out, {"readings.md": md, "readings.json": text, **plots}, args.force,
                                "sdt-gen readings")
        except FolderError as exc:
            raise CommandError(f"{exc}")
        _log(args.quiet)(f"wrote {2 + len(plots)} files to {args.out}")
    if args.json:
        atomic_write(args.json, text)
        _log(args.quiet)(f"wrote {args.json}")
    return 0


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
    from sdt_sym.runtime.build import BuildError, build_extension, compiler
    from sdt_sym.codegen.emit import OutputError, check_replaceable, render, write_output
    from sdt_sym.files import shown
    from sdt_sym.model.robot import resolve_model_path

    log = _log(args.quiet)
    t0 = time.perf_counter()
    model = load(args)
    out = args.out or Path("generated") / model.name
    protect = [resolve_model_path(args.model)[0], args.actuators]      # the files this run reads
    try:
        check_replaceable(out, model.name, protect, args.force)        # before minutes of derivation
    except OutputError as exc:
        raise CommandError(f"{exc}")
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
        raise CommandError(f"{exc}")
    except OSError as exc:             # a parent that is a file, no permission, a full disk: nothing replaced
        raise CommandError(f"{shown(exc.filename or out)}: cannot write the output ({exc.strerror or exc}); the "
              "previous output is left as it was")
    except BuildError as exc:
        raise CommandError(f"{shown(out)}: {shown(exc)}; the previous output is left as it was", exit_code=EXIT_BUILD)
    if built:
        log(f"compiled in {built[1]:.2f} s ({built[0].name}, cached)")
    log(f"wrote {len(files)} files to {out}")
    log(f"done in {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_check(args) -> int:
    from sdt_sym.codegen.emit import check_output

    model = load(args)
    out = args.out or Path("generated") / model.name
    result = check_output(model, out, log=_log(args.quiet), closed_form=args.closed_form)
    if result.fresh:
        _log(args.quiet)(f"{out} is up to date")
        return 0
    sys.stdout.write(result.diff)
    raise CommandError(f"{out} is stale: run `sdt-gen --model {args.model}` (add --force if you edited the "
          "generated files)", exit_code=EXIT_STALE)


def require_compiler(command: str) -> None:
    """Raise BuildError (exit 3) at once when there is no working C compiler: ``command`` runs compiled C."""
    from sdt_sym.runtime.build import BuildError, compiler_id, compiler

    cc = compiler()
    if cc is None:
        raise BuildError(f"no C compiler found (set CC or install gcc): `sdt-gen {command}` runs compiled C")
    compiler_id(cc)                    # runs `cc --version` (cached): BuildError if it does not run


def _load_program(args, model):
    """The motion program of ``--motion`` for the model's joints, warning when written for another model."""
    from sdt_sym.model.motion import load_motion

    from sdt_sym.model.motion import MotionError

    limits = {j.name: j.q_limits for j in model.joints}
    try:
        prog = load_motion(args.motion, model.joint_names, limits)
    except MotionError:
        if getattr(args, "motion_given", True):
            raise
        raise MotionError([f"sdt-gen {args.command}: model '{model.name}' has no motion: the default --motion "
                           "typical is the SDT's; pass --motion FILE (docs/motion-format.md), or write one from "
                           f"the model's limits with `sdt-gen motion {_model_options(args)} --out motion.toml`"
                           ]) from None
    if prog.model and prog.model != model.name:
        print(f"sdt-gen: warning: motion '{prog.name}' is written for model '{prog.model}', not "
              f"'{model.name}'", file=sys.stderr)
    return prog


def _model_options(args) -> str:
    """``--model M`` with the ``--base``, ``--tip`` and ``--actuators`` given, for a command to advise."""
    return " ".join(f"--{k} {_shown(str(v), 300)}" for k, v in (("model", args.model), ("base", getattr(args, "base", None)),
                                                           ("tip", getattr(args, "tip", None)),
                                                           ("actuators", getattr(args, "actuators", None)))
                    if v is not None)


def _with_structure(args, model, dyn, traj):
    """The model with omega_r: ``--natural-frequency``, else the model's own, else an estimate
    (:func:`sdt_sym.control.motions.estimate_natural_frequency`) with a warning saying its basis."""
    import dataclasses

    given = getattr(args, "natural_frequency", None)
    if given is not None:
        args.omega_r_source = "--natural-frequency"
        return dataclasses.replace(model, lowest_natural_frequency=given)
    if model.lowest_natural_frequency is not None:
        args.omega_r_source = "the model's [structure] lowest_natural_frequency"
        return model
    from sdt_sym.control.motions import estimate_natural_frequency

    est = estimate_natural_frequency(model, dyn, traj)
    args.omega_r_source = f"estimated: {est.basis}"
    print(f"sdt-gen: warning: {model.source}: no [structure] lowest_natural_frequency: omega_r estimated as "
          f"{est.omega_r:.4g} rad/s, {est.basis}", file=sys.stderr)
    return dataclasses.replace(model, lowest_natural_frequency=float(f"{est.omega_r:.6g}"))


def _load_motion(args, model):
    from sdt_sym.model.motion import sample

    prog = _load_program(args, model)
    return prog, sample(prog, model.joint_names, args.scenario)


def cmd_trajectory(args) -> int:
    from sdt_sym.control.generated import dynamics_for

    if args.cabin is not None:
        return _cabin_trajectory(args)
    if args.perception_csv:
        raise CommandError("--perception-csv needs --cabin: the perception model reads the pilot's head frame from a "
              "cabin program")
    log = _log(args.quiet)
    model = load(args)
    _check_head_frame(args, model)
    prog, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    traj = _stretch_and_cues(args, model, prog, traj, dyn, log)
    sc = traj.scenario
    log(f"{prog.name} / {sc.name} (velocity limits x{sc.velocity_scale:g}, acceleration limits "
        f"x{sc.acceleration_scale:g}, end points kept): {traj.duration:.3f} s, {len(traj.t)} samples "
        f"at {1000 * traj.period:g} ms")
    columns = (_joint_columns(model), [traj.q, traj.qd, traj.qdd])
    return _report_trajectory(args, model, traj, dyn, f"{prog.source} ({sc.name})", columns, log)


def _cabin_trajectory(args) -> int:
    """``trajectory --cabin``: plan a cabin program; a gimbal lock on the way is bad input (exit 2)."""
    from sdt_sym.control.cabin import CABIN_COLUMNS, LOCK_MARGIN, plan_cabin
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.model.cabin import CabinError, load_cabin_program

    if args.motion != "typical" or args.scenario != "nominal":
        raise CommandError("--cabin plans its own motion: drop --motion and --scenario")
    log = _log(args.quiet)
    model = load(args)
    _check_head_frame(args, model)
    prog = load_cabin_program(args.cabin)
    if prog.model and prog.model != model.name:
        print(f"sdt-gen: warning: cabin program '{prog.name}' is written for model '{prog.model}', not "
              f"'{model.name}'", file=sys.stderr)
    traj = plan_cabin(model, prog)
    dyn = dynamics_for(model)
    if not traj.gimbal_lock:
        traj = _stretch_and_cues(args, model, prog, traj, dyn, log,
                                 plan=lambda stretch: plan_cabin(model, prog, stretch=stretch or None),
                                 label=f"cabin program '{prog.name}'")
    if traj.gimbal_lock:
        lines = []
        for t, att in traj.gimbal_lock:
            k, name = next(((i, n) for i, n, a, b, _ in traj.segments if a <= t < b), traj.segments[-1][:2])
            where = f"segment {k + 1}" + ("" if name == f"segment {k + 1}" else f" '{name}'")
            r, p, h = (math.degrees(x) for x in att)
            lines.append(f"{prog.source}: {where}: roll, pitch: unreachable attitude at t = {t:.6g} s: roll {r:.6g}, "
                         f"pitch {p:.6g}, heading {h:.6g} deg is within {math.degrees(LOCK_MARGIN):g} deg of gimbal "
                         "lock (the pitch axis along the yaw axis)")
        raise CabinError(lines)
    seg_text = ", ".join(f"{name} {kind} {b - a:.3g} s" for _, name, a, b, kind in traj.segments)
    log(f"{prog.name}: {traj.duration:.3f} s, {len(traj.t)} samples at {1000 * traj.period:g} ms; branch "
        f"{traj.branch}; peak G {traj.g_level.max():.4g}; forward kinematics within {traj.fk_error:.2g}; {seg_text}")
    columns = (_joint_columns(model) + list(CABIN_COLUMNS),
               [traj.q, traj.qd, traj.qdd, traj.attitude, traj.g_command, traj.g_level])
    per = _perception_report(args, model, traj, dyn, log)
    rc = _report_trajectory(args, model, traj, dyn, prog.source, columns, log)
    if rc == 0 and per is not None and args.perception_csv:
        from sdt_sym.control.perception import perception_csv
        from sdt_sym.files import atomic_write

        atomic_write(args.perception_csv, perception_csv(per))
        log(f"wrote {args.perception_csv}")
    return rc


def _perception_report(args, model, traj, dyn, log):
    """``trajectory --cabin``: per segment, what the perception model (docs/perception.md) says the pilot
    perceives, on stderr; returns the model's output for ``--perception-csv`` (None, with a note, for a
    model whose head point names no head frame; with ``--perception-csv`` that is bad input, exit 2)."""
    from sdt_sym.control.cues import head_frame
    from sdt_sym.control.perception import cabin_perception, classify_perception, perception_lines

    try:
        head_frame(model)
    except ValueError as exc:
        if args.perception_csv:
            raise
        log(f"perception: not reported: {exc}")
        return None
    per = cabin_perception(model, dyn, traj)
    th = ", ".join(f"{math.degrees(x):.3g}" for x in per.params.rotation_threshold)
    log("perception (docs/perception.md; head frame: roll right side down, pitch nose up, rates about x forward, "
        f"y right, z down; detected: a perceived roll, pitch, yaw rate over {th} deg/s, or the perceived vertical "
        f"moved over {math.degrees(per.params.tilt_threshold):.3g} deg within the segment):")
    for line in perception_lines(classify_perception(per, traj.segments)):
        log(f"  {line}")
    return per


def _joint_columns(model) -> list[str]:
    """The joint columns of a trajectory CSV: q, qd, qdd per joint, each naming its unit."""
    return [c for order, x in enumerate(("q", "qd", "qdd")) for c in csv_columns(x, model.joints, order)]


def _report_trajectory(args, model, traj, dyn, source: str, columns, log) -> int:
    """What ``sdt-gen trajectory`` says and writes about a sampled motion, joint-space or cabin:
    the per-joint ranges, the limits and ratings it exceeds (exit 2 with ``--strict``), the CSV
    (``t`` and ``columns`` = (names, arrays), shortest exact decimals) and the plot."""
    import numpy as np

    from sdt_sym.control.feasibility import check_limits
    from sdt_sym.files import atomic_write

    print(f"{'joint':12s} {'q min':>9s} {'q max':>9s} {'|qd| max':>9s} {'|qdd| max':>10s}   [rad, rad/s, rad/s^2]")
    for k, name in enumerate(model.joint_names):
        print(f"{name:12s} {traj.q[:, k].min():9.4f} {traj.q[:, k].max():9.4f} {np.abs(traj.qd[:, k]).max():9.4f} "
              f"{np.abs(traj.qdd[:, k]).max():10.4f}")
    violations = check_limits(traj, model, dyn)
    if violations and args.strict:
        raise CommandError(*(f"error: {source}: {v}" for v in violations))
    for v in violations:
        print(f"sdt-gen: warning: {source}: {v}", file=sys.stderr)
    if args.csv:
        header = ",".join(["t_s"] + columns[0])
        data = np.column_stack([traj.t, *columns[1]])
        atomic_write(args.csv, "\n".join([header] + [",".join(map(repr, row)) for row in data.tolist()]) + "\n")
        log(f"wrote {args.csv}")
    if args.plot:
        from sdt_sym.report.plots import plot_trajectory

        atomic_write(args.plot, plot_trajectory(traj))
        log(f"wrote {args.plot}")
    return 0


# ------------------------------------------------------------------ trajectory: pilot cues and time stretching
def _cue_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stretch", action="store_true",
                   help="slow down the segments that exceed a joint limit or motor rating, each by its own "
                        "time factor, until every one holds (exit 2 when a segment cannot be made feasible); "
                        "prints the factors and per joint the load (peak / rating) and the margin (1 - load)")
    p.add_argument("--time-optimal", action="store_true",
                   help="the fastest timing of the motion's path that keeps every joint limit and motor rating "
                        "(sdt_sym.control.timing; joint-space motions): slowed only where the motors cannot "
                        "follow, the nominal timing kept elsewhere (exit 2 when no timing can make it feasible)")
    p.add_argument("--cues-csv", type=output_file(), metavar="F",
                   help="write the pilot cues at the head point in its head frame H (x forward, y right, z head "
                        "to seat): Gx, Gy, Gz [g] (+Gz headward, +1 at rest), G level [g], onset rate [g/s], roll, "
                        "pitch, yaw rates [deg/s] and accelerations [deg/s^2]")
    p.add_argument("--cues-plot", type=output_file(".png"), metavar="F",
                   help="plot the pilot cues with the perception thresholds, sub-threshold segments shaded (PNG)")
    p.add_argument("--perception-csv", type=output_file(), metavar="F",
                   help="with --cabin: write what the perception model perceives (docs/perception.md), head frame: "
                        "actual and perceived rates [deg/s], G vector [g], perceived vertical, roll and pitch "
                        "[deg] of the G vector, the perceived and the true vertical, detection per canal")


def _check_head_frame(args, model) -> None:
    """``--cues-csv``, ``--cues-plot``: the model's head point and head frame, one line (exit 2) before any work."""
    if args.cues_csv or args.cues_plot:
        from sdt_sym.control.cues import head_frame

        head_frame(model)


def _margin_table(margins) -> None:
    """``--stretch`` and ``--time-optimal``: per joint and limit, the peak, the rating, the load and the
    margin (``Margin.load``, ``Margin.margin``) and the time of the peak."""
    print(f"{'joint':12s} {'limit':12s} {'peak':>10s} {'rating':>10s} {'load [%]':>9s} {'margin [%]':>10s} "
          f"{'t [s]':>9s}   (load = peak / rating, margin = 1 - load)")
    for m in margins:
        print(f"{m.joint:12s} {m.kind:12s} {m.peak:10.4g} {m.limit:10.4g} {100 * m.load:9.1f} "
              f"{100 * m.margin:10.1f} {m.time:9.3f}")


def _stretch_and_cues(args, model, prog, traj, dyn, log, plan=None, label=None):
    """``--stretch``, ``--time-optimal``, ``--cues-csv``, ``--cues-plot`` of ``sdt-gen trajectory``: the motion,
    stretched or timed when asked.

    ``plan(stretch)`` plans the motion with per-segment time factors (default: the joint-space
    program's planner); ``label`` names the motion in the plot's title."""
    if not (args.stretch or args.time_optimal or args.cues_csv or args.cues_plot):
        return traj
    cabin = plan is not None
    import numpy as np

    from sdt_sym.control.feasibility import check_limits, program_planner, stretch_until_feasible
    from sdt_sym.files import atomic_write

    if plan is None:
        plan = program_planner(prog, model.joint_names, traj.scenario)
        label = f"motion '{prog.name}', scenario '{traj.scenario.name}'"
    _check_head_frame(args, model)
    if args.stretch and args.time_optimal:
        raise ValueError("--stretch and --time-optimal are two timings: give one")
    fourier = [jp.name for jp in getattr(prog, "joints", ()) if getattr(jp, "fourier", None) is not None]
    if fourier and (args.stretch or args.time_optimal):
        raise CommandError(f"{prog.source}: joint '{fourier[0]}' follows a Fourier series: "
                           f"{'--stretch' if args.stretch else '--time-optimal'} retimes segments; lengthen the "
                           "series' period instead (docs/motion-format.md, \"Fourier joints\")")
    if args.time_optimal:
        from sdt_sym.control.timing import CABIN_WINDOW, loop_settings, time_optimal_cabin, time_optimal_program

        # room for the closed loop: the scenario's load error, a margin and a window for the discrete PD
        loop = loop_settings(traj.scenario)
        if cabin:               # the cabin timing's own window (its tilt puts sdddot into the gimbals' qdd)
            loop["window"] = CABIN_WINDOW
            res = time_optimal_cabin(model, prog, dyn, prog.source, **loop)
        else:
            res = time_optimal_program(prog, model, dyn, traj.scenario, prog.source, **loop)
        traj = res.traj
        if res.rounds:
            log(f"time-optimal timing ({res.rounds} solve{'s' if res.rounds > 1 else ''}, margin "
                f"{100 * res.timing.margin:g} %, room for a load error of {100 * loop['load_error']:g} %, "
                f"{1000 * loop['window']:g} ms average): {res.nominal_duration:.3f} s as planned, now "
                f"{traj.duration:.3f} s; slowed on {100 * res.slowed:.1f} % of the path")
        else:
            log("every limit and rating holds: the timing as planned")
        _margin_table(res.margins)
    elif args.stretch:
        res = stretch_until_feasible(plan, model, dyn, prog.source)
        traj = res.traj
        if res.stretch:
            names = {i: name for i, name, *_ in traj.segments}
            log(f"stretched {len(res.stretch)} segments ({res.plans} plans): " + ", ".join(
                f"{names[i]} x{s:.4g}" for i, s in sorted(res.stretch.items())) + f"; now {traj.duration:.3f} s")
        else:
            log("every limit and rating holds: nothing stretched")
        _margin_table(res.margins)
    else:
        traj = plan({})
        if args.strict and check_limits(traj, model, dyn):
            return traj                       # the command reports the violations and writes nothing
    if args.cues_csv or args.cues_plot:
        from sdt_sym.control.cues import Thresholds, classify, cues_csv, pilot_cues

        cues = pilot_cues(model, dyn, traj)
        th = Thresholds()
        seg_cues = classify(cues, traj.segments, th)
        sub = [c.name for c in seg_cues if c.sub_threshold]
        log(f"pilot cues at '{cues.point}': peak G {cues.g_level.max():.4g} g, peak onset "
            f"{abs(cues.onset_rate).max():.4g} g/s, peak angular acceleration "
            f"{np.degrees(np.linalg.norm(cues.angular_acceleration, axis=1).max()):.4g} deg/s^2; "
            f"sub-threshold segments: {', '.join(sub) or 'none'}")
        if args.cues_csv:
            atomic_write(args.cues_csv, cues_csv(cues))
            log(f"wrote {args.cues_csv}")
        if args.cues_plot:
            from sdt_sym.report.plots import plot_cues

            title = f"Pilot cues at '{cues.point}', {label}"
            atomic_write(args.cues_plot, plot_cues(cues, seg_cues, th, title))
            log(f"wrote {args.cues_plot}")
    return traj


def cmd_tune(args) -> int:
    import json

    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.control.tuning import tuning_result
    from sdt_sym.files import atomic_write
    from sdt_sym.paper.report import tune_header, with_table1

    log = _log(args.quiet)
    model = load(args)
    _, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    model = _with_structure(args, model, dyn, traj)
    try:
        doc = with_table1(tuning_result(model, traj, dyn, args.rule, not args.no_worst_case), model)
    except ValueError as exc:
        raise CommandError(f"{exc}")
    wr = doc["omega_r"]
    doc["omega_r_source"] = getattr(args, "omega_r_source", None)
    print(tune_header(model, traj, doc, args.rule))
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
    print("Closed loop W(s) = (K_P + K_D s) / (J_eff s^2 + K_D s + K_P) with python-control: at J_eff,max and "
          "J_eff,min")
    for j in doc["joints"]:
        ok_z = j["zeta_min"] >= 1 - 1e-9
        ok_w = j["omega_n_max"] <= wr / 2 * (1 + 1e-9)
        print(f"  {j['name']:10s} zeta_min = {j['zeta_min']:.4f} ({'>= 1' if ok_z else 'UNDERDAMPED'}), omega_n = "
              f"{j['omega_n_at_jeff_max']:.3f} at J_max, {j['omega_n_max']:.3f} at J_min rad/s "
              f"({'<=' if ok_w else '>'} omega_r/2 = {wr / 2:.3f})")
    if any(j["omega_n_max"] > wr / 2 * (1 + 1e-9) for j in doc["joints"]):
        print("  note: with K_P from J_eff,max, omega_n = omega_r/2 holds at J_eff,max only; `--rule everywhere` "
              "takes K_P from J_eff,min")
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

    from sdt_sym.runtime.build import C_FLAGS, NO_LANES_FLAGS, BuildError, compile_cached, dynamics_sources
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.files import atomic_write
    from sdt_sym.control.simulate import sil_stdin
    from sdt_sym.control.tuning import tune
    from sdt_sym.model.options import Feedforward

    log = _log(args.quiet)
    require_compiler("sil")
    model = load(args)
    _, traj = _load_motion(args, model)
    dyn = dynamics_for(model)
    model = _with_structure(args, model, dyn, traj)
    if model.lowest_natural_frequency is None:
        raise CommandError(f"{model.source}: [structure] lowest_natural_frequency is needed for the gains")
    rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    gen, name = dyn.directory.resolve(), model.name
    srcs = [gen / f"{name}_{part}.c" for part in ("sil", "sim", "controller")] + dynamics_sources(gen, name)
    try:
        exe = compile_cached(name, "sil", srcs, [gen / f"{name}_{part}.h" for part in ("sim", "controller", "dynamics")],
                             f"{name}_sil", C_FLAGS + NO_LANES_FLAGS + [f"-I{gen}"])
    except BuildError as exc:
        raise CommandError(f"{exc}", exit_code=EXIT_BUILD)
    ff = Feedforward.LOAD_TORQUE if args.feedforward else Feedforward.NONE
    stdin = sil_stdin(traj, [r.kp for r in rows], [r.kd for r in rows], ff, args.substeps,
                      print_rows=bool(args.csv))
    proc = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CommandError(f"{proc.stderr.strip() or f'{exe.name} failed ({proc.returncode})'}", exit_code=EXIT_BUILD)
    lines = proc.stdout.strip().splitlines()
    try:
        maxe, rms = (np.array(line.split()[1:], dtype=float) for line in lines[-2:])
        if not maxe.shape == rms.shape == (len(model.joint_names),):
            raise ValueError
    except ValueError:
        raise CommandError(f"{exe}: its output ends without the max |e| and rms e lines", exit_code=EXIT_BUILD)
    law = "PD + feedforward of T^_L (computed torque)" if args.feedforward else "decentralised PD"
    print(f"{name}: {law}, motion {traj.motion} / {traj.scenario.name}, nonlinear plant in C (RK4, "
          f"{args.substeps} step(s) per {1000 * traj.period:g} ms period), gains by eqs. (7), (8)")
    print(f"{'joint':12s} {'max |e| [rad]':>14s} {'rms e [rad]':>14s}")
    for k, jn in enumerate(model.joint_names):
        print(f"{jn:12s} {maxe[k]:14.4e} {rms[k]:14.4e}")
    if args.csv:
        header = ",".join(["t_s"] + csv_columns("e", model.joints) + csv_columns("tau_m", model.joints)
                          + ["saturation_mask"])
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


def cmd_simulate(args) -> int:
    import json

    from sdt_sym.control.closedloop import RUN_LABELS, check_scenarios, run_scenario, summary, torque_warnings
    from sdt_sym.runtime.engine import SimulationError
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.files import FolderError, atomic_write, check_result_folder, write_result_folder
    from sdt_sym.report.plots import scenario_files
    from sdt_sym.model.motion import SCENARIOS

    log = _log(args.quiet)
    if args.substeps < 1:
        raise CommandError("--substeps must be >= 1")
    require_compiler("simulate")
    model = load(args)
    scenarios = check_scenarios(args.scenario if args.scenario is not None else list(SCENARIOS))
    if args.out:                     # the files it will write, checked before the runs
        suffixes = [".csv", "_tracking.png", "_errors_pd_ctc.png"] + (
            ["_errors_jmax_jmin.png"] if args.plant == "lti" else [])
        try:
            check_result_folder(args.out, [sc + sfx for sc in scenarios for sfx in suffixes], args.force,
                                "sdt-gen simulate")
        except FolderError as exc:
            raise CommandError(f"{exc}")
    prog = _load_program(args, model)
    dyn = dynamics_for(model)
    from sdt_sym.model.motion import sample

    model = _with_structure(args, model, dyn, sample(prog, model.joint_names))
    plant_dyn = None
    if args.plant_model is not None:
        plant_model = load(args, args.plant_model)
        if plant_model.joint_names != model.joint_names:
            raise CommandError(f"{plant_model.source}: joints {', '.join(plant_model.joint_names)} differ from "
                  f"{model.source}'s {', '.join(model.joint_names)}")
        log(f"plant: {plant_model.source} ({plant_model.name}); controller: {model.source}")
        plant_dyn = dynamics_for(plant_model)
    show = _progress(args.quiet)
    results = []
    try:
        for sc in scenarios:
            res = run_scenario(model, dyn, prog, sc, plant=args.plant, mass_scale=args.mass_scale,
                               counts_per_rev=args.encoder_counts, substeps=args.substeps, plant_model=plant_dyn,
                               progress=show)
            if show:
                sys.stderr.write("\r")
            took = sum(r.seconds for r in res.runs.values())
            log(f"{sc}: {len(res.runs)} runs of {res.traj.duration:.1f} s ({len(res.traj.t) - 1} periods) in "
                f"{took:.2f} s of compiled engine, {len(res.runs) * res.traj.duration / took:.0f}x real time")
            results.append(res)
    except SimulationError as exc:
        raise CommandError(f"{exc}")
    doc = summary(results, model)
    doc["omega_r"], doc["omega_r_source"] = model.lowest_natural_frequency, getattr(args, "omega_r_source", None)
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
            check = res.checks[key]
            print(f"    {RUN_LABELS[key]:24s} {cells}" + ("" if check.settled else f"   ({check.status})"))
            warn += [f"{res.name}: {RUN_LABELS[key]}: {p}" for p in check.problems]
        margins = [[c.torque_margin[k] for c in res.checks.values()] for k in range(model.n)]
        cells = " ".join(f"{'n/a':>9s}" if None in m else f"{100 * min(m):9.1f}" for m in margins)
        print(f"    {'torque margin [%]':24s} {cells}   (1 - max |tau_m| / rated, worst run)")
        warn += torque_warnings(res, model)
    for line in warn:
        print(f"sdt-gen: warning: {line}", file=sys.stderr)
    if args.out:                     # the CSV and plots are rendered only when they are to be written
        files = {}
        for res in results:
            files.update(scenario_files(res, model.joints))
        try:
            write_result_folder(args.out, files, args.force, "sdt-gen simulate")
        except FolderError as exc:
            raise CommandError(f"{exc}")
        except OSError as exc:
            raise CommandError(f"{exc.filename or args.out}: cannot write ({exc.strerror or exc})")
        log(f"wrote {len(files)} files to {args.out}")
    if args.json:
        atomic_write(args.json, json.dumps(doc, indent=2) + "\n")
        log(f"wrote {args.json}")
    return 0


def cmd_motion(args) -> int:
    """``sdt-gen motion``: a safe point-to-point motion from the model's limits, written atomically."""
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.control.motions import DEFAULT_FRACTION, MotionGenerationError, safe_motion
    from sdt_sym.files import atomic_write

    log = _log(args.quiet)
    if args.out.exists() and not args.force:
        raise CommandError(f"{_shown(str(args.out))}: exists; --force overwrites it")
    model = load(args)
    dyn = dynamics_for(model)
    fraction = DEFAULT_FRACTION if args.fraction is None else args.fraction
    try:
        sm = safe_motion(model, dyn, fraction, args.period, source=str(args.out))
    except MotionGenerationError as exc:
        raise CommandError(f"{_one_line(exc)}")
    for line in sm.notes:
        print(f"sdt-gen: warning: {model.source}: {line}", file=sys.stderr)
    for line in sm.basis:
        log(line)
    if sm.stretch > 1 or sm.size < 1:
        log(f"moves x{sm.size:g} of their size, played {sm.stretch:.3g} times slower, to keep every motor torque "
            "within 80 % of its rating")
    atomic_write(args.out, sm.text)
    log(f"wrote {args.out} ({sm.program.name}); try `sdt-gen simulate {_model_options(args)} --motion {args.out}`")
    return 0


def cmd_identify(args) -> int:
    """``sdt-gen identify``: the base parameters from a log, the consistent model written atomically.

    Every check and the whole fit come before any file is written; a bad log exits 2 with one line per
    problem (file, row, column) and writes nothing."""
    import json

    from sdt_sym.control.identify import (DEFAULT_CUTOFF, DEFAULT_HOLDOUT, IdentificationError, identify, read_log,
                                          write_identified)
    from sdt_sym.files import atomic_write
    from sdt_sym.model.robot import resolve_model_path

    log = _log(args.quiet)
    model = load(args)
    urdf = model.convention == "urdf"
    out = Path(args.out)
    want = ".urdf" if urdf else ".toml"
    outputs = [out]
    if urdf:
        from sdt_sym.model.urdf import export_side_file, export_urdf, side_file_path

        outputs.append(side_file_path(out))
    problem = output_file_problem(out, want)
    if problem:
        raise CommandError(f"--out {_shown(str(out))}: {problem} (a {'URDF' if urdf else 'TOML'} model gives a "
                           f"{want} model)")
    inputs = [Path(x) for x in (args.data, args.actuators) if x] + (
        [resolve_model_path(args.model)[0]] if not urdf else [Path(args.model)])
    for path in outputs:
        if path.is_symlink():
            raise CommandError(f"{_shown(str(path))}: is a symbolic link; nothing is written through a link")
        for inp in inputs:
            if inp.exists() and path.exists() and _same_file(path, inp):
                raise CommandError(f"--out {_shown(str(path))}: is an input file, which would be overwritten")
        if path.exists() and not args.force:
            raise CommandError(f"{_shown(str(path))}: exists; --force overwrites it")
    if args.json is not None and any(_same_file(args.json, p) for p in outputs + inputs if p.exists()):
        raise CommandError(f"--json {_shown(str(args.json))}: is another input or output file")
    data = read_log(args.data, model, display=args.data)
    log(f"{args.data}: {len(data.t)} rows at {data.period:.6g} s, "
        f"{'motor' if data.motor else 'joint'} torques")
    result = identify(model, data, DEFAULT_CUTOFF if args.cutoff is None else args.cutoff,
                      DEFAULT_HOLDOUT if args.holdout is None else args.holdout)
    texts = {}
    if urdf:
        ident = result.identified_model()
        from sdt_sym.control.identify import consistency_problems

        bad = consistency_problems(ident)
        if bad:
            raise IdentificationError([f"{args.model}: {b}" for b in bad])
        texts[out] = export_urdf(ident)
        texts[outputs[1]] = export_side_file(ident)
    else:
        path, display = resolve_model_path(args.model)
        texts[out] = write_identified(path, result, display, out_display=str(out))
    print(result.table())
    if args.json is not None:
        doc = result.to_json()
        atomic_write(args.json, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    for path, text in texts.items():
        atomic_write(path, text)
    log(f"wrote {' and '.join(str(p) for p in texts)}; run `sdt-gen --model {out}"
        f"{f' --actuators {outputs[1]}' if urdf else ''}` to generate its code")
    return 0


def cmd_excite(args) -> int:
    """``sdt-gen excite``: an optimised excitation motion (Fourier series per joint), written atomically."""
    from sdt_sym.control.excitation import ExcitationError, excite, motion_text
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.files import atomic_write

    log = _log(args.quiet)
    if args.out.exists() and not args.force:
        raise CommandError(f"{_shown(str(args.out))}: exists; --force overwrites it")
    model = load(args)
    dyn = dynamics_for(model)
    try:
        ex = excite(model, dyn, args.duration, harmonics=args.harmonics, period=args.period,
                    source=str(args.out), name=args.out.stem if _NAME_RE.fullmatch(args.out.stem) else "excitation")
    except ExcitationError as exc:
        raise CommandError(_one_line(exc))
    log(f"{model.name}: {args.harmonics} harmonics over {args.duration:g} s; condition number of the stacked base "
        f"regressor (equilibrated columns) {ex.cond:.4g}, from {ex.cond_start:.4g} at the start "
        f"({ex.iterations} IPOPT iterations, {ex.status}); raw {ex.cond_raw:.4g}")
    if ex.shrink < 1:
        log(f"amplitudes x{ex.shrink:.3g} to keep every limit between the optimisation's instants")
    atomic_write(args.out, motion_text(ex))
    log(f"wrote {args.out}; try `sdt-gen trajectory {_model_options(args)} --motion {args.out}`")
    return 0


#: A motion name made from the output file's stem.
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")


def cmd_sweep(args) -> int:
    from sdt_sym.model.study import load_study
    from sdt_sym.control.sweep import run_sweep

    log = _log(args.quiet)
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise CommandError("--workers must be between 1 and 1024")
    if args.scheduler is not None and (args.workers is not None or args.serial):
        raise CommandError("--scheduler runs on that cluster's workers; drop --workers and --serial")
    import signal

    def stop(signum, frame):           # `kill` as Ctrl-C: the cluster is shut down, the parts kept
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        study = load_study(args.study)
        s = run_sweep(study, args.out, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                      write_csv=args.csv, quiet=args.quiet, log=log)
    except KeyboardInterrupt:        # StudyError, SweepError, BuildError: describe_error
        raise CommandError("interrupted; the parts written are kept: rerun the same command to finish",
                           exit_code=130) from None
    rate = f", {s.rate:.1f} samples/s on {s.workers} worker{'s' * (s.workers != 1)}" if s.computed else ""
    print(f"{study.name}: {s.total} samples, {s.computed} computed in {s.seconds:.1f} s{rate}; "
          f"{s.table or 'not finished'}")
    return 0


def cmd_report(args) -> int:
    from sdt_sym.runtime.engine import SimulationError
    from sdt_sym.paper.report import write_report

    if args.study is not None and args.flight is not None:
        raise CommandError("--flight adds a cueing section to the model's report; a study's report (--study) has none")
    if args.study is not None:
        from sdt_sym.report.study import write_study_report

        for p in write_study_report(args.study, args.out, force=getattr(args, "force", False), log=_log(args.quiet)):
            print(p)
        return 0

    flight = None
    if args.flight is not None:                  # a bad flight file: one line per problem before any work
        from sdt_sym.model.flight import load_flight

        flight = load_flight(args.flight)
    require_compiler("report")
    model = load(args)
    if flight is not None:
        from sdt_sym.control.cabin import gimbal_chain

        gimbal_chain(model)                      # the cueing section needs the SDT's structure
    prog = _load_program(args, model)            # a model without a motion: the one-line hint
    if args.natural_frequency is not None or model.lowest_natural_frequency is None:
        from sdt_sym.control.generated import dynamics_for
        from sdt_sym.model.motion import sample

        model = _with_structure(args, model, dynamics_for(model), sample(prog, model.joint_names))
    try:
        source = getattr(args, "omega_r_source", None)
        paths = write_report(model, args.motion, args.out, log=_log(args.quiet), force=args.force,
                             omega_r_source=None if source is None or source.startswith("the model's") else source,
                             flight=flight)
    except (SimulationError, ValueError) as exc:
        raise CommandError(f"{exc}")
    except OSError as exc:             # a parent that is a file, no permission, a full disk
        raise CommandError(f"{exc.filename or args.out}: cannot write ({exc.strerror or exc})")
    for p in paths:
        print(p)
    return 0


def _cue_run(model, dyn, flight, method: str, params, log):
    """Cue ``flight`` with ``method``, check its limits and ratings and run its closed loop: (result, score,
    closed loop); a trajectory beyond a rating or a saturated or unsettled closed loop is an error (exit 2)."""
    from sdt_sym.control.cueing import check_trajectory, closed_loop, cue, flight_perception, score, sdt_perception

    res = cue(model, dyn, flight, method, params)
    for note in res.notes:
        log(f"{method}: {note}")
    where = f"{flight.source}: {method}"
    violations = check_trajectory(model, dyn, res.traj)
    if violations:
        raise CommandError(*(f"{where}: {v}" for v in violations))
    sc = score(flight_perception(flight), sdt_perception(model, dyn, res.traj))
    loop = closed_loop(model, dyn, res.traj)
    if loop.saturated or loop.status != "settled":
        raise CommandError(f"{where}: the nonlinear closed loop is {loop.status}"
                           + "".join(f"; {p}" for p in loop.problems))
    return res, sc, loop


def cue_document(model, flight, res, sc, loop) -> dict:
    """What ``sdt-gen cue`` writes to score.json (units in the keys' names and in ``frame``)."""
    import numpy as np

    return {
        "flight": {"name": flight.name, "source": flight.source, "title": flight.title, "kind": flight.kind,
                   "duration_s": flight.duration, "samples": int(len(flight.t))},
        "method": res.method, "notes": list(res.notes),
        "frame": "head frame H: x forward, y right, z head to seat; rates [deg/s], tilt [deg], G vector [g] "
                 "(+1 Gz at rest); errors are SDT minus flight",
        "score_over": "the flight only: its samples from t = 0 to its duration, not the pre-run (t < 0) nor the "
                      "run-out; the SDT's perception runs from the trajectory's first sample (the pre-run's start)",
        "score": sc.as_dict(),
        "trajectory": {"duration_s": float(res.traj.t[-1] - res.traj.t[0]), "period_s": float(res.traj.period),
                       "start_s": float(res.traj.t[0]), "end_s": float(res.traj.t[-1]),
                       "prerun_s": float(max(0.0, -res.traj.t[0])),
                       "samples": int(len(res.traj.t)), "peak_g_level": float(np.max(res.traj.g_level))},
        "closed_loop": {"controller": "generated PD + inverse-dynamics feedforward, discrete, torque held, saturation "
                                      "at the rated torques; nonlinear plant with the load error of the cabin "
                                      "scenario",
                        "status": loop.status,
                        "joints": {n: {"max_abs_error_rad": e, "rms_error_rad": r, "peak_motor_torque": pk,
                                       "torque_margin": m, "kp": kp, "kd": kd}
                                   for n, e, r, pk, m, kp, kd in zip(model.joint_names, loop.max_error, loop.rms_error,
                                                                    loop.peak_torque, loop.torque_margin, loop.kp,
                                                                    loop.kd)}},
    }


def _cue_prerun(method: str, text: str):
    """``--prerun SECONDS`` as the optimal and MPC methods' CueOptions, or one line (exit 2)."""
    import math

    from sdt_sym.control.optimal_cueing import CueOptions

    if method == "washout":
        raise CommandError("--prerun sets the optimal and MPC cueing's pre-run; --method washout has none")
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise CommandError(f"--prerun: '{_shown(text)}' is not a number of seconds")
    try:
        return CueOptions(prerun=value)
    except ValueError as exc:
        raise CommandError(f"--prerun: {exc}") from None


def cmd_cue(args) -> int:
    import json

    from sdt_sym.control.cueing import load_washout, trajectory_csv
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.files import FolderError, check_result_folder, write_result_folder
    from sdt_sym.model.flight import load_flight
    from sdt_sym.report.plots import CUEING_FIGURES, plot_cueing

    log = _log(args.quiet)
    names = ["trajectory.csv", "score.json"] + [f"{stem}.png" for stem, _ in CUEING_FIGURES]
    try:
        check_result_folder(args.out, names, args.force, "sdt-gen cue")
    except FolderError as exc:
        raise CommandError(f"{exc}")
    if args.washout is not None and args.method != "washout":
        raise CommandError(f"--washout sets the classical washout's parameters; --method {args.method} does not use "
                           "them")
    params = load_washout(args.washout) if args.washout is not None else None
    if args.prerun is not None:
        params = _cue_prerun(args.method, args.prerun)
    flight = load_flight(args.flight)
    require_compiler("cue")
    model = load(args)
    from sdt_sym.control.cabin import gimbal_chain

    gimbal_chain(model)                      # the SDT's structure, or one line (exit 2)
    dyn = dynamics_for(model)
    res, sc, loop = _cue_run(model, dyn, flight, args.method, params, log)
    pre = max(0.0, -float(res.traj.t[0]))
    print(f"{flight.name or flight.source}: {args.method}, {flight.duration:.3f} s of flight, trajectory "
          + (f"from t = {-pre:.3f} s (a {pre:.3f} s pre-run) " if pre else "")
          + f"to {res.traj.t[-1]:.3f} s (run-out included); perceived in the SDT against the flight over the "
          "flight (head frame H)")
    print(f"  {'channel':30s} {'RMS':>9s} {'peak':>9s} {'threshold':>10s} {'within [%]':>10s}")
    for c in sc.channels:
        print(f"  {c.label + ' [' + c.unit + ']':30s} {c.rms:9.4g} {c.peak:9.4g} {c.threshold:10.3g} "
              f"{100 * c.within:10.1f}")
    print(f"  nonlinear closed loop: {loop.status}; per joint ({', '.join(model.joint_names)}):")
    print(f"    {'max |e| [mrad]':24s} " + " ".join(f"{1e3 * e:9.4f}" for e in loop.max_error))
    print(f"    {'torque margin [%]':24s} " + " ".join(f"{'n/a':>9s}" if m is None else f"{100 * m:9.1f}"
                                                       for m in loop.torque_margin))
    doc = cue_document(model, flight, res, sc, loop)
    title = f"{flight.name or 'flight'}: {args.method}"
    files = {"trajectory.csv": trajectory_csv(model, res.traj), "score.json": json.dumps(doc, indent=2) + "\n"}
    for stem, keys in CUEING_FIGURES:
        files[f"{stem}.png"] = plot_cueing(sc, keys, f"{title}: perceived in the SDT against the flight (head frame H)")
    try:
        write_result_folder(args.out, files, args.force, "sdt-gen cue")
    except FolderError as exc:
        raise CommandError(f"{exc}")
    except OSError as exc:
        raise CommandError(f"{exc.filename or args.out}: cannot write ({exc.strerror or exc})")
    log(f"wrote {len(files)} files to {args.out}")
    return 0


def cmd_calibrate(args) -> int:
    from sdt_sym.paper.calibrate import CalibrationError, calibrate, read_targets, write_calibrated
    from sdt_sym.model.robot import resolve_model_path
    from sdt_sym.files import atomic_write

    model = load(args)
    _load_program(args, model)                   # a model without a motion: the one-line hint
    if args.write and model.convention == "urdf":
        raise CommandError(f"{model.source}: calibrate --write rewrites TOML model files only")
    if args.write:
        require_output_file(resolve_model_path(args.model)[0], "--write")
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
        raise CommandError(f"{exc}")
    except OSError as exc:
        raise CommandError(f"{args.model}: cannot rewrite the model file ({exc.strerror or exc}); left unchanged")
    return 0


def cmd_export(args) -> int:
    from sdt_sym.files import atomic_write
    from sdt_sym.model.urdf import export_side_file, export_urdf, side_file_path, written_by_sdt_gen

    log = _log(args.quiet)
    model = load(args)
    target, side = args.urdf, side_file_path(args.urdf)
    if target.suffix.lower() != ".urdf":
        raise CommandError(f"{target}: the URDF file name must end in .urdf")
    if side.is_symlink():                  # a name sdt-gen derives: never written through (the URDF's may be)
        raise CommandError(f"{side}: is a symbolic link; the side file is never written through a link (move it "
              "away)")
    for path in (target, side):
        if path.is_dir():
            raise CommandError(f"{path}: is a folder")
        if path.exists() and not args.force and not written_by_sdt_gen(path):
            raise CommandError(f"{path}: exists and was not written by sdt-gen export; use --force to overwrite")
    urdf, side_text = export_urdf(model), export_side_file(model)
    atomic_write(side, side_text, follow_links=False)
    atomic_write(target, urdf)
    log(f"wrote {target} and {side} (sdt-gen --model {target} --actuators {side} gives the model back)")
    return 0


def input_file_problem(path: Path, what: str, limit: int) -> str | None:
    """Why the input file ``path`` is not read, in its reader's words (None if it may be, or if it is
    missing: the reader says so)."""
    from sdt_sym.files import unreadable

    try:
        return unreadable(os.stat(path), what, limit)
    except (OSError, ValueError):
        return None


def check_inputs(args) -> str | None:
    """Why an input file of ``args`` is not read, with the option that names it (None if all may be)."""
    from sdt_sym.model.robot import MAX_FILE_BYTES
    from sdt_sym.model.urdf import MAX_BYTES as URDF_BYTES

    from sdt_sym.model.flight import MAX_FLIGHT_BYTES

    for attr, what in (("model", "model file"), ("plant_model", "model file"), ("motion", "motion file"),
                       ("actuators", "side file"), ("cabin", "cabin program"), ("flight", "flight file"),
                       ("washout", "washout file")):
        value = getattr(args, attr, None)
        if not (isinstance(value, str) and value):
            continue
        urdf = attr in ("model", "plant_model") and value.lower().endswith(".urdf")
        limit = URDF_BYTES if urdf else MAX_FLIGHT_BYTES if attr == "flight" else MAX_FILE_BYTES
        problem = input_file_problem(Path(value), "URDF" if urdf else what, limit)
        if problem:
            return f"--{attr.replace('_', '-')} {_shown(value)}: {problem}"
    return None


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        return False
    return os.path.realpath(a) == os.path.realpath(b)


def check_outputs(args) -> str | None:
    """Why the output files of ``args`` would overwrite an input file or each other (None if they do not)."""
    inputs = [(f"--{attr.replace('_', '-')}", Path(v)) for attr in ("model", "plant_model", "motion", "actuators", "cabin",
                                                                    "flight", "washout")
              if isinstance(v := getattr(args, attr, None), str) and Path(v).is_file()]
    outputs = [(f"--{attr.replace('_', '-')}", v) for attr in ("csv", "plot", "json", "urdf", "cues_csv", "cues_plot",
                                                           "perception_csv")
               if (v := getattr(args, attr, None))]
    if getattr(args, "urdf", None):
        from sdt_sym.model.urdf import side_file_path

        outputs.append(("--urdf's side file", side_file_path(args.urdf)))
    for k, (opt, path) in enumerate(outputs):
        for src, inp in inputs:
            if _same_file(path, inp):
                return f"{opt} {_shown(path)}: is the {src} file, which would be overwritten"
        for other, prev in outputs[:k]:
            if _same_file(path, prev):
                return f"{opt} {_shown(path)}: is the {other} file too"
    return None


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line each, ``sdt-gen: warning: ...``."""
    print(f"sdt-gen: warning: {_one_line(message)}", file=sys.stderr)


def _error_class(module: str, name: str):
    """The class ``module.name`` if that module is imported (else an exception cannot be one of them)."""
    return getattr(sys.modules.get(module), name, ())


def describe_error(exc: BaseException) -> tuple[int, list[str]]:
    """The exit code and the stderr lines for an exception that ended a command."""
    bad_state = tuple(c for c in (_error_class("sdt_sym.codegen.emit", "OutputError"),
                                  _error_class("sdt_sym.runtime.loader", "GeneratedCodeError"),
                                  _error_class("sdt_sym.runtime.engine", "SimulationError")) if c)
    if isinstance(exc, CommandError):
        return exc.exit_code, [f"sdt-gen: {line}" for line in exc.lines]
    if isinstance(exc, _error_class("sdt_sym.control.sweep", "SweepError")):
        return EXIT_BUILD if exc.build else EXIT_INPUT, [f"sdt-gen: {exc}"]
    if isinstance(exc, InputError) and exc.problems:
        return EXIT_INPUT, [_one_line(p) for p in exc.problems]
    if isinstance(exc, _error_class("sdt_sym.runtime.build", "BuildError")):
        return EXIT_BUILD, [f"sdt-gen: {_one_line(exc)}"]
    if isinstance(exc, bad_state):
        return EXIT_INPUT, [f"sdt-gen: {_one_line(exc)}"]
    if isinstance(exc, OSError):
        what = exc.strerror or str(exc) or type(exc).__name__
        where = exc.filename if exc.filename is not None else None
        return EXIT_INPUT, [f"sdt-gen: {_one_line(f'{where}: {what}' if where is not None else what)}"]
    if isinstance(exc, MemoryError):
        return EXIT_INTERNAL, ["sdt-gen: out of memory; please report it with the command line"]
    if isinstance(exc, ValueError):
        return EXIT_INPUT, [f"sdt-gen: {_one_line(exc) or type(exc).__name__}"]
    return EXIT_INTERNAL, [f"sdt-gen: internal error: {type(exc).__name__}: {_one_line(exc)}; please report it "
                           f"with the command line ({DEBUG_ENV}=1 prints the traceback)"]


def _unknown_command(word: str) -> str:
    hint = _did_you_mean(word, COMMANDS)
    if not hint and (Path(word).suffix.lower() in (".toml", ".urdf") or word in bundled_models()
                     or Path(word).is_file()):
        hint = f" (to use it as the model: --model {_shown(word)})"
    return f"{_shown(word)} is not a command{hint}; the commands are {', '.join(COMMANDS)}"


def parse(argv: list[str]) -> argparse.Namespace:
    """The options of ``argv``: ``sdt-gen [COMMAND] OPTIONS``, without a command ``generate`` (``--check``:
    ``check``).  Exits 2 with one line for an unknown command or option, a bad value or an output path
    that cannot be written."""
    argv = list(argv)
    parser = build_parser()
    if "--check" in argv and argv[0] not in COMMANDS:                      # `sdt-gen --check [opts]`
        argv.remove("--check")
        argv = ["check"] + argv
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["generate"] + argv
    elif argv[0] not in COMMANDS and argv[0] not in ("-h", "--help"):
        parser.error(_unknown_command(argv[0]))
    args = parser.parse_args(argv)
    if hasattr(args, "motion") and args.command != "motion":
        args.motion_given = args.motion is not None
        args.motion = args.motion if args.motion is not None else "typical"
    problem = check_inputs(args) or check_outputs(args)
    if problem:
        parser.error(problem)
    return args


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread is, so that every ``finally`` runs: the
    compilers are killed and the temporary folders removed, as on Ctrl-C."""


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises :class:`_Terminated` while ``sdt-gen`` runs (main thread only; a
    handler someone else installed is left alone)."""
    import signal
    import threading

    def handler(signum, frame):
        raise _Terminated

    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def main(argv: list[str] | None = None) -> int:
    """``sdt-gen``: the exit code of the command.  Every failure is reported as one line on stderr (one per
    problem of a model or motion file) with its exit code; ``SDT_SYM_DEBUG=1`` adds the traceback."""
    debug = os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")
    handlers = {"generate": cmd_generate, "check": cmd_check, "trajectory": cmd_trajectory, "tune": cmd_tune,
                "calibrate": cmd_calibrate, "sil": cmd_sil, "simulate": cmd_simulate, "report": cmd_report,
                "export": cmd_export, "sweep": cmd_sweep, "readings": cmd_readings, "motion": cmd_motion,
                "excite": cmd_excite, "identify": cmd_identify, "cue": cmd_cue}
    with warnings.catch_warnings(), _terminate_as_interrupt():
        warnings.showwarning = _show_warning
        try:
            try:
                args = parse(sys.argv[1:] if argv is None else argv)
            except SystemExit as exc:      # argparse: --help (0) or the one line of a bad option (2)
                return exc.code if isinstance(exc.code, int) else EXIT_INPUT if exc.code else 0
            return handlers[args.command](args)
        except _Terminated:
            print("sdt-gen: terminated", file=sys.stderr)
            return 143
        except KeyboardInterrupt:
            print("sdt-gen: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:            # `sdt-gen tune | head`: the reader left, not an error
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        except Exception as exc:           # noqa: BLE001 - the one place every failure becomes one line
            if debug:
                import traceback

                traceback.print_exc()
            code, lines = describe_error(exc)
            for line in lines:
                print(line, file=sys.stderr)
            return code


if __name__ == "__main__":
    raise SystemExit(main())
