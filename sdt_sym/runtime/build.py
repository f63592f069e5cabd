"""Compile generated C: the model's one library (a Python extension) and tools, cached by content.

The cache folder is ``$SDT_SYM_CACHE``, else ``$XDG_CACHE_HOME/sdt-sym`` when that
is an absolute path, else ``~/.cache/sdt-sym`` when ``$HOME`` is an absolute,
existing folder; otherwise :class:`CacheError` asks for ``SDT_SYM_CACHE`` (there
is no fallback to a shared temporary folder, where another user could plant a
library).  An entry's key covers the sources, the compiler's version, the flags
and the Python ABI, so a changed model never loads stale code.

Each cached library ``<entry>/<file>`` has a record ``<file>.sha256`` beside it
(``sha256sum -c`` reads it), written after the library is complete.  A library
is handed out only when its bytes match its record; a missing, truncated or
altered one is rebuilt, never loaded.  Builds of one entry take a lock file
``<cache>/.<entry>.lock``, so concurrent builders (threads or processes) wait
for one build instead of racing; every temporary name is unique per build.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import re
import shutil
import stat
import subprocess
import sysconfig
import tempfile
import time
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

from sdt_sym.scratch import owned_folder, remove_stale

__all__ = ["BuildError", "CacheError", "C_FLAGS", "NO_LANES_FLAGS", "COLD_FLAGS", "COLD_O0_BYTES", "cold_flags", "EXT_SUFFIX", "PY_INCLUDE", "build_extension", "build_limits", "build_lock", "cache_root",
           "compile_cached", "compiler", "compiler_id", "compile_c", "dynamics_sources", "make_cache_folder", "open_regular",
           "verified"]

#: Flags for the generated C (the contract: C99, warnings as errors).
C_FLAGS = ["-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-pedantic"]
#: Flags added for the generated functions that are large and off the control path
#: (the n^3 Coriolis coefficients): GCC's -O2/-O3 passes take minutes on their
#: straight-line code at 12 DoF, -O1 seconds.
COLD_FLAGS = ["-O1"]
#: A cold file larger than this is compiled at -O0 instead (:func:`cold_flags`): at 20
#: joints -O1 takes 85 s and 1.7 GB on its 2.8 MB, -O0 14 s and 0.85 GB; at 24 joints
#: -O1 took 239 s and 5 GB.
COLD_O0_BYTES = 1 << 20


def cold_flags(path: Path) -> list[str]:
    """:data:`COLD_FLAGS`, or ``-O0`` for a cold file over :data:`COLD_O0_BYTES`."""
    try:
        big = os.stat(path).st_size > COLD_O0_BYTES
    except OSError:
        big = False
    return ["-O0"] if big else list(COLD_FLAGS)
#: Added for a program that calls no _batch function (the SIL program): the generated C
#: without its lane kernels (``SDT_SYM_SCALAR_BATCH``, see ``<name>_dynamics.h``), which
#: would add most of its compile time, and under the sanitizers ten times the rest.
NO_LANES_FLAGS = ["-DSDT_SYM_SCALAR_BATCH"]
#: The binding includes Python.h, which needs C11.
EXT_FLAGS = ["-std=c11", "-O3", "-Wall", "-Wextra"]
#: Every object of an extension: only its PyInit_ symbol is exported, so calls between
#: the dynamics, the controller and the engine go straight to their code (no PLT, no
#: interposition by another library's symbols of the same name).
EXT_LINK_FLAGS = ["-fvisibility=hidden"]
#: Linked into the extension: the POSIX threads its large batches are split over.
EXT_LIBS = ["-pthread", "-lm"]


#: Seconds a build waits for another live build of the same entry before giving up
#: (a dead holder's lock is released by the kernel at once).
LOCK_TIMEOUT = 1200.0
#: A cached file larger than this is taken as damaged and rebuilt, not hashed.
_MAX_LIBRARY_BYTES = 1 << 30


class BuildError(RuntimeError):
    """The C compiler failed; the message carries its first lines of output."""


class CacheError(BuildError):
    """The build cache's folder cannot be chosen, created, locked or written; the
    message names the folder.  A :class:`BuildError`, so ``sdt-gen`` exits with 3."""


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``cc`` or ``gcc`` on the PATH, else None."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or cc
    return shutil.which("cc") or shutil.which("gcc")


@lru_cache(maxsize=None)
def compiler_id(cc: str) -> str:
    """``cc --version`` (cached per compiler; part of every cache key); :class:`BuildError` if it does not run."""
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise BuildError(f"C compiler {cc!r} does not run: {exc}") from None


def cache_root() -> Path:
    """The build cache's folder (not created here); see the module's docstring.

    Raises :class:`CacheError` when neither ``SDT_SYM_CACHE``, an absolute
    ``XDG_CACHE_HOME`` nor a real home folder gives one.
    """
    env = os.environ.get("SDT_SYM_CACHE")
    if env:
        return Path(env).absolute()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):                      # a relative one is invalid (XDG base directory spec)
        return Path(xdg) / "sdt-sym"
    # not Path.home(): with HOME='' it answers "/" and the cache would be /.cache
    home = os.environ["HOME"] if "HOME" in os.environ else os.path.expanduser("~")
    if home and os.path.isabs(home) and os.path.isdir(home):
        return Path(home) / ".cache" / "sdt-sym"
    raise CacheError(f"no folder for the build cache: HOME ({home!r}) is not an absolute, existing folder and "
                     "XDG_CACHE_HOME is not an absolute path; set SDT_SYM_CACHE to a folder")


def make_cache_folder(folder: Path) -> None:
    """Create a folder of the build cache (and its parents); :class:`CacheError` in one line if it cannot be."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CacheError(f"build cache {folder}: cannot create the folder ({exc.strerror or exc})") from None


def _record(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def open_regular(path: Path):
    """``open(path, "rb")`` for a regular file only: a FIFO or device in its place
    (which could block a read forever) raises OSError instead."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path}: not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _sha256(path: Path) -> str:
    with open_regular(path) as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def verified(lib: Path) -> bool:
    """Whether a cached library is a regular file whose sha256 matches its record
    (``<lib>.sha256``, written after the library was complete)."""
    lib = Path(lib)
    try:
        with open_regular(_record(lib)) as fh:
            text = fh.read(512)
        m = re.fullmatch(rb"([0-9a-f]{64})  ([^/\n]+)\n", text)
        if not m or m[2].decode(errors="replace") != lib.name or os.stat(lib).st_size > _MAX_LIBRARY_BYTES:
            return False
        return _sha256(lib) == m[1].decode()
    except OSError:
        return False


def _clear(path: Path) -> None:
    """Remove whatever is at ``path`` (a cache entry's own file or folder)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


# fcntl.flock rather than the filelock package: it is in the standard library (no new
# dependency), it excludes threads of one process as well as processes (each build
# opens its own descriptor), and the kernel drops it when its holder dies, so a
# killed build never blocks the next one.  The cache is POSIX-only anyway (cc, .so).
@contextmanager
def build_lock(path: Path, timeout: float | None = None):
    """Hold an exclusive lock on the file ``path`` (created if missing).

    Waits for another holder, at most ``timeout`` seconds (default
    :data:`LOCK_TIMEOUT`), then raises :class:`BuildError`.
    """
    path = Path(path)
    timeout = LOCK_TIMEOUT if timeout is None else timeout
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        raise CacheError(f"build cache {path.parent}: cannot create the lock file {path.name} "
                         f"({exc.strerror or exc})") from None
    try:
        deadline, delay = time.monotonic() + timeout, 0.005
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise BuildError(f"{path}: another build has held this lock for over {timeout:.0f} s; "
                                     "try again when it has finished") from None
                time.sleep(delay)
                delay = min(2 * delay, 0.2)
            except OSError as exc:
                raise CacheError(f"build cache {path.parent}: cannot lock {path.name} "
                                 f"({exc.strerror or exc})") from None
        yield
    finally:
        os.close(fd)                               # releases the lock


def _remove_stale_builds(root: Path) -> None:
    """The temporary build folders of other entries whose builder was killed (their
    marker names a process that is gone; :mod:`sdt_sym.scratch`)."""
    try:
        entries = [p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and not p.name.startswith(".")]
    except OSError:
        return
    for entry in entries[:10_000]:
        remove_stale(entry, ".")


def _cached(entry: str, target: str, build) -> Path:
    """``<cache>/<entry>/<target>`` when it matches its record, else built by
    ``build(path)`` into a temporary folder of its own and moved into place under
    the entry's lock, the library first and its record after it."""
    root = cache_root()
    lib = root / entry / target
    if verified(lib):
        return lib
    make_cache_folder(root)
    with build_lock(root / f".{entry}.lock"):
        if verified(lib):                          # built while this one waited
            return lib
        folder = lib.parent
        try:
            if folder.is_symlink() or folder.exists() and not folder.is_dir():
                _clear(folder)
            make_cache_folder(folder)
            # under the lock no other build of this entry runs: what is left is a killed build's
            for left in folder.glob(f".{target}.build-*"):
                _clear(left)
            if lib.is_dir() and not lib.is_symlink():
                _clear(lib)
            _remove_stale_builds(root)
            tmp = owned_folder(folder, f".{target}.build-")
        except OSError as exc:
            raise CacheError(f"build cache {folder}: cannot write there ({exc.strerror or exc})") from None
        try:
            out = tmp / target
            build(out)
            try:
                (tmp / "record").write_text(f"{_sha256(out)}  {target}\n")
                os.replace(out, lib)
                os.replace(tmp / "record", _record(lib))
            except OSError as exc:
                raise CacheError(f"build cache {folder}: cannot write {target} ({exc.strerror or exc})") from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return lib


#: Seconds one compiler run may take (``$SDT_SYM_BUILD_TIMEOUT`` overrides): a long
#: chain's generated C is large, and GCC's time grows faster than its size.
BUILD_TIMEOUT = 1800.0
#: Address space one compiler run may use, as a fraction of the machine's memory
#: (``$SDT_SYM_BUILD_MEMORY_MB`` overrides): two run at once.
_BUILD_MEMORY_FRACTION = 0.45


def _env_limit(var: str, default: float, lo: float, hi: float) -> float:
    text = os.environ.get(var, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not lo <= value <= hi:                   # also refuses nan
        raise BuildError(f"${var} = {text[:40]!r}: must be a number from {lo:g} to {hi:g}")
    return value


def build_limits() -> tuple[float, int | None]:
    """(seconds, bytes) one compiler run may use; bytes None where the machine's memory is unknown."""
    seconds = _env_limit("SDT_SYM_BUILD_TIMEOUT", BUILD_TIMEOUT, 1.0, 7 * 86400.0)
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 0
    default_mb = total * _BUILD_MEMORY_FRACTION / 2 ** 20 if total > 0 else 0.0
    mb = _env_limit("SDT_SYM_BUILD_MEMORY_MB", default_mb, 256.0, 2.0 ** 40) if (
        default_mb or os.environ.get("SDT_SYM_BUILD_MEMORY_MB")) else 0.0
    return seconds, (int(mb * 2 ** 20) if mb else None)


#: The shell around every compiler run: ``$0`` the address-space cap in KiB (or
#: ``unlimited``), then the command; its standard input is the pipe to watch.  The
#: watchdog (a background subshell) blocks reading the pipe; at end of file (the
#: Python process closed it or died) it kills the process group, which is the
#: compiler's own.  On the compiler's normal end the shell stops the watchdog and
#: exits with the compiler's status.
_WATCH = ('ulimit -v "$0" || exit 126; exec 3<&0 0</dev/null; '
          '(read -r _ <&3; kill -KILL 0) & w=$!; exec 3<&-; '
          '"$@" & c=$!; wait $c; r=$?; kill -KILL $w 2>/dev/null; exit $r')


def _kill_group(proc) -> None:
    import signal

    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.communicate()


def _run(cmd: list[str], cwd: Path, active: set | None = None) -> None:
    """Run one compiler command within :func:`build_limits`: its whole process group is
    killed when it takes too long, and its address space is capped, so a huge
    generated file ends in a BuildError that says so instead of a hang or a
    machine out of memory."""
    seconds, limit = build_limits()
    # The compiler runs in a process group of its own under a small shell (`_WATCH`):
    # the cap is its `ulimit -v` (KiB), which cc1 and the assembler inherit (a
    # preexec_fn could deadlock in a process whose other threads are building too),
    # and a watchdog in that group reads a pipe whose only writer is this process.
    # When this process ends in any way (an exception, SIGTERM, SIGKILL), the kernel
    # closes the pipe and the watchdog kills the whole group, cc1 included, which
    # a parent-death signal on the compiler driver alone would not reach.
    rfd, wfd = os.pipe()
    argv = ["/bin/sh", "-c", _WATCH, str(limit // 1024) if limit else "unlimited", *cmd]
    try:
        proc = subprocess.Popen(argv, cwd=cwd, stdin=rfd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    except OSError as exc:
        os.close(wfd)
        raise BuildError(f"{cmd[0]}: cannot run the C compiler ({exc.strerror or exc})") from None
    finally:
        os.close(rfd)
    if active is not None:
        active.add(proc)
    try:
        out, err = proc.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise BuildError(f"{' '.join(cmd[:2])} ... took more than {seconds:g} s and was stopped (a long chain's "
                         "generated C; set SDT_SYM_BUILD_TIMEOUT to allow more)") from None
    except BaseException:
        _kill_group(proc)
        raise
    finally:
        os.close(wfd)
        if active is not None:
            active.discard(proc)
    if proc.returncode != 0:
        lines = (err or out).strip().splitlines()
        text = " | ".join(lines[:6])
        if limit and re.search(r"out of memory|memory exhausted|cannot allocate", text, re.I):
            text += f" (the compiler is limited to {limit / 2 ** 30:.1f} GiB; set SDT_SYM_BUILD_MEMORY_MB to allow more)"
        raise BuildError(f"{' '.join(cmd[:2])} ... failed: " + text)


def dynamics_sources(gen_dir: Path, name: str) -> list:
    """The C files of a generated model's dynamics, each with the flags it adds:
    ``<name>_dynamics.c``, ``<name>_casadi.c`` and ``<name>_casadi_cold.c``."""
    gen_dir = Path(gen_dir)
    cold = gen_dir / f"{name}_casadi_cold.c"
    return [gen_dir / f"{name}_dynamics.c", gen_dir / f"{name}_casadi.c", (cold, cold_flags(cold))]


def _source(item) -> tuple[Path, list[str]]:
    return (Path(item[0]), list(item[1])) if isinstance(item, tuple) else (Path(item), [])


def _run_all(cmds: list[list[str]], cwd: Path) -> None:
    """Run compiler commands two at a time (this kind of machine has two cores)."""
    from concurrent.futures import ThreadPoolExecutor

    active: set = set()
    with ThreadPoolExecutor(max_workers=max(1, min(len(cmds), os.cpu_count() or 1))) as pool:
        futures = [pool.submit(_run, cmd, cwd, active) for cmd in cmds]
        try:
            for fut in futures:
                fut.result()
        except BaseException:          # a failed compile, Ctrl-C, SIGTERM: stop the others at once
            for fut in futures:
                fut.cancel()
            for proc in list(active):
                try:
                    os.killpg(proc.pid, 9)
                except ProcessLookupError:
                    pass
            raise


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


def _need_compiler() -> str:
    cc = compiler()
    if cc is None:
        raise BuildError("no C compiler found (set CC or install gcc)")
    return cc


def compile_cached(name: str, kind: str, sources: list[Path], headers: list[Path], target: str,
                   flags: list[str], shared: bool = False) -> Path:
    """Compile ``sources`` into ``<cache>/<name>-<kind>-<key>/<target>``, or reuse it.

    The key covers the compiler's version, the flags and the name and bytes of every
    source and header.  The file returned matches its sha256 record: a damaged one
    is rebuilt; concurrent callers wait for one build (see the module's docstring).
    """
    cc = _need_compiler()
    h = hashlib.sha256((compiler_id(cc) + " ".join(flags) + (" -shared" if shared else "")).encode())
    for item in list(sources) + list(headers):
        p, more = _source(item)
        h.update(p.name.encode() + b"\0" + " ".join(more).encode() + b"\0" + p.read_bytes() + b"\0")
    return _cached(f"{name}-{kind}-{h.hexdigest()[:20]}", target,
                   lambda out: compile_c(list(sources), out, flags=flags, shared=shared))


# Read once, at import: CPython 3.11's sysconfig fills its table on first use without a
# lock, so threads asking at once can see it empty (EXT_SUFFIX None), and a thread would
# then build under another key and file name.
EXT_SUFFIX = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
PY_INCLUDE = sysconfig.get_paths()["include"]


def build_extension(gen_dir: Path, name: str) -> Path:
    """Build (or find in the cache) the model's one library: the Python extension
    ``_<name>_ext`` holding the dynamics, the controller, the closed-loop engine and the
    parametric plant (``<name>_casadi_parametric.c``).

    The file returned matches its sha256 record: a damaged one is rebuilt;
    concurrent callers wait for one build (see the module's docstring).
    """
    cc = _need_compiler()
    gen_dir = Path(gen_dir).resolve()          # the compiler runs in a temporary folder
    import numpy                               # the binding makes its arrays through numpy's C API

    cold = cold_flags(gen_dir / f"{name}_casadi_cold.c")
    parts = ((f"{name}_casadi.c", C_FLAGS), (f"{name}_casadi_cold.c", C_FLAGS + cold),
             (f"{name}_casadi_parametric.c", C_FLAGS), (f"{name}_dynamics.c", C_FLAGS), (f"{name}_controller.c", C_FLAGS), (f"{name}_sim.c", C_FLAGS),
             (f"{name}_pyext.c", EXT_FLAGS + [f"-I{PY_INCLUDE}", f"-I{numpy.get_include()}"]))
    names = [fn for fn, _ in parts] + [f"{name}_{h}.h" for h in ("dynamics", "controller", "sim")]
    suffix, include = EXT_SUFFIX, PY_INCLUDE
    h = hashlib.sha256()
    for part in [compiler_id(cc), " ".join(C_FLAGS + cold + EXT_FLAGS + EXT_LINK_FLAGS + EXT_LIBS), suffix, include,
                 numpy.get_include(), numpy.__version__]:
        h.update(part.encode() + b"\0")
    for fn in names:
        h.update(fn.encode() + b"\0" + (gen_dir / fn).read_bytes() + b"\0")

    def build(out: Path) -> None:
        objs, cmds = [], []
        for fn, flags in parts:
            obj = out.parent / (fn[:-2] + ".o")
            cmds.append([cc, *flags, *EXT_LINK_FLAGS, "-fPIC", f"-I{gen_dir}", "-c", str(gen_dir / fn), "-o", str(obj)])
            objs.append(str(obj))
        _run_all(cmds, out.parent)
        _run([cc, "-shared", *objs, "-o", str(out), *EXT_LIBS], out.parent)

    return _cached(f"{name}-{h.hexdigest()[:20]}", f"_{name}_ext{suffix}", build)
