"""The wheel works alone: built from these sources, installed into a fresh venv outside the checkout.

The wheel is built with pip (build isolation: the setuptools it gets is the one
pyproject.toml's ``[build-system]`` asks for, not this environment's), once with the
oldest setuptools the requirement admits and once with the newest, and neither build
may print a warning.  It is installed into fresh venvs in a temporary folder, without
system site-packages and with ``PYTHONPATH`` removed, so they cannot see this checkout:

- with numpy only (the runtime): ``load_dynamics("sdt")`` finds the shipped generated
  code, builds its extension into the venv's own cache and gives the checkout's
  torques; ``sdt-gen --help`` and ``sdt-gen trajectory`` work; ``sdt-gen generate``
  and ``sdt-gen tune`` say in one line which extra to install (exit 2);
- with the ``[gen]`` extra: ``sdt-gen --model sdt --out DIR`` writes the committed
  ``generated/sdt/`` byte for byte.

Needs a C compiler and a package index (or pip's cache) for the ``[gen]`` packages.  The last two
tests check the same lookup and error in this process, quickly.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from helpers import run_cli, states
from sdt_sym.runtime import loader
from sdt_sym.runtime.build import compiler

ROOT = Path(__file__).resolve().parents[2]
CONSTRAINTS = ROOT / ".ci" / "constraints.txt"
#: The first published release of each setuptools major version that [build-system] may ask for
#: (PyPI's release history: 77.0.0 was never published, 77.0.1 is the first 77).
FIRST_RELEASE = {"77": "77.0.1"}
#: What the wheel is built from: pyproject.toml, what it names (readme, license) and the package folders.
SOURCES = ["pyproject.toml", "README.md", "LICENSE", "sdt_sym", "templates", "generated"]
OPTIONAL = ("sympy", "casadi", "jinja2", "matplotlib", "control")
TIMEOUT = 1800


def slow_test(f):
    """The tests that build and install the wheel (the last two here check the same logic in-process)."""
    for mark in (pytest.mark.slow, pytest.mark.cc, pytest.mark.skipif(compiler() is None, reason="no C compiler")):
        f = mark(f)
    return f


def clean_env(tmp: Path) -> dict:
    """The environment of a process that must not see this checkout: no PYTHONPATH, its own build cache."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "PYTHONWARNINGS", "PYTHONDONTWRITEBYTECODE",
                        "VIRTUAL_ENV", "SDT_SYM_DEBUG")}
    env["SDT_SYM_CACHE"] = str(tmp / "cache")
    return env


def run(cmd, tmp: Path, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=tmp, env=clean_env(tmp),
                          timeout=TIMEOUT, **kw)


def build_wheel(tmp: Path, setuptools: str | None) -> tuple[Path, str]:
    """The wheel built from a copy of the sources (nothing is written into the checkout) and pip's output."""
    src = tmp / "src"
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    cmd = [sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "-w", tmp / "dist", src]
    if setuptools is not None:
        (tmp / "build-constraints.txt").write_text(f"setuptools=={setuptools}\n")
        cmd[4:4] = ["--build-constraint", tmp / "build-constraints.txt"]
    out = run(cmd, tmp)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    wheels = list((tmp / "dist").glob("sdt_sym-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0], log


def warnings_in(log: str) -> list[str]:
    """The build backend's warnings in ``pip wheel -v`` output (pip indents what the backend prints)."""
    return [line for line in log.splitlines()
            if line.startswith(" ") and re.search(r"(?i)warn|deprecat|^\s*!!", line)]


def minimum_setuptools() -> str:
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text())["build-system"]["requires"]
    (req,) = [r for r in requires if r.startswith("setuptools")]
    m = re.fullmatch(r"setuptools>=(\d+)", req.replace(" ", ""))
    assert m, f"[build-system] requires {req!r}: expected setuptools>=N"
    assert m.group(1) in FIRST_RELEASE, f"add setuptools {m.group(1)}'s first release to FIRST_RELEASE"
    return FIRST_RELEASE[m.group(1)]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Built with the oldest setuptools that [build-system] admits: the declared minimum must build it."""
    tmp = tmp_path_factory.mktemp("wheel-min")
    path, log = build_wheel(tmp, minimum_setuptools())
    assert f"setuptools-{minimum_setuptools()}" in log, "the build did not use the minimum setuptools"
    assert "adding 'sdt_sym/generated/sdt/manifest.json'" in log, "pip -v did not show the backend's output"
    assert warnings_in(log) == []
    return path


def venv(tmp: Path, wheel: Path, requirement: str) -> Path:
    """A fresh venv in ``tmp`` (no system site-packages) with ``requirement`` installed; its python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", tmp / "venv"], check=True, timeout=TIMEOUT)
    py = tmp / "venv" / "bin" / "python"
    out = run([py, "-c", "import sdt_sym"], tmp)
    assert out.returncode != 0 and "No module named 'sdt_sym'" in out.stderr, "the venv sees the checkout"
    out = run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "-c", CONSTRAINTS,
               requirement.format(wheel=wheel)], tmp)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    return py


@slow_test
def test_the_newest_setuptools_builds_the_same_wheel_without_warnings(wheel, tmp_path):
    newest, log = build_wheel(tmp_path, None)
    assert warnings_in(log) == []
    with zipfile.ZipFile(wheel) as a, zipfile.ZipFile(newest) as b:
        assert sorted(a.namelist()) == sorted(b.namelist())


@slow_test
def test_the_wheel_ships_the_generated_code_and_needs_only_numpy(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    committed = sorted(p.name for p in (ROOT / "generated").iterdir() if (p / "manifest.json").is_file())
    assert committed, "no committed generated code"
    for name in committed:
        manifest = json.loads((ROOT / "generated" / name / "manifest.json").read_text())
        shipped = {n.split("/")[-1] for n in names if n.startswith(f"sdt_sym/generated/{name}/")}
        assert shipped == set(manifest["files"]) | {"manifest.json"}, name
    assert {"sdt_sym/templates/dynamics.c.j2", "sdt_sym/models/sdt.toml"} <= names
    flights = sorted(p.name for p in (ROOT / "sdt_sym" / "flights").glob("*.csv"))
    assert flights and {f"sdt_sym/flights/{f}" for f in flights} <= names      # the bundled flights
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    core = [line for line in meta.splitlines() if line.startswith("Requires-Dist:") and "extra ==" not in line]
    assert [re.split(r"[<>=;\s]", line.split(":", 1)[1].strip())[0] for line in core] == ["numpy"]
    extras = {line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Provides-Extra:")}
    assert {"gen", "control", "report", "all", "test", "sweep"} <= extras


@slow_test
def test_the_runtime_alone_loads_and_runs_the_shipped_code(wheel, tmp_path):
    py = venv(tmp_path, wheel, "{wheel}")
    bindir = py.parent
    n, (Q, QD, QDD) = 4, states(4, 50)
    np.save(tmp_path / "states.npy", np.stack([Q, QD, QDD]))
    script = (
        "import json, sys, importlib.util\nimport numpy as np\nimport sdt_sym\n"
        "import sdt_sym.model.kinematics, sdt_sym.model.motion, sdt_sym.model.study, sdt_sym.model.urdf\n"
        "import sdt_sym.runtime.engine, sdt_sym.control.generated, sdt_sym.control.feasibility\n"
        "assert sdt_sym.load_model('sdt').n == 4\n"
        "d = sdt_sym.load_dynamics('sdt')\nQ, QD, QDD = np.load('states.npy')\n"
        "print(json.dumps({'file': sdt_sym.__file__, 'dir': str(d.directory), 'backend': d.backend,\n"
        "  'tau': d.inverse_dynamics(Q, QD, QDD).tolist(), 'one': d.inverse_dynamics(Q[0], QD[0], QDD[0]).tolist(),\n"
        f"  'installed': [m for m in {OPTIONAL!r} if importlib.util.find_spec(m)],\n"
        f"  'imported': sorted(m for m in sys.modules if m.split('.')[0] in {OPTIONAL!r})}}))\n")
    out = run([py, "-c", script], tmp_path)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    site = py.parents[1] / "lib"
    assert Path(got["file"]).is_relative_to(site) and Path(got["dir"]).is_relative_to(site), got["dir"]
    assert Path(got["dir"]).parts[-3:] == ("sdt_sym", "generated", "sdt")
    assert got["backend"] == "c" and got["installed"] == [] and got["imported"] == []
    # built into the venv's cache, the shipped folder only read
    assert list((tmp_path / "cache").rglob("_sdt_ext*.so"))
    shipped = json.loads((Path(got["dir"]) / "manifest.json").read_text())
    assert sorted(p.name for p in Path(got["dir"]).iterdir()) == sorted(set(shipped["files"]) | {"manifest.json"})

    import sdt_sym

    ref = sdt_sym.load_dynamics("sdt")            # the checkout's generated/sdt
    assert ref.directory.resolve() == (ROOT / "generated" / "sdt").resolve()
    np.testing.assert_allclose(got["tau"], ref.inverse_dynamics(Q, QD, QDD), rtol=1e-13, atol=0)
    np.testing.assert_allclose(got["one"], ref.inverse_dynamics(Q[0], QD[0], QDD[0]), rtol=1e-13, atol=0)
    assert np.abs(got["tau"]).max() > 1.0          # real torques, not an empty result

    out = run([bindir / "sdt-gen", "--help"], tmp_path)
    assert out.returncode == 0 and "trajectory" in out.stdout, out.stderr
    out = run([bindir / "sdt-gen", "trajectory", "--csv", "q.csv"], tmp_path)
    assert out.returncode == 0, out.stderr
    (tmp_path / "ref").mkdir()
    ref_out = run_cli(["trajectory", "--csv", "q.csv"], tmp_path / "ref")
    assert ref_out.returncode == 0, ref_out.stderr
    assert out.stdout == ref_out.stdout
    assert (tmp_path / "q.csv").read_bytes() == (tmp_path / "ref" / "q.csv").read_bytes()

    for cmd, extra in ((["generate", "--out", "gen"], "gen"), (["check"], "gen"), (["tune"], "control")):
        out = run([bindir / "sdt-gen", *cmd], tmp_path)
        assert out.returncode == 2, (cmd, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and f"install sdt-sym[{extra}]" in lines[0] and "Traceback" not in out.stderr, lines
    assert not (tmp_path / "gen").exists()


@slow_test
def test_the_gen_extra_regenerates_the_committed_code_byte_for_byte(wheel, tmp_path):
    py = venv(tmp_path, wheel, "{wheel}[gen]")
    out = run([py.parent / "sdt-gen", "--model", "sdt", "--out", tmp_path / "out" / "sdt", "-q"], tmp_path)
    assert out.returncode == 0, out.stderr
    written = tmp_path / "out" / "sdt"
    committed = ROOT / "generated" / "sdt"
    assert sorted(p.name for p in written.iterdir()) == sorted(p.name for p in committed.iterdir())
    for p in committed.iterdir():
        assert (written / p.name).read_bytes() == p.read_bytes(), p.name


def test_an_installed_package_loads_its_shipped_code_only_when_made_from_its_model(tmp_path, monkeypatch):
    """find_generated without a checkout: sdt_sym/generated/<name> when its manifest's model_sha256 is the
    bundled model file's, else not (a stale copy would run other dynamics)."""
    shipped = tmp_path / "site" / "sdt_sym" / "generated"
    shutil.copytree(ROOT / "generated" / "sdt", shipped / "sdt")
    monkeypatch.setattr(loader, "_CHECKOUT", None)
    monkeypatch.setattr(loader, "_SHIPPED", shipped)
    monkeypatch.setenv("SDT_SYM_CACHE", str(tmp_path / "cache"))
    assert loader.find_generated("sdt") == shipped / "sdt"
    manifest = json.loads((shipped / "sdt" / "manifest.json").read_text())
    manifest["model_sha256"] = "0" * 64
    (shipped / "sdt" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(loader.GeneratedCodeError, match="no generated code for 'sdt' in the cache"):
        loader.find_generated("sdt")


def test_sdt_gen_without_the_generator_says_which_extra_to_install(tmp_path):
    """As in an install without [gen]: SymPy not found.  One line, exit 2, nothing written."""
    code = ("import importlib.util, sys\n"
            "real = importlib.util.find_spec\n"
            "importlib.util.find_spec = lambda name, *a: None if name == 'sympy' else real(name, *a)\n"
            "from sdt_sym.cli import main\n"
            "sys.exit(main(['generate', '--out', 'out']))\n")
    env = dict(os.environ, SDT_SYM_CACHE=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=600)
    assert out.returncode == 2, out.stderr
    assert out.stderr.splitlines() == ["sdt-gen: the code generator needs the package sympy, which is not installed: "
                                       "install sdt-sym[gen] (pip install 'sdt-sym[gen]')"]
    assert not (tmp_path / "out").exists()
