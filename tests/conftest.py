"""Shared fixtures: bundled models, their derivations (once per run), seeded states.

The run is hermetic: :func:`pytest_configure` points ``SDT_SYM_CACHE``, ``HOME``,
``XDG_CACHE_HOME`` and matplotlib's config folder at one temporary folder for the
whole session (children started by the tests inherit them), so nothing is written
into the user's ``~/.cache`` and every model is compiled once per run, in the
session's build cache; hypothesis keeps no example database and its other files in
that folder too.  The folder is removed, and the variables restored, at the end of
the run.
"""
from __future__ import annotations

import functools
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import settings as _hypothesis_settings
from hypothesis.configuration import set_hypothesis_home_dir

from sdt_sym import bundled_models, derive, load_model

MODELS = bundled_models()

#: Bundled models whose closed forms SymPy expands in minutes rather than seconds (the
#: 7-DoF arm): tests of their exact symbolic results run in the slow run; their generated
#: code (traced recursions) is checked in every run.
SLOW_SYMBOLIC = frozenset({"arm7"})
#: ``MODELS`` as parameters, those of ``SLOW_SYMBOLIC`` marked slow: for tests that use
#: :func:`derived` or :func:`numeric`.
SYMBOLIC = [pytest.param(m, marks=pytest.mark.slow) if m in SLOW_SYMBOLIC else m for m in MODELS]

#: The session's temporary root, set by :func:`pytest_configure`; the user's own
#: HOME as it was before, so a test can check it was not used.
SESSION: dict[str, Path] = {}
_SESSION_VARS = (("SDT_SYM_CACHE", "cache"), ("HOME", "home"), ("XDG_CACHE_HOME", "xdg-cache"),
                 ("MPLCONFIGDIR", "matplotlib"))
_SAVED: dict[str, str | None] = {}

_hypothesis_settings.register_profile("sdt-sym", database=None)
_hypothesis_settings.load_profile("sdt-sym")


def pytest_configure(config):
    if "root" in SESSION:                      # pytest's own tests of conftest (pytester) configure again
        return
    root = Path(tempfile.mkdtemp(prefix="sdt-sym-tests-")).resolve()
    SESSION["root"] = root
    SESSION["user_home"] = Path(os.path.expanduser("~"))
    for var, sub in _SESSION_VARS:
        _SAVED[var] = os.environ.get(var)
        (root / sub).mkdir()
        os.environ[var] = str(root / sub)
    set_hypothesis_home_dir(root / "hypothesis")   # its constants and Unicode caches; not ./.hypothesis


def pytest_unconfigure(config):
    root = SESSION.get("root")
    if root is None:
        return
    for var, value in _SAVED.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value
    set_hypothesis_home_dir(None)
    shutil.rmtree(root, ignore_errors=True)


@functools.lru_cache(maxsize=None)
def derived(name: str):
    """The exact closed-form dynamics of a bundled model, derived once per run."""
    return derive(load_model(name), closed_form=True)


@functools.lru_cache(maxsize=None)
def rendered(name: str, closed_form: str = "auto") -> dict:
    """``render(name)``: the generated files of a bundled model, made once per run
    (callers must not change the dict)."""
    from sdt_sym.codegen.emit import render

    return render(name, closed_form=closed_form)


@functools.lru_cache(maxsize=None)
def _generated(name: str) -> Path:
    from sdt_sym.codegen.emit import write_output

    out = SESSION["root"] / "generated" / name
    write_output(rendered(name), out)
    return out


@pytest.fixture(scope="session")
def generated():
    """``generated(name)``: a folder holding the generated output of a bundled model,
    written once per run in the session's temporary folder and shared by the tests (they
    must not change it)."""
    return _generated


class _Numeric(dict):
    """numpy callables of the symbolic results (lambdify with CSE), each made on first use."""

    def __init__(self, name: str):
        super().__init__()
        self.name = name

    def __missing__(self, key: str):
        d = derived(self.name)
        args = [list(d.q), list(d.qd), list(d.qdd)]
        n = d.n
        if key == "h":
            h = sp.Matrix(n * n, n, lambda r, k: d.coriolis_coefficients[r // n, r % n, k])
            fn = sp.lambdify([list(d.q)], h, "numpy", cse=True)
        else:
            expr, per_state = {"tau": (d.tau, True), "D": (d.mass_matrix, False), "g": (d.gravity_torques, False),
                               "load": (d.load_torque, True), "jeff": (d.effective_inertia, False)}[key]
            fn = sp.lambdify(args if per_state else [list(d.q)], expr, "numpy", cse=True)
        self[key] = fn
        return fn


@functools.lru_cache(maxsize=None)
def numeric(name: str) -> dict:
    """numpy callables of the symbolic results: ``tau``, ``D``, ``g``, ``h`` (n^2 x n),
    ``load``, ``jeff``; each lambdified once per run, when a test first asks for it."""
    return _Numeric(name)


def states(n: int, count: int, seed: int = 20261213):
    """Seeded random states: q in [-pi, pi], qd in [-2, 2], qdd in [-5, 5]."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (count, n)), rng.uniform(-2, 2, (count, n)),
            rng.uniform(-5, 5, (count, n)))


def assert_rel(got, ref, rel=1e-9, what="", floor=1e-300):
    """max |got - ref| <= rel * max(max |ref|, floor): relative to the reference's size.

    ``floor`` gives the scale where the reference can be identically zero (the
    gravity torques of a balanced chain): the size of the torques at that state.
    """
    got, ref = np.asarray(got, dtype=float), np.asarray(ref, dtype=float)
    scale = max(np.max(np.abs(ref)), floor)
    err = np.max(np.abs(got - ref))
    assert err <= rel * scale, f"{what}: max error {err:.3e} > {rel:g} * {scale:.3e}"


@pytest.fixture(params=MODELS)
def model_name(request):
    return request.param


def run_cli(args, tmp_path):
    """`python -m sdt_sym ARGS` in ``tmp_path`` with a build cache of its own (the
    rest of the environment is the session's: HOME is a temporary folder)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, SDT_SYM_CACHE=str(tmp_path / "cache"), PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "sdt_sym", *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path)
