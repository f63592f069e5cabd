"""``sdt-gen``: regenerate, check and use the generated dynamics of a model.

    sdt-gen [generate] [--model NAME|PATH] [--out DIR] [-q]   write generated/<name>/
    sdt-gen check [--model ...] [--out DIR]                   exit 1 and a diff when stale
    sdt-gen --check                                           the same

Exit codes: 0 success, 1 stale output (check), 2 bad input (model file, options),
3 a build failure.  Errors are one line each on stderr, without a traceback.
"""
from __future__ import annotations

import argparse
import sys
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
    p.add_argument("--model", default="sdt", help="bundled model name or model file (default: sdt)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sdt-gen", description="Symbolic dynamics code generator for serial manipulators.")
    parser.add_argument("--check", action="store_true", help="same as `sdt-gen check`")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for name, help_ in (("generate", "derive, emit and compile generated/<name>/ (the default)"),
                        ("check", "regenerate into a temporary folder and diff against the output")):
        p = sub.add_parser(name, help=help_)
        _common(p)
        p.add_argument("--out", type=Path, default=None, help="output folder (default: generated/<name>)")
        if name == "generate":
            p.add_argument("--no-compile", action="store_true", help="do not compile the C after writing")
    return parser


def _log(quiet: bool):
    return (lambda msg: None) if quiet else (lambda msg: print(f"sdt-gen: {msg}", file=sys.stderr, flush=True))


def cmd_generate(args) -> int:
    from .codegen.build import BuildError, build_extension, compiler
    from .codegen.emit import OutputError, render, write_output

    log = _log(args.quiet)
    t0 = time.perf_counter()
    model = load_model(args.model)
    out = args.out or Path("generated") / model.name
    files = render(model, log=log)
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

    model = load_model(args.model)
    out = args.out or Path("generated") / model.name
    result = check_output(model, out, log=_log(args.quiet))
    if result.fresh:
        _log(args.quiet)(f"{out} is up to date")
        return 0
    sys.stdout.write(result.diff)
    print(f"sdt-gen: {out} is stale: run `sdt-gen --model {args.model}`", file=sys.stderr)
    return EXIT_STALE


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    commands = {"generate", "check"}
    if "--check" in argv:                                  # `sdt-gen --check [opts]`
        argv.remove("--check")
        argv = ["check"] + argv
    if not argv or argv[0] not in commands and argv[0] not in ("-h", "--help"):
        argv = ["generate"] + argv
    args = parser.parse_args(argv)
    try:
        return {"generate": cmd_generate, "check": cmd_check}[args.command](args)
    except ModelError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
