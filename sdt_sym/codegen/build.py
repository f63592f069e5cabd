"""Compile generated C: the Python extension (cached by content hash) and tools.

The cache lives in ``$SDT_SYM_CACHE`` or ``$XDG_CACHE_HOME/sdt-sym`` (default
``~/.cache/sdt-sym``); its key covers the sources, the compiler's version, the
flags and the Python ABI, so a changed model never loads stale code.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sysconfig
import tempfile
from functools import lru_cache
from pathlib import Path

__all__ = ["BuildError", "C_FLAGS", "COLD_FLAGS", "build_extension", "cache_root", "compile_cached", "compiler",
           "compile_c", "dynamics_sources"]

#: Flags for the generated C (the contract: C99, warnings as errors).
C_FLAGS = ["-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-pedantic"]
#: Flags added for the generated functions that are large and off the control path
#: (the n^3 Coriolis coefficients): GCC's -O2/-O3 passes take minutes on their
#: straight-line code at 12 DoF, -O1 seconds.
COLD_FLAGS = ["-O1"]
#: The binding includes Python.h, which needs C11.
EXT_FLAGS = ["-std=c11", "-O3", "-Wall", "-Wextra"]


class BuildError(RuntimeError):
    """The C compiler failed; the message carries its first lines of output."""


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``cc`` or ``gcc`` on the PATH, else None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or cc
    return shutil.which("cc") or shutil.which("gcc")


@lru_cache(maxsize=None)
def _compiler_id(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise BuildError(f"C compiler {cc!r} does not run: {exc}") from None


def cache_root() -> Path:
    env = os.environ.get("SDT_SYM_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sdt-sym"


def _run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        out = (proc.stderr or proc.stdout).strip().splitlines()
        raise BuildError(f"{' '.join(cmd[:2])} ... failed: " + " | ".join(out[:6]))


def dynamics_sources(gen_dir: Path, name: str) -> list:
    """The C files of a generated model's dynamics, each with the flags it adds:
    ``<name>_dynamics.c``, ``<name>_casadi.c`` and ``<name>_casadi_cold.c``."""
    gen_dir = Path(gen_dir)
    return [gen_dir / f"{name}_dynamics.c", gen_dir / f"{name}_casadi.c",
            (gen_dir / f"{name}_casadi_cold.c", COLD_FLAGS)]


def _source(item) -> tuple[Path, list[str]]:
    return (Path(item[0]), list(item[1])) if isinstance(item, tuple) else (Path(item), [])


def _run_all(cmds: list[list[str]], cwd: Path) -> None:
    """Run compiler commands two at a time (this kind of machine has two cores)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, min(len(cmds), os.cpu_count() or 1))) as pool:
        for fut in [pool.submit(_run, cmd, cwd) for cmd in cmds]:
            fut.result()


def compile_c(sources: list, output: Path, flags: list[str] | None = None, shared: bool = False,
              extra: list[str] | None = None) -> Path:
    """Compile C sources into an executable or shared library with the contract flags.

    A source is a path, or ``(path, more_flags)`` for flags of its own (placed
    after ``flags``, so ``-O1`` there wins).  Each source is compiled on its own,
    in parallel, then linked.
    """
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler found (set CC or install gcc)")
    flags = list(flags or C_FLAGS) + (["-fPIC"] if shared else [])
    output = Path(output)
    with tempfile.TemporaryDirectory(prefix=".objects-", dir=output.parent) as tmpdir:
        objs, cmds = [], []
        for k, item in enumerate(sources):
            src, more = _source(item)
            obj = Path(tmpdir) / f"{k}-{src.stem}.o"
            cmds.append([cc, *flags, *more, "-c", str(src), "-o", str(obj)])
            objs.append(str(obj))
        _run_all(cmds, output.parent)
        _run([cc, *flags, *(["-shared"] if shared else []), *objs, "-o", str(output), *(extra or []), "-lm"],
             output.parent)
    return output


def compile_cached(name: str, kind: str, sources: list[Path], headers: list[Path], target: str,
                   flags: list[str], shared: bool = False) -> Path:
    """Compile ``sources`` into ``<cache>/<name>-<kind>-<key>/<target>``, or reuse it.

    The key covers the compiler's version, the flags and the name and bytes of every
    source and header; the output is written beside its final name and renamed, so a
    concurrent build or a failed one never leaves a partial file in place.
    """
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler found (set CC or install gcc)")
    h = hashlib.sha256((_compiler_id(cc) + " ".join(flags) + (" -shared" if shared else "")).encode())
    for item in list(sources) + list(headers):
        p, more = _source(item)
        h.update(p.name.encode() + b"\0" + " ".join(more).encode() + b"\0" + p.read_bytes() + b"\0")
    out = cache_root() / f"{name}-{kind}-{h.hexdigest()[:20]}" / target
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        compile_c(list(sources), tmp, flags=flags, shared=shared)
        tmp.replace(out)
    return out


def build_extension(gen_dir: Path, name: str) -> Path:
    """Build (or find in the cache) the Python extension of a generated model."""
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler found (set CC or install gcc)")
    gen_dir = Path(gen_dir).resolve()          # the compiler runs in a temporary folder
    names = [f"{name}_casadi.c", f"{name}_casadi_cold.c", f"{name}_dynamics.c", f"{name}_pyext.c",
             f"{name}_dynamics.h"]
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    include = sysconfig.get_paths()["include"]
    h = hashlib.sha256()
    for part in [_compiler_id(cc), " ".join(C_FLAGS + COLD_FLAGS + EXT_FLAGS), suffix, include]:
        h.update(part.encode() + b"\0")
    for fn in names:
        h.update(fn.encode() + b"\0" + (gen_dir / fn).read_bytes() + b"\0")
    key = h.hexdigest()[:20]
    target_dir = cache_root() / f"{name}-{key}"
    target = target_dir / f"_{name}_ext{suffix}"
    if target.is_file():
        return target
    cache_root().mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{name}-build-", dir=cache_root()) as tmpdir:
        tmp = Path(tmpdir)
        objs, cmds = [], []
        for fn, flags in ((f"{name}_casadi.c", C_FLAGS), (f"{name}_casadi_cold.c", C_FLAGS + COLD_FLAGS),
                          (f"{name}_dynamics.c", C_FLAGS), (f"{name}_pyext.c", EXT_FLAGS + [f"-I{include}"])):
            obj = tmp / (fn[:-2] + ".o")
            cmds.append([cc, *flags, "-fPIC", f"-I{gen_dir}", "-c", str(gen_dir / fn), "-o", str(obj)])
            objs.append(str(obj))
        _run_all(cmds, tmp)
        so = tmp / target.name
        _run([cc, "-shared", *objs, "-o", str(so), "-lm"], tmp)
        tmp_final = tmp / "final"
        tmp_final.mkdir()
        so.rename(tmp_final / target.name)
        try:
            tmp_final.rename(target_dir)          # atomic: a concurrent build may win, which is fine
        except OSError:
            if not target.is_file():
                raise
    return target
