"""Timing harnesses: Python callables, generated C called from C, Pinocchio from C++.

Every figure is a median over repeats; each repeat times a loop over a fixed set
of seeded random states, so branch predictors and caches see the same work for
every implementation.
"""
from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import sysconfig
import tempfile
import time
from pathlib import Path

import numpy as np

from sdt_sym.runtime.build import BuildError, compile_c, compiler, dynamics_sources
from sdt_sym.model.kinematics import link_transforms

STATES = 1000


def fmt_t(s: float | None) -> str:
    if s is None:
        return "n/a"
    if s < 1e-6:
        return f"{s * 1e9:.0f} ns"
    if s < 1e-3:
        return f"{s * 1e6:.2f} us"
    return f"{s * 1e3:.2f} ms"


def ratio(a, b) -> str:
    return "n/a" if a is None or b is None else f"{a / b:.3f}"


def machine() -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    import casadi
    import pinocchio

    return (f"{cpu}, {os.cpu_count()} cores{mem}; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}; {cc[0] if cc else 'cc ?'}; numpy {np.__version__}, "
            f"pinocchio {pinocchio.__version__}, casadi {casadi.__version__}")


def states(n: int, count: int = STATES, seed: int = 7):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-2, 2, (count, n)), rng.uniform(-5, 5, (count, n)))


def time_python(fn, args_list, repeats: int = 7, min_time: float = 0.2) -> float:
    """Median seconds per call of ``fn(*args)`` cycling through ``args_list``."""
    k = len(args_list)
    number = 1
    while True:                                   # calibrate the loop to take ~min_time
        t0 = time.perf_counter()
        for i in range(number):
            fn(*args_list[i % k])
        dt = time.perf_counter() - t0
        if dt > min_time / 5 or number > 10**7:
            break
        number *= 4
    number = max(1, int(number * (min_time / max(dt, 1e-9))))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(number):
            fn(*args_list[i % k])
        runs.append((time.perf_counter() - t0) / number)
    return statistics.median(runs)


def time_batch(fn, args, count: int, repeats: int = 7) -> float:
    """Median seconds per sample of one batch call over ``count`` samples."""
    fn(*args)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        runs.append((time.perf_counter() - t0) / count)
    return statistics.median(runs)


def _c_array(name: str, a: np.ndarray) -> str:
    return f"static const double {name}[{a.size}] = {{" + ",".join(repr(float(x)) for x in a.ravel()) + "};\n"


C_HARNESS = r"""
#include <stdio.h>
#include <time.h>
{includes}
#define N {n}
#define S {S}
{arrays}
{prelude}
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }}
int main(void) {{
  static double out[S * N * N];
  volatile double sink = 0;
  int rep, i, s;
  long calls = {calls};
  double t[{k} + 1];
  for (rep = 0; rep < {repeats}; ++rep) {{
{loops}
    for (i = 0; i < {k}; ++i) printf("%.6e ", (t[i + 1] - t[i]) / calls);
    printf("\n");
  }}
  return sink == 12345.678;
}}
"""

#: The common start of every Pinocchio C++ timer: it reads the chain and the states of the data file
#: that :func:`build_pinocchio_cpp` writes and builds the model and its data ``d``.
CPP_READER = r"""#include <chrono>
#include <cstdio>
#include <fstream>
// The chain and the states come from the file named by argv[1] (written by harness.py):
// n S calls repeats, gravity(3), per joint: prismatic R(9, row-major) p(3) mass com(3) I(9),
// then Q, QD, QDD (S * n each).  One executable serves every chain.
static double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
int main(int argc, char** argv) {
  using namespace pinocchio;
  if (argc != 2) return 2;
  std::ifstream in(argv[1]);
  int n, S, repeats; long calls;
  in >> n >> S >> calls >> repeats;
  Model m;
  in >> m.gravity.linear()[0] >> m.gravity.linear()[1] >> m.gravity.linear()[2];
  JointIndex parent = 0;
  for (int i = 0; i < n; ++i) {
    int prismatic; Eigen::Matrix3d R, I; Eigen::Vector3d p, c; double mass;
    in >> prismatic;
    for (int k = 0; k < 9; ++k) in >> R(k / 3, k % 3);
    for (int k = 0; k < 3; ++k) in >> p[k];
    in >> mass;
    for (int k = 0; k < 3; ++k) in >> c[k];
    for (int k = 0; k < 9; ++k) in >> I(k / 3, k % 3);
    std::string name = "j" + std::to_string(i);
    JointIndex id = prismatic ? m.addJoint(parent, JointModelPZ(), SE3(R, p), name)
                              : m.addJoint(parent, JointModelRZ(), SE3(R, p), name);
    m.appendBodyToJoint(id, Inertia(mass, c, I), SE3::Identity());
    parent = id;
  }
  std::vector<Eigen::VectorXd> q(S, Eigen::VectorXd(n)), v(S, Eigen::VectorXd(n)), a(S, Eigen::VectorXd(n));
  for (auto* x : {&q, &v, &a})
    for (int s = 0; s < S; ++s)
      for (int k = 0; k < n; ++k) in >> (*x)[s][k];
  if (!in) return 3;
  Data d(m);
"""


def pinocchio_timer(includes: str, body: str) -> str:
    """A Pinocchio C++ timer: its ``#include`` lines, :data:`CPP_READER`, then its timing ``body``."""
    return includes + CPP_READER + body


CPP_HARNESS = pinocchio_timer(r"""
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/aba.hpp>
""", r"""  volatile double sink = 0;
  for (int rep = 0; rep < repeats; ++rep) {
    double t0 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; rnea(m, d, q[s], v[s], a[s]); sink += d.tau[0]; }
    double t1 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; crba(m, d, q[s]); sink += d.M(0, 0); }
    double t2 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; aba(m, d, q[s], v[s], a[s]); sink += d.ddq[0]; }
    double t3 = now();
    for (long i = 0; i < calls; ++i) { int s = i % S; computeGeneralizedGravity(m, d, q[s]); sink += d.g[0]; }
    double t4 = now();
    std::printf("%.6e %.6e %.6e %.6e\n", (t1 - t0) / calls, (t2 - t1) / calls, (t3 - t2) / calls, (t4 - t3) / calls);
  }
  return sink == 12345.678;
}
""")


C_KEYS = ("inverse_dynamics", "mass_matrix", "forward_dynamics", "gravity_torques")
CPP_KEYS = ("rnea", "crba", "aba", "gravity")


def build_c_timer(workdir: Path, stem: str, n: int, statements: list[str], sources: list[Path],
                  include_dirs: list[Path], includes: list[str], prelude: str = "", calls: int = 200_000,
                  repeats: int = 3) -> Path:
    """Executable timing C calls on the same 256 seeded states, one column per statement.

    Each statement may use ``Q + s * N``, ``QD + s * N``, ``QDD + s * N`` (the state of
    this iteration) and writes into ``out``; ``out[0]`` feeds a volatile sink so no
    call is optimised away.  Compiled as C99 with ``-O3``, the flags of the binding.
    """
    q, qd, qdd = states(n, 256)
    arrays = _c_array("Q", q) + _c_array("QD", qd) + _c_array("QDD", qdd)
    loops = [f"    t[{k}] = now();\n    for (i = 0; i < calls; ++i) {{ s = i % S; {st} sink += out[0]; }}"
             for k, st in enumerate(statements)] + [f"    t[{len(statements)}] = now();"]
    src = workdir / f"bench_{stem}.c"
    src.write_text(C_HARNESS.format(includes="\n".join(f'#include "{h}"' for h in includes), n=n, S=256,
                                    arrays=arrays, prelude=prelude, calls=calls, repeats=repeats,
                                    k=len(statements), loops="\n".join(loops)))
    exe = workdir / f"bench_{stem}_c"
    try:      # sources may carry flags of their own (the generated cold functions: -O1)
        compile_c([src, *sources], exe, flags=["-std=c99", "-O3", "-D_POSIX_C_SOURCE=199309L",
                                               *(f"-I{d}" for d in include_dirs)])
    except BuildError as exc:
        raise RuntimeError(f"building the C timer {stem} failed: {exc}") from None
    return exe


def build_generated_c(gen_dir: Path, name: str, n: int, workdir: Path, calls: int = 200_000,
                      repeats: int = 3, keys: tuple[str, ...] = C_KEYS) -> Path:
    """Executable timing the generated C called from C (same flags as the binding),
    one column per function in ``keys`` (default: the four of ``C_KEYS``)."""
    q, qqq = "Q + s * N", "Q + s * N, QD + s * N, QDD + s * N"
    args = {"inverse_dynamics": qqq, "forward_dynamics": qqq, "mass_matrix": q, "gravity_torques": q}
    return build_c_timer(workdir, name, n, [f"{name}_{k}({args[k]}, out);" for k in keys],
                         dynamics_sources(gen_dir, name), [gen_dir],
                         [f"{name}_dynamics.h"], calls=calls, repeats=repeats)


_MEASURE = r"""
import json, os, signal, subprocess, sys, time
timeout, cmd = float(sys.argv[1]), sys.argv[2:]
t0 = time.perf_counter()
proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
try:
    _, err = proc.communicate(timeout=timeout)
    status = "ok" if proc.returncode == 0 else "failed"
except subprocess.TimeoutExpired:
    os.killpg(proc.pid, signal.SIGKILL)
    _, err = proc.communicate()
    status = "timeout"
wall = time.perf_counter() - t0
import resource
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"status": status, "wall": wall, "peak_mb": peak / 1024, "returncode": proc.returncode,
                  "stderr": err[-2000:].decode("utf-8", "replace")}))
"""


def run_measured(cmd: list[str], timeout: float, **popen) -> dict:
    """Run ``cmd`` with a timeout; its wall time and peak resident memory.

    A fresh small Python process starts ``cmd`` in its own process group and reads
    ``getrusage(RUSAGE_CHILDREN)``: the figure is the largest of ``cmd`` and the
    processes it waited for (the compiler), not inherited from this benchmark (a
    child's high-water mark starts at its parent's size at fork).  On timeout the
    whole group is killed.  Returns ``{"status": "ok" | "timeout" | "failed",
    "wall": s, "peak_mb": MB, "returncode": int, "stderr": tail}``.
    """
    import json
    import sys

    proc = subprocess.run([sys.executable, "-S", "-c", _MEASURE, repr(float(timeout)), *cmd], capture_output=True,
                          text=True, timeout=timeout + 120, **popen)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_interleaved(exes: list, rounds: int = 5) -> list[list[float]]:
    """Run the executables in turn, ``rounds`` times, so machine noise hits all alike;
    per executable the medians, over every printed repeat, of each column."""
    rows: list[list[list[float]]] = [[] for _ in exes]
    for _ in range(rounds):
        for i, exe in enumerate(exes):
            cmd = [str(x) for x in exe] if isinstance(exe, (list, tuple)) else [str(exe)]   # a path or an argv
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            rows[i] += [[float(x) for x in line.split()] for line in out.strip().splitlines()]
    return [[float(np.median(np.array(r)[:, c])) for c in range(len(r[0]))] for r in rows]


def _find_prefix() -> Path | None:
    """Where the ``pin`` wheel puts Pinocchio's headers and libraries (cmeel)."""
    site = Path(sysconfig.get_paths()["purelib"])
    p = site / "cmeel.prefix"
    return p if (p / "lib").is_dir() else None


def pinocchio_prefix() -> Path | None:
    """Where the ``pin`` wheel keeps Pinocchio's headers and libraries, None without them."""
    p = _find_prefix()
    return p if p is not None and (p / "include" / "pinocchio").is_dir() else None


def pinocchio_cpp_flags(prefix: Path) -> list[str]:
    """Compile definitions that Pinocchio's CMake config exports for its targets."""
    defs = set()
    for cm in (prefix / "lib" / "cmake" / "pinocchio").glob("*.cmake"):
        for m in re.finditer(r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"', cm.read_text()):
            for d in m.group(1).split(";"):
                if d and "$<" not in d and "COLLISION" not in d and "HPP_FCL" not in d and "URDFDOM" not in d:
                    defs.add(d)
    return sorted(f"-D{d}" for d in defs) + ["-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
                                             "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS"]


def eigen_include() -> Path | None:
    """Eigen's headers: the system's, else the copy (3.4) that the CasADi wheel ships."""
    cands = [Path("/usr/include/eigen3"), Path("/usr/local/include/eigen3")]
    try:
        import casadi

        cands.append(Path(casadi.__file__).parent / "include" / "eigen3")
    except ImportError:
        pass
    for p in cands:
        if (p / "Eigen" / "Core").is_file():
            return p
    return None


def is_prismatic(joint) -> bool:
    """Whether a model joint slides along its z axis."""
    return joint.kind == "prismatic"


_PIN_EXE: dict[str, Path] = {}


def _pinocchio_exe(prefix: Path, eigen: Path, source: str = CPP_HARNESS) -> Path:
    """The Pinocchio C++ timer ``source``, compiled once per process (a minute or more:
    templates) into a folder removed at exit."""
    import atexit
    import hashlib
    import shutil

    cxx = os.environ.get("CXX", "g++")
    key = f"{cxx} {prefix} {eigen} {hashlib.sha256(source.encode()).hexdigest()}"
    if key in _PIN_EXE:
        return _PIN_EXE[key]
    workdir = Path(tempfile.mkdtemp(prefix="sdt-bench-pinocchio-"))
    atexit.register(shutil.rmtree, workdir, True)
    src = workdir / "bench_pinocchio.cpp"
    src.write_text(source)
    exe = workdir / "bench_pinocchio_cpp"
    cmd = [cxx, "-O3", "-DNDEBUG", "-std=c++17", *pinocchio_cpp_flags(prefix), f"-I{prefix / 'include'}",
           f"-I{eigen}", str(src), "-o", str(exe), f"-L{prefix / 'lib'}", "-lpinocchio_default",
           f"-Wl,-rpath,{prefix / 'lib'}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError("building the Pinocchio C++ benchmark failed: " + proc.stderr[-1500:])
    _PIN_EXE[key] = exe
    return exe


def build_pinocchio_cpp(model, workdir: Path, calls: int = 200_000, repeats: int = 3,
                        source: str = CPP_HARNESS) -> list[str] | None:
    """Command timing Pinocchio's C++ rnea, crba, aba and gravity on the same chain (or
    the timer ``source``, which reads the same data file).

    Joints about (revolute) or along (prismatic) z, placed by ``link_transforms``,
    each link's inertia moved into its joint frame.  The executable is built once
    per process against the pip wheel's headers and libraries (``pin``) with the compile definitions its CMake
    config exports, and needs Eigen's headers (``apt-get install libeigen3-dev``);
    the chain and states go in a data file in ``workdir``.  None when either is missing.
    """
    prefix, eigen = _find_prefix(), eigen_include()
    if prefix is None or eigen is None or not (prefix / "include" / "pinocchio").is_dir():
        return None
    exe = _pinocchio_exe(prefix, eigen, source)
    n = model.n
    fmt = lambda a: " ".join(repr(float(x)) for x in np.ravel(a))  # noqa: E731
    lines = [f"{n} 256 {calls} {repeats}", fmt(model.gravity)]
    prev_post = np.eye(4)
    for j, (pre, post) in zip(model.joints, link_transforms(model)):
        X = prev_post @ pre
        Rp, pp = post[:3, :3], post[:3, 3]
        lines.append(f"{int(is_prismatic(j))} {fmt(X[:3, :3])} {fmt(X[:3, 3])} {float(j.link.mass)!r} "
                     f"{fmt(Rp @ np.array(j.link.com) + pp)} {fmt(Rp @ np.array(j.link.inertia) @ Rp.T)}")
        prev_post = post
    lines += [fmt(x) for x in states(n, 256)]
    data = workdir / f"bench_{model.name}_pinocchio.txt"
    data.write_text("\n".join(lines) + "\n")
    return [str(exe), str(data)]


def time_c_and_cpp(gen_dir: Path, model, calls: int = 200_000, rounds: int = 5) -> tuple[dict, dict]:
    """The generated C and Pinocchio C++ on the same states, run interleaved."""
    with tempfile.TemporaryDirectory() as tmp:
        c_exe = build_generated_c(gen_dir, model.name, model.n, Path(tmp), calls)
        cpp_exe = build_pinocchio_cpp(model, Path(tmp), calls)
        res = run_interleaved([c_exe] + ([cpp_exe] if cpp_exe else []), rounds)
    return dict(zip(C_KEYS, res[0])), (dict(zip(CPP_KEYS, res[1])) if cpp_exe else {})
