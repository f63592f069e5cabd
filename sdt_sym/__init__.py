"""sdt-sym: closed-form symbolic dynamics and generated C for serial manipulators.

Model files (TOML, Denavit-Hartenberg) -> :func:`load_model` -> :func:`derive`
(SymPy, recursive Newton-Euler) -> CasADi functions and C (``sdt-gen``) ->
:func:`load_dynamics` (compiled C called from Python).

:func:`load_model` and :func:`load_dynamics` need numpy only (and a C compiler);
:func:`derive` and generating code need the ``sdt-sym[gen]`` extra.
"""
from __future__ import annotations

from sdt_sym.version import __version__  # noqa: F401  (the package version)

from sdt_sym.model.robot import ModelError, RobotModel, bundled_models, load_model

__all__ = ["ModelError", "RobotModel", "bundled_models", "derive", "load_model", "load_dynamics"]


def derive(model, symbolic_inertia: bool = False, closed_form: bool | str = "auto"):
    """Symbolic dynamics of a model; see :func:`sdt_sym.symbolic.dynamics.derive`."""
    from sdt_sym.symbolic.dynamics import derive as _derive

    return _derive(model, symbolic_inertia=symbolic_inertia, closed_form=closed_form)


def load_dynamics(name_or_dir, **kwargs):
    """Compiled dynamics of a generated model; see :func:`sdt_sym.runtime.loader.load_dynamics`."""
    from sdt_sym.runtime.loader import load_dynamics as _load

    return _load(name_or_dir, **kwargs)
