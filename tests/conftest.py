"""Shared fixtures: bundled models, their derivations (cached), seeded states."""
from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp

from sdt_sym import bundled_models, derive, load_model

MODELS = bundled_models()


@functools.lru_cache(maxsize=None)
def derived(name: str):
    return derive(load_model(name), closed_form=True)


@functools.lru_cache(maxsize=None)
def numeric(name: str):
    """numpy callables of the symbolic results (lambdify with CSE)."""
    d = derived(name)
    args = [list(d.q), list(d.qd), list(d.qdd)]
    n = d.n
    h = sp.Matrix(n * n, n, lambda r, k: d.coriolis_coefficients[r // n, r % n, k])
    return {
        "tau": sp.lambdify(args, d.tau, "numpy", cse=True),
        "D": sp.lambdify([list(d.q)], d.mass_matrix, "numpy", cse=True),
        "g": sp.lambdify([list(d.q)], d.gravity_torques, "numpy", cse=True),
        "h": sp.lambdify([list(d.q)], h, "numpy", cse=True),
        "load": sp.lambdify(args, d.load_torque, "numpy", cse=True),
        "jeff": sp.lambdify([list(d.q)], d.effective_inertia, "numpy", cse=True),
    }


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
    """`python -m sdt_sym ARGS` in ``tmp_path`` with a build cache of its own."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, SDT_SYM_CACHE=str(tmp_path / "cache"), PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "sdt_sym", *args], capture_output=True, text=True, env=env,
                          cwd=tmp_path)
